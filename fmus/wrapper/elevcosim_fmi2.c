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
 *  - No static destructors, no state that outlives dlclose except the interpreter.
 *
 * Portable C99 plus POSIX dlopen/pthreads; built by fmus/build.py with the system C
 * compiler. Only Linux x86-64 is packaged today.
 */
#include <errno.h>
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#include "fmi2Functions.h"

#define RECORD_FILE "elevcosim_python.json"
#define MESSAGE_MAX 2048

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
    void (*ErrPrint)(void);
    void (*ErrClear)(void);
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

typedef struct {
    char *name;
    fmi2CallbackFunctions cb;
    PyObject *bridge;              /* the Python instance object */
    PyObject *method[N_METHODS];   /* its bound methods, looked up once */
    VrCache get_cache, set_cache;
    long long last_key;
} Component;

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

/* Forward a message to the host's logger; the text is passed as a format without
 * arguments, so every '%' is doubled. Called from Python too (see bridge.py). */
static void host_log(Component *c, int status, const char *category, const char *message) {
    if (c == NULL || c->cb.logger == NULL || message == NULL) return;
    size_t n = strlen(message), extra = 0;
    for (size_t i = 0; i < n; ++i) extra += message[i] == '%';
    char *text = malloc(n + extra + 1);
    if (text == NULL) return;
    char *out = text;
    for (size_t i = 0; i < n; ++i) {
        *out++ = message[i];
        if (message[i] == '%') *out++ = '%';
    }
    *out = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->name, (fmi2Status)status,
                 category ? category : "logAll", text);
    free(text);
}

/* Entry point for the bridge (ctypes): (component, status, category, message). */
static void bridge_log(void *component, int status, const char *category, const char *message) {
    host_log((Component *)component, status, category, message);
}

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
}

static char *copy_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *copy = malloc(n);
    if (copy) memcpy(copy, s, n);
    return copy;
}

/* ------------------------------------------------------------------ resource URI (RFC 3986) */
static int hex_value(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* fmuResourceLocation -> local directory (malloc'd, no trailing '/'), or NULL.
 * Accepts file:///p, file://localhost/p, file:/p (percent-decoded) and, leniently,
 * a plain absolute path (taken as is). */
static char *resource_dir(const char *location, const char **problem) {
    *problem = NULL;
    if (location == NULL || *location == '\0') {
        *problem = "the host passed no fmuResourceLocation";
        return NULL;
    }
    const char *path = location;
    int encoded = 0;
    if (strncmp(location, "file:", 5) == 0) {
        encoded = 1;
        path = location + 5;
        if (strncmp(path, "//", 2) == 0) {
            const char *authority = path + 2, *slash = strchr(authority, '/');
            if (slash == NULL) { *problem = "the resource URI has no path"; return NULL; }
            size_t len = (size_t)(slash - authority);
            if (len != 0 && !(len == 9 && strncmp(authority, "localhost", 9) == 0)) {
                *problem = "the resource URI names a remote host (only local file: URIs are supported)";
                return NULL;
            }
            path = slash;
        }
    }
    if (*path != '/') { *problem = "the resource location is not an absolute file: URI"; return NULL; }
    size_t n = strlen(path);
    char *dir = malloc(n + 1), *out = dir;
    if (dir == NULL) { *problem = "out of memory"; return NULL; }
    for (size_t i = 0; i < n; ++i) {
        if (encoded && path[i] == '%') {
            int hi = i + 2 < n ? hex_value(path[i + 1]) : -1;
            int lo = hi >= 0 ? hex_value(path[i + 2]) : -1;
            if (hi < 0 || lo < 0) {
                free(dir);
                *problem = "the resource URI has an invalid percent-encoding";
                return NULL;
            }
            *out++ = (char)(hi * 16 + lo);
            i += 2;
        } else if (encoded && (path[i] == '?' || path[i] == '#')) {
            break; /* query or fragment: not part of the path */
        } else {
            *out++ = path[i];
        }
    }
    *out = '\0';
    while (out > dir + 1 && out[-1] == '/') *--out = '\0';
    return dir;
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
        int h = hex_value(s[i]);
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
    RESOLVE(ErrPrint, "PyErr_Print")
    RESOLVE(ErrClear, "PyErr_Clear")
    RESOLVE(TupleNew, "PyTuple_New")
    RESOLVE(TupleSetItem, "PyTuple_SetItem")
    RESOLVE(TupleSize, "PyTuple_Size")
    RESOLVE(TupleGetItem, "PyTuple_GetItem")
    RESOLVE(FloatFromDouble, "PyFloat_FromDouble")
    RESOLVE(FloatAsDouble, "PyFloat_AsDouble")
#undef RESOLVE
    /* deprecated since 3.11, still exported; optional (PYTHONHOME works without it) */
    *(void **)(&py.SetPythonHome) = dlsym(lib, "Py_SetPythonHome");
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

/* A Python exception escaped the bridge (a bug there, or KeyboardInterrupt/SystemExit). */
static fmi2Status escaped(Component *c, const char *function) {
    if (py.ErrOccurred()) py.ErrPrint();
    host_log(c, fmi2Error, "logStatusError",
             "internal error in the Python bridge (traceback on stderr)");
    (void)function;
    return fmi2Error;
}

static fmi2Status to_status(Component *c, PyObject *result, const char *function) {
    if (result == NULL) return escaped(c, function);
    long long status = py.LongAsLongLong(result);
    py.DecRef(result);
    if (status < fmi2OK || status > fmi2Fatal) return escaped(c, function);
    return (fmi2Status)status;
}

#define BEGIN(function)                                      \
    Component *c = (Component *)component;                   \
    if (c == NULL || c->bridge == NULL) return fmi2Error;    \
    int gil = py.GILStateEnsure();                           \
    const char *fname = function;                            \
    fmi2Status status;
#define END                                                  \
    py.GILStateRelease(gil);                                 \
    (void)fname;                                             \
    return status;

/* ------------------------------------------------------------------ FMI 2.0 */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_component(Component *c) {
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

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "";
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
    int gil = py.GILStateEnsure();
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
        py.ErrPrint();
        host_logf(functions, name, fmi2Error, "%s: cannot import the Python bridge %s from %s "
                  "(traceback on stderr)", name, bridge_module, dir);
    }
    int ok = bridge != NULL && py.ObjectIsTrue(bridge) == 1;
    if (ok) {
        c->bridge = bridge;
        for (int i = 0; i < N_METHODS && ok; ++i)
            ok = (c->method[i] = py.GetAttrString(bridge, METHOD_NAMES[i])) != NULL;
        if (!ok) {
            py.ErrPrint();
            host_logf(functions, name, fmi2Error, "%s: the Python bridge %s is incomplete", name,
                      bridge_module);
        }
    } else if (bridge != NULL) {
        py.DecRef(bridge); /* None: the bridge logged why */
    }
    if (factory) py.DecRef(factory);
    if (module) py.DecRef(module);
    if (path) py.DecRef(path);
    if (sys) py.DecRef(sys);
    if (!ok) free_component(c);
    py.GILStateRelease(gil);
    free(dir);
    return ok ? (fmi2Component)c : NULL;
}

void fmi2FreeInstance(fmi2Component component) {
    Component *c = (Component *)component;
    if (c == NULL) return;
    int gil = py.GILStateEnsure();
    if (c->bridge) {
        PyObject *r = call(c->method[M_FREE], "()");
        if (r) py.DecRef(r); else escaped(c, "fmi2FreeInstance");
    }
    free_component(c);
    py.GILStateRelease(gil);
}

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging")
    status = to_status(c, call(c->method[M_DEBUG_LOGGING], "(inK)", (int)loggingOn,
                               (ptrdiff_t)nCategories, (unsigned long long)(uintptr_t)categories), fname);
    END
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    BEGIN("fmi2SetupExperiment")
    status = to_status(c, call(c->method[M_SETUP], "(iddid)", (int)toleranceDefined, tolerance,
                               startTime, (int)stopTimeDefined, stopTime), fname);
    END
}

static fmi2Status simple(fmi2Component component, int method, const char *function) {
    BEGIN(function)
    status = to_status(c, call(c->method[method], "()"), fname);
    END
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return simple(c, M_ENTER_INIT, "fmi2EnterInitializationMode");
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return simple(c, M_EXIT_INIT, "fmi2ExitInitializationMode");
}
fmi2Status fmi2Terminate(fmi2Component c) { return simple(c, M_TERMINATE, "fmi2Terminate"); }
fmi2Status fmi2Reset(fmi2Component component) {
    BEGIN("fmi2Reset")
    /* the accessors belong to the slave object that fmi2Reset replaces */
    forget_accessors(&c->get_cache);
    forget_accessors(&c->set_cache);
    status = to_status(c, call(c->method[M_RESET], "()"), fname);
    END
}

static fmi2Status transfer(fmi2Component component, int method, const fmi2ValueReference vr[],
                           size_t nvr, const void *value, const char *function) {
    BEGIN(function)
    if (nvr == 0) {
        status = fmi2OK;
    } else if (vr == NULL || value == NULL) {
        host_log(c, fmi2Error, "logStatusError", "NULL value reference or value array");
        status = fmi2Error;
    } else {
        status = to_status(c, call(c->method[method], "(KnK)", (unsigned long long)(uintptr_t)vr,
                                   (ptrdiff_t)nvr, (unsigned long long)(uintptr_t)value), fname);
    }
    END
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
    BEGIN("fmi2GetReal")
    status = fmi2OK;
    if (nvr != 0 && (vr == NULL || value == NULL)) {
        host_log(c, fmi2Error, "logStatusError", "fmi2GetReal: NULL value reference or value array");
        status = fmi2Error;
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
                    host_log(c, fmi2Error, "logStatusError", "fmi2GetReal: a value is not a number");
                    status = fmi2Error;
                }
            }
            py.DecRef(r);
        }
    }
    END
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return transfer(c, M_GET_INTEGER, vr, nvr, value, "fmi2GetInteger");
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return transfer(c, M_GET_BOOLEAN, vr, nvr, value, "fmi2GetBoolean");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return transfer(c, M_GET_STRING, vr, nvr, value, "fmi2GetString");
}
/* set(*values) of the slot's accessor (values: the tuple of n floats, passed as the
 * argument tuple itself), or bridge.set_real(key, vr address, n, values) -> status */
fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    BEGIN("fmi2SetReal")
    status = fmi2OK;
    if (nvr != 0 && (vr == NULL || value == NULL)) {
        host_log(c, fmi2Error, "logStatusError", "fmi2SetReal: NULL value reference or value array");
        status = fmi2Error;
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
    END
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return transfer(c, M_SET_INTEGER, vr, nvr, value, "fmi2SetInteger");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return transfer(c, M_SET_BOOLEAN, vr, nvr, value, "fmi2SetBoolean");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    return transfer(c, M_SET_STRING, vr, nvr, value, "fmi2SetString");
}

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    BEGIN("fmi2DoStep")
    (void)noSetFMUStatePriorToCurrentPoint;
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
    END
}

/* An FMU state is a Python object; the C side holds one reference to it. A new
 * snapshot replaces *state (FMI 2.0: a non-NULL *state is overwritten). */
static fmi2Status keep_state(Component *c, PyObject *snapshot, fmi2FMUstate *state, const char *function) {
    if (snapshot == NULL) return escaped(c, function);
    if (py.ObjectIsTrue(snapshot) != 1) { /* None: the bridge logged why */
        py.DecRef(snapshot);
        return fmi2Error;
    }
    if (*state != NULL) py.DecRef((PyObject *)*state);
    *state = (fmi2FMUstate)snapshot;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *state) {
    BEGIN("fmi2GetFMUstate")
    status = state == NULL ? fmi2Error : keep_state(c, call(c->method[M_GET_STATE], "()"), state, fname);
    END
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate state) {
    BEGIN("fmi2SetFMUstate")
    if (state == NULL) {
        host_log(c, fmi2Error, "logStatusError", "fmi2SetFMUstate: NULL state");
        status = fmi2Error;
    } else {
        status = to_status(c, call(c->method[M_SET_STATE], "(O)", (PyObject *)state), fname);
    }
    END
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *state) {
    BEGIN("fmi2FreeFMUstate")
    if (state != NULL && *state != NULL) {
        py.DecRef((PyObject *)*state);
        *state = NULL;
    }
    status = fmi2OK;
    END
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate state, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize")
    if (state == NULL || size == NULL) {
        status = fmi2Error;
    } else {
        PyObject *r = call(c->method[M_STATE_SIZE], "(O)", (PyObject *)state);
        long long n = r ? py.LongAsLongLong(r) : -1;
        if (r) py.DecRef(r); else escaped(c, fname);
        status = n >= 0 ? fmi2OK : fmi2Error;
        if (n >= 0) *size = (size_t)n;
    }
    END
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate")
    if (state == NULL || bytes == NULL) {
        status = fmi2Error;
    } else {
        status = to_status(c, call(c->method[M_SERIALIZE], "(OKn)", (PyObject *)state,
                                   (unsigned long long)(uintptr_t)bytes, (ptrdiff_t)size), fname);
    }
    END
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    BEGIN("fmi2DeSerializeFMUstate")
    if (state == NULL || bytes == NULL)
        status = fmi2Error;
    else
        status = keep_state(c, call(c->method[M_DESERIALIZE], "(Kn)", (unsigned long long)(uintptr_t)bytes,
                                    (ptrdiff_t)size), state, fname);
    END
}

static fmi2Status unsupported(fmi2Component component, const char *function) {
    Component *c = (Component *)component;
    if (c == NULL) return fmi2Error;
    char message[256];
    snprintf(message, sizeof message, "%s is not supported by this FMU", function);
    host_log(c, fmi2Error, "logStatusError", message);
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
fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

/* doStep is synchronous: there is no pending status to report */
#define STATUS_QUERY(function, type)                                              \
    fmi2Status function(fmi2Component c, const fmi2StatusKind s, type *value) {  \
        (void)c; (void)s; (void)value;                                            \
        return fmi2Discard;                                                       \
    }
STATUS_QUERY(fmi2GetStatus, fmi2Status)
STATUS_QUERY(fmi2GetRealStatus, fmi2Real)
STATUS_QUERY(fmi2GetIntegerStatus, fmi2Integer)
STATUS_QUERY(fmi2GetBooleanStatus, fmi2Boolean)
STATUS_QUERY(fmi2GetStringStatus, fmi2String)
