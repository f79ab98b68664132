/*
 * elevator-cosim FMI 2.0 co-simulation wrapper: the binary of every Python FMU we build.
 *
 * It replaces pythonfmu's C++ wrapper. The C side stays thin: it finds or starts a
 * Python interpreter, then forwards every FMI call, with the GIL held, to one method
 * of a Python bridge object (the module named in resources/elevcosim_python.json,
 * bundled into the FMU). fmi2GetReal/fmi2SetReal with n references are one call into
 * Python: the values cross as one tuple, and the reference list as a small integer key
 * (the C side remembers the last few lists it saw, so the bridge reads a list and
 * prepares its accessors once, not on every step). Other arrays cross as addresses
 * (integers) that the bridge reads and writes with ctypes.
 *
 * Embedding rules (why the code looks the way it does):
 *  - libpython is never linked: the binary must dlopen in hosts that have no Python.
 *    The few C-API functions used are resolved with dlsym, from the process's global
 *    scope when the host already runs Python (FMPy, libcosimpy ...), else from the
 *    libpython recorded at build time (ELEVCOSIM_LIBPYTHON overrides it), opened with
 *    RTLD_GLOBAL so that numpy's extension modules find its symbols.
 *  - One interpreter per process: started once (Py_InitializeEx(0): the host keeps its
 *    signal handlers), then the GIL is released so any host thread can take it with
 *    PyGILState_Ensure around each call. Never finalized: unloading Python from a host
 *    process is unsafe, and the OS reclaims it at exit.
 *  - A host thread Python does not know gets one Python thread state on its first call,
 *    kept until the thread exits (a pthread key destructor deletes it), not one per call.
 *  - The FMI 2.0 state machine is checked here, before Python is entered: each function
 *    only in the states FMI 2.0 (and the Reference FMUs) allow it; otherwise fmi2Error
 *    with one message naming the function and the state.
 *  - The host's logger is never called with the GIL or a lock of ours held: messages
 *    are queued per instance and delivered once the GIL is released. Each message is at
 *    most LOG_MAX bytes with its terminator, cut on a UTF-8 boundary.
 *  - No Python exception (SystemExit included) is ever printed or left pending: it is
 *    turned into a message and fmi2Error (PyErr_Print would exit on SystemExit).
 *  - No static destructors, no state that outlives dlclose except the interpreter (and
 *    the thread states of host threads still running).
 *
 * Portable C99 plus POSIX dlopen/pthreads; built by fmus/build.py with the system C
 * compiler. Only Linux x86-64 is packaged today.
 */
#include <errno.h>
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <wchar.h>

#include "fmi2Functions.h"
#include "ec_text.h" /* fmus/native/: the text rules the native FMUs follow too */

#define RECORD_FILE "elevcosim_python.json"
#define MESSAGE_MAX 2048
/* longest message handed to the logger, terminator included: some hosts (FMI4cpp) format
 * it into a fixed 1000-byte buffer */
#define LOG_MAX EC_LOG_MAX

/* ------------------------------------------------------------------ Python C API by dlsym */
typedef struct _object PyObject;

static struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void (*SetPythonHome)(const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    const char *(*GetVersion)(void);
    void *(*EvalSaveThread)(void);
    int (*GILStateEnsure)(void);
    void (*GILStateRelease)(int);
    PyObject *(*ImportModule)(const char *);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    PyObject *(*CallObject)(PyObject *, PyObject *);
    PyObject *(*VaBuildValue)(const char *, va_list);
    long long (*LongAsLongLong)(PyObject *);
    void *(*LongAsVoidPtr)(PyObject *);
    int (*ObjectIsTrue)(PyObject *);
    PyObject *(*UnicodeDecodeFSDefault)(const char *);
    int (*ListInsert)(PyObject *, ptrdiff_t, PyObject *);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *(*ErrOccurred)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrClear)(void);
    PyObject *(*ObjectStr)(PyObject *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    void *(*GILStateGetThisThreadState)(void);
    void (*EvalRestoreThread)(void *);
    void (*ThreadStateClear)(void *);
    void (*ThreadStateDeleteCurrent)(void);
    int (*IsFinalizing)(void);
    void (*ErrSetInterrupt)(void);
    PyObject *(*TupleNew)(ptrdiff_t);
    int (*TupleSetItem)(PyObject *, ptrdiff_t, PyObject *);
    ptrdiff_t (*TupleSize)(PyObject *);
    PyObject *(*TupleGetItem)(PyObject *, ptrdiff_t);
    PyObject *(*FloatFromDouble)(double);
    double (*FloatAsDouble)(PyObject *);
} py;

static pthread_mutex_t init_lock = PTHREAD_MUTEX_INITIALIZER;
static int py_ready = 0;           /* API resolved and an interpreter running */
static int py_embedded = 0;        /* we started the interpreter (C host) */
static wchar_t *py_home = NULL;    /* must outlive the interpreter: never freed */

/* ------------------------------------------------------------------ instance */
enum {
    M_SETUP, M_ENTER_INIT, M_EXIT_INIT, M_TERMINATE, M_RESET, M_FREE, M_DO_STEP,
    M_GET_REAL, M_GET_INTEGER, M_GET_BOOLEAN, M_GET_STRING,
    M_SET_REAL, M_SET_INTEGER, M_SET_BOOLEAN, M_SET_STRING,
    M_GET_STATE, M_SET_STATE, M_STATE_SIZE, M_SERIALIZE, M_DESERIALIZE, M_DEBUG_LOGGING,
    M_REAL_ACCESS, N_METHODS
};
static const char *const METHOD_NAMES[N_METHODS] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "terminate",
    "reset", "free", "do_step",
    "get_real", "get_integer", "get_boolean", "get_string",
    "set_real", "set_integer", "set_boolean", "set_string",
    "get_state", "set_state", "serialized_size", "serialize", "deserialize", "set_debug_logging",
    "real_access",
};

/* The last few value-reference lists of fmi2GetReal / fmi2SetReal, each with a key
 * unique within the instance: the bridge caches its accessors per key. A slot also
 * holds the bridge's accessor callable for its list (bridge.real_access), asked for
 * once: get() -> tuple, set(*values) -> status; called with no argument parsing. */
#define N_SLOTS 8
typedef struct {
    size_t n;
    fmi2ValueReference *vr;
    long long key;
    PyObject *access; /* NULL: none (not asked yet, or the bridge declined: see asked) */
    int asked;
} Slot;
typedef struct {
    Slot slot[N_SLOTS];
    int next;
} VrCache;

/* FMI 2.0 co-simulation states (bits, so that a function's allowed states are a mask) */
enum {
    S_INSTANTIATED = 1, S_INIT = 2, S_STEP_COMPLETE = 4, S_STEP_FAILED = 8, S_TERMINATED = 16,
    S_ERROR = 32, S_FATAL = 64
};
#define S_ALIVE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define S_READABLE (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define S_WRITABLE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)

static const char *state_name(int state) {
    switch (state) {
    case S_INSTANTIATED: return "Instantiated";
    case S_INIT: return "InitializationMode";
    case S_STEP_COMPLETE: return "StepComplete";
    case S_STEP_FAILED: return "StepFailed";
    case S_TERMINATED: return "Terminated";
    case S_ERROR: return "Error";
    default: return "Fatal";
    }
}

/* A queued log message (delivered once the GIL is released) */
typedef struct Message {
    struct Message *next;
    fmi2Status status;
    char *category; /* in the same allocation, after text */
    char text[];
} Message;

typedef struct {
    char *name;
    fmi2CallbackFunctions cb;
    PyObject *bridge;              /* the Python instance object */
    PyObject *method[N_METHODS];   /* its bound methods, looked up once */
    VrCache get_cache, set_cache;
    long long last_key;
    int state;                     /* one of S_*: the FMI state machine */
    Message *log_head, *log_tail;  /* messages of the running call */
    fmi2Status worst_logged;       /* worst status among them */
    char last_error[LOG_MAX];      /* the latest error message */
    char reason[LOG_MAX];          /* the error that put the instance in S_ERROR */
    int interrupt;                 /* a slave got a Ctrl-C in a Python host: pass it on */
} Component;

/* An fmi2FMUstate: the bridge's snapshot and the FMI state it was taken in. */
#define STATE_TAG 0x45435354u /* "ECST": tells our states from foreign pointers */
typedef struct {
    unsigned tag;
    PyObject *snapshot;
    int machine;
} StateBox;

static void forget_access(Slot *s) { /* with the GIL */
    if (s->access != NULL) py.DecRef(s->access);
    s->access = NULL;
    s->asked = 0;
}

/* The slot of a reference list (NULL if out of memory: the bridge then reads the list
 * every time); the most recent one is checked first (a master alternates few lists). */
static Slot *vr_slot(Component *c, VrCache *cache, const fmi2ValueReference vr[], size_t n) {
    for (int i = 0; i < N_SLOTS; ++i) {
        Slot *s = &cache->slot[i];
        if (s->vr != NULL && s->n == n && memcmp(s->vr, vr, n * sizeof *vr) == 0) return s;
    }
    Slot *s = &cache->slot[cache->next];
    fmi2ValueReference *copy = malloc(n * sizeof *vr);
    if (copy == NULL) return NULL;
    cache->next = (cache->next + 1) % N_SLOTS;
    memcpy(copy, vr, n * sizeof *vr);
    free(s->vr);
    forget_access(s);
    s->vr = copy;
    s->n = n;
    s->key = ++c->last_key;
    return s;
}

static void forget_accessors(VrCache *cache) {
    for (int i = 0; i < N_SLOTS; ++i) forget_access(&cache->slot[i]);
}

static void free_cache(VrCache *cache) { /* with the GIL */
    for (int i = 0; i < N_SLOTS; ++i) {
        free(cache->slot[i].vr);
        forget_access(&cache->slot[i]);
    }
}

/* Queue a message for the host's logger (delivered by flush_log). Called with or without
 * the GIL, only by the thread running the instance's call; from Python too (bridge_log). */
#define INTERRUPT_REQUEST 100 /* bridge_log's pseudo status (bridge.INTERRUPT) */
static void host_log(Component *c, int status, const char *category, const char *message) {
    if (c == NULL || message == NULL) return;
    if (status == INTERRUPT_REQUEST) {
        c->interrupt = 1;
        return;
    }
    if (status > (int)c->worst_logged) c->worst_logged = (fmi2Status)status;
    if (status >= fmi2Error) snprintf(c->last_error, sizeof c->last_error, "%s", message);
    if (c->cb.logger == NULL) return;
    char text[LOG_MAX];
    ec_log_text(message, 1, text);
    if (category == NULL || strlen(category) > 63) category = "logAll";
    size_t len = strlen(text) + 1, clen = strlen(category) + 1;
    Message *m = malloc(sizeof *m + len + clen);
    if (m == NULL) return;
    m->next = NULL;
    m->status = (fmi2Status)status;
    memcpy(m->text, text, len);
    m->category = m->text + len;
    memcpy(m->category, category, clen);
    if (c->log_tail) c->log_tail->next = m; else c->log_head = m;
    c->log_tail = m;
}

/* Deliver the queued messages: called with no GIL and no lock of ours held, so a
 * logger that takes a host mutex or calls back into Python cannot deadlock with us. */
static void flush_log(Component *c) {
    Message *m = c->log_head;
    c->log_head = c->log_tail = NULL;
    while (m != NULL) {
        Message *next = m->next;
        c->cb.logger(c->cb.componentEnvironment, c->name, m->status, m->category, m->text);
        free(m);
        m = next;
    }
    if (c->interrupt) { /* after the logger: the host's Python sees its Ctrl-C when our call returns */
        c->interrupt = 0;
        py.ErrSetInterrupt();
    }
}

/* Entry point for the bridge (ctypes): (component, status, category, message). */
static void bridge_log(void *component, int status, const char *category, const char *message) {
    host_log((Component *)component, status, category, message);
}

static void component_logf(Component *c, fmi2Status status, const char *fmt, ...) {
    char message[MESSAGE_MAX];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    host_log(c, status, status >= fmi2Error ? "logStatusError" : "logStatusWarning", message);
}

/* Log before an instance exists (no GIL held): queued in a stand-in and delivered. */
static void host_logf(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status,
                      const char *fmt, ...) {
    char message[MESSAGE_MAX];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    Component tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.name = (char *)(name ? name : "");
    if (cb != NULL) tmp.cb = *cb;
    host_log(&tmp, status, status >= fmi2Error ? "logStatusError" : "logStatusWarning", message);
    flush_log(&tmp);
}

static char *copy_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *copy = malloc(n);
    if (copy) memcpy(copy, s, n);
    return copy;
}

/* ------------------------------------------------------------------ resource URI (RFC 3986) */
/* fmuResourceLocation -> local directory (malloc'd, no trailing '/'), or NULL: ec_resource_dir
 * (fmus/native/ec_text.h), and a location is required (the build record is there). */
static char *resource_dir(const char *location, const char **problem) {
    if (location == NULL || *location == '\0') {
        *problem = "the host passed no fmuResourceLocation";
        return NULL;
    }
    return ec_resource_dir(location, problem);
}

/* ------------------------------------------------------------------ build record (flat JSON) */
static char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    if (f == NULL) return NULL;
    size_t cap = 4096, len = 0;
    char *buf = malloc(cap);
    while (buf != NULL) {
        size_t got = fread(buf + len, 1, cap - len - 1, f);
        len += got;
        if (got == 0) break;
        if (len + 1 == cap) {
            char *bigger = realloc(buf, cap *= 2);
            if (bigger == NULL) { free(buf); buf = NULL; break; }
            buf = bigger;
        }
    }
    fclose(f);
    if (buf) buf[len] = '\0';
    return buf;
}

static void put_utf8(char **out, const char *end, unsigned long cp) {
    char tmp[4];
    int n;
    if (cp < 0x80) { tmp[0] = (char)cp; n = 1; }
    else if (cp < 0x800) { tmp[0] = (char)(0xC0 | (cp >> 6)); tmp[1] = (char)(0x80 | (cp & 0x3F)); n = 2; }
    else if (cp < 0x10000) {
        tmp[0] = (char)(0xE0 | (cp >> 12)); tmp[1] = (char)(0x80 | ((cp >> 6) & 0x3F));
        tmp[2] = (char)(0x80 | (cp & 0x3F)); n = 3;
    } else {
        tmp[0] = (char)(0xF0 | (cp >> 18)); tmp[1] = (char)(0x80 | ((cp >> 12) & 0x3F));
        tmp[2] = (char)(0x80 | ((cp >> 6) & 0x3F)); tmp[3] = (char)(0x80 | (cp & 0x3F)); n = 4;
    }
    for (int i = 0; i < n && *out < end; ++i) *(*out)++ = tmp[i];
}

static long parse_hex4(const char *s) {
    long v = 0;
    for (int i = 0; i < 4; ++i) {
        int h = ec_hex_value(s[i]);
        if (h < 0) return -1;
        v = v * 16 + h;
    }
    return v;
}

/* The string value of "key" in a JSON text written by json.dumps (keys are unique);
 * 1 if found, 0 if absent or not a string. */
static int json_string(const char *json, const char *key, char *out, size_t size) {
    char pattern[128];
    snprintf(pattern, sizeof pattern, "\"%s\"", key);
    const char *p = strstr(json, pattern);
    if (p == NULL || size == 0) return 0;
    p += strlen(pattern);
    while (*p == ' ' || *p == '\n' || *p == '\r' || *p == '\t') ++p;
    if (*p++ != ':') return 0;
    while (*p == ' ' || *p == '\n' || *p == '\r' || *p == '\t') ++p;
    if (*p++ != '"') return 0;
    char *o = out, *end = out + size - 1;
    while (*p && *p != '"' && o < end) {
        if (*p != '\\') { *o++ = *p++; continue; }
        ++p;
        switch (*p) {
        case 'n': *o++ = '\n'; break;
        case 't': *o++ = '\t'; break;
        case 'r': *o++ = '\r'; break;
        case 'b': *o++ = '\b'; break;
        case 'f': *o++ = '\f'; break;
        case 'u': {
            long cp = parse_hex4(p + 1);
            if (cp < 0) return 0;
            p += 4;
            if (cp >= 0xD800 && cp < 0xDC00 && p[1] == '\\' && p[2] == 'u') {
                long lo = parse_hex4(p + 3);
                if (lo >= 0xDC00 && lo < 0xE000) {
                    cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
                    p += 6;
                }
            }
            put_utf8(&o, end, (unsigned long)cp);
            break;
        }
        case '\0': return 0;
        default: *o++ = *p; break; /* \" \\ \/ */
        }
        ++p;
    }
    *o = '\0';
    return *p == '"';
}

/* ------------------------------------------------------------------ starting Python */
static int resolve_api(void *lib, const char **missing) {
#define RESOLVE(field, symbol) \
    if ((*(void **)(&py.field) = dlsym(lib, symbol)) == NULL) { *missing = symbol; return 0; }
    RESOLVE(IsInitialized, "Py_IsInitialized")
    RESOLVE(InitializeEx, "Py_InitializeEx")
    RESOLVE(DecodeLocale, "Py_DecodeLocale")
    RESOLVE(GetVersion, "Py_GetVersion")
    RESOLVE(EvalSaveThread, "PyEval_SaveThread")
    RESOLVE(GILStateEnsure, "PyGILState_Ensure")
    RESOLVE(GILStateRelease, "PyGILState_Release")
    RESOLVE(ImportModule, "PyImport_ImportModule")
    RESOLVE(GetAttrString, "PyObject_GetAttrString")
    RESOLVE(CallObject, "PyObject_CallObject")
    RESOLVE(VaBuildValue, "Py_VaBuildValue")
    RESOLVE(LongAsLongLong, "PyLong_AsLongLong")
    RESOLVE(LongAsVoidPtr, "PyLong_AsVoidPtr")
    RESOLVE(ObjectIsTrue, "PyObject_IsTrue")
    RESOLVE(UnicodeDecodeFSDefault, "PyUnicode_DecodeFSDefault")
    RESOLVE(ListInsert, "PyList_Insert")
    RESOLVE(IncRef, "Py_IncRef")
    RESOLVE(DecRef, "Py_DecRef")
    RESOLVE(ErrOccurred, "PyErr_Occurred")
    RESOLVE(ErrFetch, "PyErr_Fetch")
    RESOLVE(ErrClear, "PyErr_Clear")
    RESOLVE(ErrSetInterrupt, "PyErr_SetInterrupt")
    RESOLVE(ObjectStr, "PyObject_Str")
    RESOLVE(UnicodeAsUTF8, "PyUnicode_AsUTF8")
    RESOLVE(GILStateGetThisThreadState, "PyGILState_GetThisThreadState")
    RESOLVE(EvalRestoreThread, "PyEval_RestoreThread")
    RESOLVE(ThreadStateClear, "PyThreadState_Clear")
    RESOLVE(ThreadStateDeleteCurrent, "PyThreadState_DeleteCurrent")
    RESOLVE(TupleNew, "PyTuple_New")
    RESOLVE(TupleSetItem, "PyTuple_SetItem")
    RESOLVE(TupleSize, "PyTuple_Size")
    RESOLVE(TupleGetItem, "PyTuple_GetItem")
    RESOLVE(FloatFromDouble, "PyFloat_FromDouble")
    RESOLVE(FloatAsDouble, "PyFloat_AsDouble")
#undef RESOLVE
    /* deprecated since 3.11, still exported; optional (PYTHONHOME works without it) */
    *(void **)(&py.SetPythonHome) = dlsym(lib, "Py_SetPythonHome");
    /* public from 3.13, private before; optional (only the thread-exit cleanup asks) */
    if ((*(void **)(&py.IsFinalizing) = dlsym(lib, "Py_IsFinalizing")) == NULL)
        *(void **)(&py.IsFinalizing) = dlsym(lib, "_Py_IsFinalizing");
    return 1;
}

/* "3.11" from "3.11.7 (main, ...)" */
static void major_minor(const char *version, char *out, size_t size) {
    size_t i = 0;
    int dots = 0;
    while (version[i] && i + 1 < size) {
        if (version[i] == '.' && ++dots == 2) break;
        if (version[i] == ' ') break;
        out[i] = version[i];
        ++i;
    }
    out[i] = '\0';
}

/* Make an interpreter available; on failure write one line saying what is missing
 * and how to fix it. Called under init_lock. */
static int start_python(const char *record, const char *fmu, char *why, size_t size) {
    const char *missing = NULL;
    void *global = dlopen(NULL, RTLD_NOW);
    int (*probe)(void) = NULL;
    if (global) *(void **)(&probe) = dlsym(global, "Py_IsInitialized"); /* the POSIX idiom */
    if (probe != NULL && probe()) {
        /* a Python host (FMPy, libcosimpy ...): use its interpreter */
        if (!resolve_api(global, &missing)) {
            snprintf(why, size, "%s: the host's Python lacks the C-API function %s", fmu, missing);
            return 0;
        }
        return 1;
    }
    char libpython[4096] = "", version[64] = "", home[4096] = "", running[64];
    const char *override = getenv("ELEVCOSIM_LIBPYTHON");
    json_string(record, "libpython", libpython, sizeof libpython);
    json_string(record, "python_version", version, sizeof version);
    json_string(record, "python_home", home, sizeof home);
    const char *path = override && *override ? override : libpython;
    if (*path == '\0') {
        snprintf(why, size, "%s: no shared libpython was found when the FMU was built (Python %s "
                 "linked statically): install the shared library (Debian: apt-get install libpython%s) "
                 "and set ELEVCOSIM_LIBPYTHON=/path/to/libpython%s.so, or load the FMU from a Python host",
                 fmu, version, version, version);
        return 0;
    }
    void *lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (lib == NULL) {
        snprintf(why, size, "%s: cannot load libpython %s (%s): install Python %s with its shared "
                 "library (Debian: apt-get install libpython%s) or set ELEVCOSIM_LIBPYTHON to a "
                 "libpython%s.so", fmu, path, dlerror(), version, version, version);
        return 0;
    }
    if (!resolve_api(lib, &missing)) {
        snprintf(why, size, "%s: %s is not a usable libpython (no %s): set ELEVCOSIM_LIBPYTHON to a "
                 "libpython%s.so", fmu, path, missing, version);
        return 0;
    }
    if (py.IsInitialized()) return 1; /* loaded by someone else in this process */
    major_minor(py.GetVersion(), running, sizeof running);
    const char *site = getenv("ELEVCOSIM_SITE_PACKAGES");
    if (*version && strcmp(running, version) != 0 && !(site && *site)) {
        snprintf(why, size, "%s: %s is Python %s but the FMU's packages are for Python %s: set "
                 "ELEVCOSIM_LIBPYTHON to a libpython%s.so, or ELEVCOSIM_SITE_PACKAGES to the "
                 "site-packages of a Python %s environment with numpy and scipy",
                 fmu, path, running, version, version, running);
        return 0;
    }
    /* the recorded home belongs to the recorded libpython: not used with another one */
    const char *home_override = getenv("ELEVCOSIM_PYTHONHOME");
    const char *chosen_home = home_override && *home_override ? home_override
                              : (override && *override ? "" : home);
    if (*chosen_home && getenv("PYTHONHOME") == NULL && py.SetPythonHome != NULL) {
        py_home = py.DecodeLocale(chosen_home, NULL);
        if (py_home) py.SetPythonHome(py_home);
    }
    py.InitializeEx(0);
    if (!py.IsInitialized()) {
        snprintf(why, size, "%s: Python %s (%s) failed to start", fmu, running, path);
        return 0;
    }
    py_embedded = 1;
    py.EvalSaveThread(); /* release the GIL: every call takes it with PyGILState_Ensure */
    return 1;
}

/* ------------------------------------------------------------------ calling the bridge */
static PyObject *call(PyObject *method, const char *format, ...) {
    va_list args;
    va_start(args, format);
    PyObject *arguments = py.VaBuildValue(format, args);
    va_end(args);
    if (arguments == NULL) return NULL;
    PyObject *result = py.CallObject(method, arguments);
    py.DecRef(arguments);
    return result;
}

/* "Type: message" of the pending Python exception, which is cleared (never printed:
 * PyErr_Print ends the process on SystemExit). With the GIL. */
static void take_error(char *out, size_t size) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.ErrFetch(&type, &value, &tb);
    const char *kind = "unknown error", *text = "";
    PyObject *type_name = type ? py.GetAttrString(type, "__name__") : NULL;
    PyObject *value_text = value ? py.ObjectStr(value) : NULL;
    if (type_name) kind = py.UnicodeAsUTF8(type_name);
    if (value_text) text = py.UnicodeAsUTF8(value_text);
    snprintf(out, size, "%s%s%s", kind ? kind : "?", text && *text ? ": " : "", text ? text : "");
    if (type_name) py.DecRef(type_name);
    if (value_text) py.DecRef(value_text);
    if (type) py.DecRef(type);
    if (value) py.DecRef(value);
    if (tb) py.DecRef(tb);
    if (py.ErrOccurred()) py.ErrClear(); /* from formatting it */
}

/* A Python exception escaped the bridge (a bug there): fmi2Error with its text. */
static fmi2Status escaped(Component *c, const char *function) {
    char why[MESSAGE_MAX] = "no exception set";
    if (py.ErrOccurred()) take_error(why, sizeof why);
    component_logf(c, fmi2Error, "%s: %s: internal error in the Python bridge: %s", c->name, function, why);
    return fmi2Error;
}

static fmi2Status to_status(Component *c, PyObject *result, const char *function) {
    if (result == NULL) return escaped(c, function);
    long long status = py.LongAsLongLong(result);
    py.DecRef(result);
    if (status < fmi2OK || status > fmi2Fatal) return escaped(c, function);
    return (fmi2Status)status;
}

/* ------------------------------------------------------------------ host threads
 * PyGILState_Ensure in a thread without a Python thread state makes one and the
 * matching Release destroys it: ~10 us per call from a host's worker thread. The first
 * call of such a thread makes one that stays (an outer Ensure never released; the GIL
 * is released with PyEval_SaveThread), so every call costs the same in every thread.
 * A pthread key destructor deletes it when the thread exits. */
static pthread_key_t thread_key;
static pthread_once_t thread_key_once = PTHREAD_ONCE_INIT;
static int thread_key_ok = 0;

/* At thread exit (glibc has already cleared Python's own key, so the state is ours to find) */
static void drop_thread_state(void *tstate) {
    if (!py.IsInitialized() || (py.IsFinalizing != NULL && py.IsFinalizing())) return;
    py.EvalRestoreThread(tstate);
    py.ThreadStateClear(tstate);
    py.ThreadStateDeleteCurrent(); /* and releases the GIL */
}

static void make_thread_key(void) { thread_key_ok = pthread_key_create(&thread_key, drop_thread_state) == 0; }

/* dlclose: a destructor must not point into unmapped code (kept states then leak) */
__attribute__((destructor)) static void forget_thread_key(void) {
    if (thread_key_ok) pthread_key_delete(thread_key);
    thread_key_ok = 0;
}

static int take_gil(void) {
    if (py.GILStateGetThisThreadState() == NULL) {
        pthread_once(&thread_key_once, make_thread_key);
        if (thread_key_ok) {
            py.GILStateEnsure();
            void *tstate = py.EvalSaveThread();
            if (pthread_setspecific(thread_key, tstate) != 0) { /* no cleanup possible: per call then */
                py.EvalRestoreThread(tstate);
                py.GILStateRelease(1);
            }
        }
    }
    return py.GILStateEnsure();
}

/* ------------------------------------------------------------------ calls in states */
/* fmi2Error for a call the state machine does not allow (nothing is done). */
static fmi2Status illegal(Component *c, const char *function) {
    if (c->state == S_ERROR)
        component_logf(c, fmi2Error, "%s: %s is not allowed in state Error (illegal call sequence): the "
                       "instance is in an error state since \"%s\"; call fmi2Reset or restore a saved FMU state",
                       c->name, function, c->reason);
    else
        component_logf(c, fmi2Error, "%s: %s is not allowed in state %s (illegal call sequence)", c->name,
                       function, state_name(c->state));
    flush_log(c);
    return fmi2Error;
}

/* The state after a bridge call that returned `status` (the function's own transition
 * on success is applied by the caller). */
static void after_call(Component *c, fmi2Status status) {
    if (status == fmi2Fatal) {
        c->state = S_FATAL;
    } else if (status == fmi2Error && c->state != S_ERROR) {
        c->state = S_ERROR;
        memcpy(c->reason, c->last_error, sizeof c->reason);
    }
}

/* A status never says OK (or Warning) when a message of its call says error. */
static fmi2Status finish(Component *c, fmi2Status status) {
    if (c->worst_logged >= fmi2Error && status <= fmi2Warning) status = c->worst_logged;
    return status;
}

#define BEGIN(function, allowed)                             \
    Component *c = (Component *)component;                   \
    const char *fname = function;                            \
    if (c == NULL) return fmi2Error;                         \
    if (!(c->state & (allowed))) return illegal(c, fname);   \
    c->worst_logged = fmi2OK;                                \
    int gil = take_gil();                                    \
    fmi2Status status;
/* with a transition: `status` from the bridge moves the state machine */
#define END_MOVING                                           \
    status = finish(c, status);                              \
    after_call(c, status);                                   \
    py.GILStateRelease(gil);                                 \
    if (c->log_head) flush_log(c);                           \
    return status;
/* without: a failed call leaves the instance as it was (state functions, logging) */
#define END                                                  \
    status = finish(c, status);                              \
    py.GILStateRelease(gil);                                 \
    if (c->log_head) flush_log(c);                           \
    return status;

/* fmi2Error with a message for a bad argument (no Python involved). */
static fmi2Status bad_argument(Component *c, const char *function, const char *what) {
    component_logf(c, fmi2Error, "%s: %s: %s", c->name, function, what);
    return fmi2Error;
}

/* ------------------------------------------------------------------ FMI 2.0 */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_component(Component *c) { /* with the GIL if c->bridge */
    if (c == NULL) return;
    if (c->bridge != NULL) {
        for (int i = 0; i < N_METHODS; ++i)
            if (c->method[i]) py.DecRef(c->method[i]);
        py.DecRef(c->bridge);
    }
    free_cache(&c->get_cache);
    free_cache(&c->set_cache);
    free(c->name);
    free(c);
}

/* A string argument of fmi2Instantiate that is not UTF-8: one line saying so (else NULL). */
static int not_utf8(const fmi2CallbackFunctions *functions, const char *name, const char *what,
                    const char *value) {
    long at = value ? ec_utf8_invalid_at(value, NULL) : -1;
    if (at < 0) return 0;
    host_logf(functions, name, fmi2Error, "fmi2Instantiate: the %s is not valid UTF-8 (byte 0x%02X at "
              "offset %ld): FMI 2.0 strings are UTF-8", what, (unsigned)(unsigned char)value[at], at);
    return 1;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "";
    if (not_utf8(functions, "(instance name not UTF-8)", "instance name", name) ||
        not_utf8(functions, name, "GUID", fmuGUID))
        return NULL;
    if (fmuType != fmi2CoSimulation) {
        host_logf(functions, name, fmi2Error, "%s: this FMU supports Co-Simulation only", name);
        return NULL;
    }
    const char *problem = NULL;
    char *dir = resource_dir(fmuResourceLocation, &problem);
    if (dir == NULL) {
        host_logf(functions, name, fmi2Error, "%s: %s (fmuResourceLocation=%s)", name, problem,
                  fmuResourceLocation ? fmuResourceLocation : "NULL");
        return NULL;
    }
    size_t len = strlen(dir) + sizeof RECORD_FILE + 2;
    char *record_path = malloc(len);
    char *record = NULL;
    if (record_path) {
        snprintf(record_path, len, "%s/%s", dir, RECORD_FILE);
        record = read_file(record_path);
    }
    char fmu[256] = "", bridge_module[256] = "";
    if (record == NULL || !json_string(record, "bridge_module", bridge_module, sizeof bridge_module)) {
        host_logf(functions, name, fmi2Error, "%s: cannot read %s (%s): the FMU is incomplete or the "
                  "resource location is wrong", name, record_path ? record_path : RECORD_FILE,
                  record ? "no bridge_module" : strerror(errno));
        free(record); free(record_path); free(dir);
        return NULL;
    }
    json_string(record, "model_identifier", fmu, sizeof fmu);
    char why[MESSAGE_MAX] = "";
    pthread_mutex_lock(&init_lock);
    if (!py_ready) py_ready = start_python(record, *fmu ? fmu : name, why, sizeof why);
    int ready = py_ready;
    pthread_mutex_unlock(&init_lock);
    free(record);
    free(record_path);
    if (!ready) {
        host_logf(functions, name, fmi2Error, "%s", why);
        free(dir);
        return NULL;
    }
    Component *c = calloc(1, sizeof *c);
    if (c == NULL || (c->name = copy_string(name)) == NULL) {
        free(c); free(dir);
        host_logf(functions, name, fmi2Error, "%s: out of memory", name);
        return NULL;
    }
    if (functions) c->cb = *functions;
    c->state = S_INSTANTIATED;
    int gil = take_gil();
    PyObject *module = NULL, *factory = NULL, *bridge = NULL;
    PyObject *sys = py.ImportModule("sys");
    PyObject *path = sys ? py.GetAttrString(sys, "path") : NULL;
    PyObject *entry = path ? py.UnicodeDecodeFSDefault(dir) : NULL;
    /* the bridge removes this entry again once it has imported the FMU's modules */
    if (entry && py.ListInsert(path, 0, entry) == 0) module = py.ImportModule(bridge_module);
    if (module) factory = py.GetAttrString(module, "instantiate");
    if (factory)
        bridge = call(factory, "(NsssiiKKi)", entry, name, fmuGUID ? fmuGUID : "",
                      fmuResourceLocation, (int)visible, (int)loggingOn,
                      (unsigned long long)(uintptr_t)&bridge_log,
                      (unsigned long long)(uintptr_t)c, py_embedded);
    else if (entry)
        py.DecRef(entry);
    entry = NULL; /* "N" stole it */
    if (bridge == NULL && py.ErrOccurred()) {
        take_error(why, sizeof why);
        component_logf(c, fmi2Error, "%s: cannot start the Python bridge %s from %s: %s", name,
                       bridge_module, dir, why);
    }
    int ok = bridge != NULL && py.ObjectIsTrue(bridge) == 1;
    if (ok) {
        c->bridge = bridge;
        for (int i = 0; i < N_METHODS && ok; ++i)
            ok = (c->method[i] = py.GetAttrString(bridge, METHOD_NAMES[i])) != NULL;
        if (!ok) {
            take_error(why, sizeof why);
            component_logf(c, fmi2Error, "%s: the Python bridge %s is incomplete: %s", name, bridge_module, why);
        }
    } else if (bridge != NULL) {
        py.DecRef(bridge); /* None: the bridge logged why */
    }
    if (factory) py.DecRef(factory);
    if (module) py.DecRef(module);
    if (path) py.DecRef(path);
    if (sys) py.DecRef(sys);
    if (!ok && py.ErrOccurred()) py.ErrClear();
    Message *messages = c->log_head;
    int interrupt = c->interrupt;
    c->log_head = c->log_tail = NULL;
    c->interrupt = 0;
    if (!ok) free_component(c);
    py.GILStateRelease(gil);
    free(dir);
    Component out; /* the messages, delivered without the GIL */
    memset(&out, 0, sizeof out);
    out.name = (char *)name;
    if (functions) out.cb = *functions;
    out.log_head = messages;
    out.interrupt = interrupt;
    flush_log(&out);
    return ok ? (fmi2Component)c : NULL;
}

void fmi2FreeInstance(fmi2Component component) {
    Component *c = (Component *)component;
    if (c == NULL) return;
    int gil = take_gil();
    if (c->bridge) {
        PyObject *r = call(c->method[M_FREE], "()");
        if (r) py.DecRef(r); else escaped(c, "fmi2FreeInstance");
    }
    Message *messages = c->log_head;
    c->log_head = c->log_tail = NULL;
    Component out = *c; /* logger and name, for the last messages */
    out.log_head = messages;
    char *name = c->name;
    c->name = NULL;
    free_component(c);
    py.GILStateRelease(gil);
    out.name = name;
    flush_log(&out);
    free(name);
}

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", S_ALIVE)
    if (nCategories > 0 && categories == NULL) {
        status = bad_argument(c, fname, "NULL categories with nCategories > 0");
    } else {
        status = to_status(c, call(c->method[M_DEBUG_LOGGING], "(inK)", (int)loggingOn, (ptrdiff_t)nCategories,
                                   (unsigned long long)(uintptr_t)categories), fname);
    }
    END
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    BEGIN("fmi2SetupExperiment", S_INSTANTIATED)
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime && isfinite(stopTime))) ||
        (toleranceDefined && !(tolerance > 0 && isfinite(tolerance)))) {
        char what[256];
        snprintf(what, sizeof what, "startTime=%g, stopTime=%g (defined: %d), tolerance=%g (defined: %d): "
                 "times must be finite, stop >= start, tolerance > 0", startTime, stopTime, (int)stopTimeDefined,
                 tolerance, (int)toleranceDefined);
        status = bad_argument(c, fname, what);
    } else {
        status = to_status(c, call(c->method[M_SETUP], "(iddid)", (int)toleranceDefined, tolerance,
                                   startTime, (int)stopTimeDefined, stopTime), fname);
    }
    END_MOVING
}

/* A life-cycle call; `next`: the state after success. */
static fmi2Status simple(fmi2Component component, int method, const char *function, int allowed, int next) {
    BEGIN(function, allowed)
    status = to_status(c, call(c->method[method], "()"), fname);
    if (status <= fmi2Warning) c->state = next;
    END_MOVING
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return simple(c, M_ENTER_INIT, "fmi2EnterInitializationMode", S_INSTANTIATED, S_INIT);
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return simple(c, M_EXIT_INIT, "fmi2ExitInitializationMode", S_INIT, S_STEP_COMPLETE);
}
fmi2Status fmi2Terminate(fmi2Component c) {
    return simple(c, M_TERMINATE, "fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED, S_TERMINATED);
}
fmi2Status fmi2Reset(fmi2Component component) {
    BEGIN("fmi2Reset", S_ALIVE)
    /* the accessors belong to the slave object that fmi2Reset replaces */
    forget_accessors(&c->get_cache);
    forget_accessors(&c->set_cache);
    status = to_status(c, call(c->method[M_RESET], "()"), fname);
    if (status <= fmi2Warning) c->state = S_INSTANTIATED;
    END_MOVING
}

static fmi2Status transfer(fmi2Component component, int method, const fmi2ValueReference vr[],
                           size_t nvr, const void *value, const char *function, int allowed) {
    BEGIN(function, allowed)
    if (nvr == 0) {
        status = fmi2OK;
    } else if (vr == NULL || value == NULL) {
        status = bad_argument(c, fname, "NULL value reference or value array");
    } else {
        status = to_status(c, call(c->method[method], "(KnK)", (unsigned long long)(uintptr_t)vr,
                                   (ptrdiff_t)nvr, (unsigned long long)(uintptr_t)value), fname);
    }
    END_MOVING
}

/* The slot's accessor, asked for once (bridge.real_access(setter, vr address, n)
 * returns a callable, or None for a list the generic path must handle). */
static PyObject *slot_access(Component *c, Slot *s, int setter, const fmi2ValueReference vr[], size_t n) {
    if (s == NULL) return NULL;
    if (!s->asked) {
        s->asked = 1;
        PyObject *a = call(c->method[M_REAL_ACCESS], "(iKn)", setter, (unsigned long long)(uintptr_t)vr,
                           (ptrdiff_t)n);
        if (a == NULL) {
            py.ErrClear(); /* the generic path reports any problem with the list */
        } else if (py.ObjectIsTrue(a) == 1) {
            s->access = a;
        } else {
            py.DecRef(a);
        }
    }
    return s->access;
}

/* The hot path: the slot's accessor get() (or bridge.get_real(key, vr address, n))
 * returns a tuple of n floats (an empty one after logging an error). */
fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    BEGIN("fmi2GetReal", S_READABLE)
    status = fmi2OK;
    if (nvr != 0 && (vr == NULL || value == NULL)) {
        status = bad_argument(c, fname, "NULL value reference or value array");
    } else if (nvr != 0) {
        Slot *s = vr_slot(c, &c->get_cache, vr, nvr);
        PyObject *get = slot_access(c, s, 0, vr, nvr);
        PyObject *r = get != NULL ? py.CallObject(get, NULL)
                                  : call(c->method[M_GET_REAL], "(LKn)", s ? s->key : -1LL,
                                         (unsigned long long)(uintptr_t)vr, (ptrdiff_t)nvr);
        if (r == NULL) {
            status = escaped(c, fname);
        } else {
            if (py.TupleSize(r) != (ptrdiff_t)nvr) {
                if (py.ErrOccurred()) py.ErrClear();
                status = fmi2Error; /* the bridge logged why */
            } else {
                for (size_t i = 0; i < nvr; ++i) value[i] = py.FloatAsDouble(py.TupleGetItem(r, (ptrdiff_t)i));
                if (py.ErrOccurred()) {
                    py.ErrClear();
                    status = bad_argument(c, fname, "a value is not a number");
                }
            }
            py.DecRef(r);
        }
    }
    END_MOVING
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return transfer(c, M_GET_INTEGER, vr, nvr, value, "fmi2GetInteger", S_READABLE);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return transfer(c, M_GET_BOOLEAN, vr, nvr, value, "fmi2GetBoolean", S_READABLE);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return transfer(c, M_GET_STRING, vr, nvr, value, "fmi2GetString", S_READABLE);
}
/* set(*values) of the slot's accessor (values: the tuple of n floats, passed as the
 * argument tuple itself), or bridge.set_real(key, vr address, n, values) -> status */
fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    BEGIN("fmi2SetReal", S_WRITABLE)
    status = fmi2OK;
    if (nvr != 0 && (vr == NULL || value == NULL)) {
        status = bad_argument(c, fname, "NULL value reference or value array");
    } else if (nvr != 0) {
        PyObject *values = py.TupleNew((ptrdiff_t)nvr);
        for (size_t i = 0; values != NULL && i < nvr; ++i) {
            PyObject *x = py.FloatFromDouble(value[i]);
            if (x == NULL || py.TupleSetItem(values, (ptrdiff_t)i, x) != 0) { /* SetItem steals x */
                py.DecRef(values);
                values = NULL;
            }
        }
        Slot *s = values != NULL ? vr_slot(c, &c->set_cache, vr, nvr) : NULL;
        PyObject *set = slot_access(c, s, 1, vr, nvr);
        if (values == NULL) {
            status = escaped(c, fname);
        } else if (set != NULL) {
            status = to_status(c, py.CallObject(set, values), fname);
            py.DecRef(values);
        } else {
            status = to_status(c, call(c->method[M_SET_REAL], "(LKnN)", s ? s->key : -1LL,
                                       (unsigned long long)(uintptr_t)vr, (ptrdiff_t)nvr, values), fname);
        }
    }
    END_MOVING
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return transfer(c, M_SET_INTEGER, vr, nvr, value, "fmi2SetInteger", S_WRITABLE);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return transfer(c, M_SET_BOOLEAN, vr, nvr, value, "fmi2SetBoolean", S_WRITABLE);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    return transfer(c, M_SET_STRING, vr, nvr, value, "fmi2SetString", S_WRITABLE);
}

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    BEGIN("fmi2DoStep", S_STEP_COMPLETE)
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize) ||
        !isfinite(currentCommunicationPoint)) {
        char what[160];
        snprintf(what, sizeof what, "doStep(t=%.17g, h=%.17g) refused: the step size must be > 0 and both "
                 "finite", currentCommunicationPoint, communicationStepSize);
        status = bad_argument(c, fname, what);
        END
    }
    /* the argument tuple built directly (no format parsing: this is the per-step call) */
    PyObject *args = py.TupleNew(2), *t = py.FloatFromDouble(currentCommunicationPoint),
             *h = py.FloatFromDouble(communicationStepSize);
    if (args == NULL || t == NULL || h == NULL) {
        if (args) py.DecRef(args);
        if (t) py.DecRef(t);
        if (h) py.DecRef(h);
        status = escaped(c, fname);
    } else {
        py.TupleSetItem(args, 0, t); /* steals t, h */
        py.TupleSetItem(args, 1, h);
        status = to_status(c, py.CallObject(c->method[M_DO_STEP], args), fname);
        py.DecRef(args);
    }
    if (status == fmi2Discard) c->state = S_STEP_FAILED;
    END_MOVING
}

/* ------------------------------------------------------------------ FMU states
 * An fmi2FMUstate is a StateBox: one reference to the bridge's snapshot and the state
 * machine's state when it was taken (fmi2SetFMUstate returns to it). */
static StateBox *our_state(Component *c, fmi2FMUstate state, const char *function) {
    StateBox *box = (StateBox *)state;
    if (box == NULL) {
        bad_argument(c, function, "NULL FMU state");
        return NULL;
    }
    if (box->tag != STATE_TAG || box->snapshot == NULL) {
        bad_argument(c, function, "not an FMU state of this FMU (freed, or from another FMU)");
        return NULL;
    }
    return box;
}

/* Store a new snapshot in *state (FMI 2.0: a non-NULL *state is overwritten). */
static fmi2Status keep_state(Component *c, PyObject *snapshot, int machine, fmi2FMUstate *state,
                             const char *function) {
    if (snapshot == NULL) return escaped(c, function);
    if (py.ObjectIsTrue(snapshot) != 1) { /* None: the bridge logged why */
        py.DecRef(snapshot);
        return fmi2Error;
    }
    StateBox *box = (StateBox *)*state;
    if (box != NULL && box->tag == STATE_TAG) {
        if (box->snapshot) py.DecRef(box->snapshot);
    } else {
        box = malloc(sizeof *box);
        if (box == NULL) {
            py.DecRef(snapshot);
            return bad_argument(c, function, "out of memory");
        }
        box->tag = STATE_TAG;
    }
    box->snapshot = snapshot;
    box->machine = machine;
    *state = (fmi2FMUstate)box;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *state) {
    BEGIN("fmi2GetFMUstate", S_ALIVE)
    if (state == NULL)
        status = bad_argument(c, fname, "NULL FMU state pointer");
    else
        status = keep_state(c, call(c->method[M_GET_STATE], "(i)", c->state), c->state, state, fname);
    END
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate state) {
    BEGIN("fmi2SetFMUstate", S_ALIVE)
    StateBox *box = our_state(c, state, fname);
    if (box == NULL) {
        status = fmi2Error;
        END
    }
    status = to_status(c, call(c->method[M_SET_STATE], "(O)", box->snapshot), fname);
    if (status <= fmi2Warning) c->state = box->machine;
    END_MOVING
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *state) {
    BEGIN("fmi2FreeFMUstate", S_ALIVE)
    status = fmi2OK;
    fmi2FMUstate passed = (fmi2FMUstate)state;
    if (state != NULL && ((StateBox *)state)->tag == STATE_TAG)
        state = &passed; /* fmusim v0.0.39 passes the state itself (see fmi3FreeFMUState) */
    if (state == NULL) {
        status = bad_argument(c, fname, "NULL FMU state pointer");
    } else if (*state != NULL) {
        StateBox *box = our_state(c, *state, fname);
        if (box == NULL) {
            status = fmi2Error;
        } else {
            py.DecRef(box->snapshot);
            box->snapshot = NULL;
            box->tag = 0;
            free(box);
            *state = NULL;
        }
    }
    END
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate state, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", S_ALIVE)
    StateBox *box = size == NULL ? NULL : our_state(c, state, fname);
    if (size == NULL) {
        status = bad_argument(c, fname, "NULL size pointer");
    } else if (box == NULL) {
        status = fmi2Error;
    } else {
        PyObject *r = call(c->method[M_STATE_SIZE], "(O)", box->snapshot);
        long long n = r ? py.LongAsLongLong(r) : -1;
        if (r) py.DecRef(r); else escaped(c, fname);
        status = n >= 0 ? fmi2OK : fmi2Error;
        if (n >= 0) *size = (size_t)n;
    }
    END
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate", S_ALIVE)
    StateBox *box = bytes == NULL ? NULL : our_state(c, state, fname);
    if (bytes == NULL) {
        status = bad_argument(c, fname, "NULL byte buffer");
    } else if (box == NULL) {
        status = fmi2Error;
    } else {
        status = to_status(c, call(c->method[M_SERIALIZE], "(OKn)", box->snapshot,
                                   (unsigned long long)(uintptr_t)bytes, (ptrdiff_t)size), fname);
    }
    END
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    BEGIN("fmi2DeSerializeFMUstate", S_ALIVE)
    if (state == NULL || bytes == NULL) {
        status = bad_argument(c, fname, state == NULL ? "NULL FMU state pointer" : "NULL byte buffer");
    } else if (size > (size_t)PTRDIFF_MAX) {
        status = bad_argument(c, fname, "size out of range");
    } else {
        PyObject *snapshot = call(c->method[M_DESERIALIZE], "(Kn)", (unsigned long long)(uintptr_t)bytes,
                                  (ptrdiff_t)size);
        int machine = S_INSTANTIATED;
        if (snapshot != NULL && py.ObjectIsTrue(snapshot) == 1) {
            PyObject *m = py.GetAttrString(snapshot, "machine");
            machine = m ? (int)py.LongAsLongLong(m) : S_INSTANTIATED;
            if (m) py.DecRef(m);
            if (py.ErrOccurred()) py.ErrClear();
        }
        status = keep_state(c, snapshot, machine, state, fname);
    }
    END
}

static fmi2Status unsupported(fmi2Component component, const char *function) {
    Component *c = (Component *)component;
    if (c == NULL) return fmi2Error;
    component_logf(c, fmi2Error, "%s: %s is not supported by this FMU", c->name, function);
    flush_log(c);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
/* doStep never returns fmi2Pending: there is no step in progress to cancel */
fmi2Status fmi2CancelStep(fmi2Component component) {
    Component *c = (Component *)component;
    if (c == NULL) return fmi2Error;
    return illegal(c, "fmi2CancelStep");
}

/* doStep is synchronous (never fmi2Pending): no status to report; fmi2Discard as FMI allows */
#define STATUS_QUERY(function, type)                                                  \
    fmi2Status function(fmi2Component component, const fmi2StatusKind s, type *value) { \
        Component *c = (Component *)component;                                        \
        (void)s; (void)value;                                                         \
        if (c == NULL) return fmi2Error;                                              \
        if (!(c->state & (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)))           \
            return illegal(c, #function);                                             \
        return fmi2Discard;                                                           \
    }
STATUS_QUERY(fmi2GetStatus, fmi2Status)
STATUS_QUERY(fmi2GetRealStatus, fmi2Real)
STATUS_QUERY(fmi2GetIntegerStatus, fmi2Integer)
STATUS_QUERY(fmi2GetBooleanStatus, fmi2Boolean)
STATUS_QUERY(fmi2GetStringStatus, fmi2String)
