/*
 * A minimal FMI 3.0 co-simulation host in C, as a C tool would load our FMI 3.0 FMUs
 * (tests/test_fmu3.py compiles and runs it). No Python anywhere in it.
 *
 *   fmi3_host run STEPS DIR...   every FMU (unpacked in DIR) in this one process, two
 *                                instances each, the whole FMI 3.0 CS sequence (instantiate,
 *                                enter/exit initialization, Get/Set Float64/Int32/Boolean/
 *                                String, doStep and its outputs, FMU state get/set/serialize/
 *                                deserialize/free, refused calls, reset, terminate, free),
 *                                then a second instantiation, then dlclose
 *   fmi3_host table DIR          the FMI 3.0 co-simulation state machine: every function in
 *                                every state (a fresh instance each), "PASS|FAIL <function> in
 *                                <state>: status N" per cell, as fmi2_fuzz's table for FMI 2.0
 *
 * Every log message is printed as "LOG <status> <category>: <message>". Exit 0 on
 * success; a failing check prints "FAIL ..." and exits 1.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "host_util.h"

#define MAX_VARS 256

typedef struct {
    void *lib;
    char id[256], token[256], resources[8192];
    fmi3ValueReference in[MAX_VARS], out[MAX_VARS], ints[MAX_VARS], bools[MAX_VARS], strings[MAX_VARS], time_vr;
    size_t n_in, n_out, n_ints, n_bools, n_strings;
    fmi3ValueReference fixed_real; /* a fixed Float64 parameter (has_fixed_real) */
    int has_fixed_real;
    fmi3GetVersionTYPE *get_version;
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3SetDebugLoggingTYPE *set_debug_logging;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3EnterStepModeTYPE *enter_step_mode;
    fmi3TerminateTYPE *terminate;
    fmi3ResetTYPE *reset;
    fmi3GetFloat64TYPE *get_float64;
    fmi3SetFloat64TYPE *set_float64;
    fmi3GetInt32TYPE *get_int32;
    fmi3SetInt32TYPE *set_int32;
    fmi3GetBooleanTYPE *get_boolean;
    fmi3SetBooleanTYPE *set_boolean;
    fmi3GetStringTYPE *get_string;
    fmi3SetStringTYPE *set_string;
    fmi3GetUInt16TYPE *get_uint16;
    fmi3DoStepTYPE *do_step;
    fmi3GetFMUStateTYPE *get_state;
    fmi3SetFMUStateTYPE *set_state;
    fmi3FreeFMUStateTYPE *free_state;
    fmi3SerializedFMUStateSizeTYPE *state_size;
    fmi3SerializeFMUStateTYPE *serialize;
    fmi3DeserializeFMUStateTYPE *deserialize;
} Fmu;

typedef struct {
    Fmu *fmu;
    fmi3Instance c;
    int n; /* next step index */
    double h;
    double out[MAX_VARS];
} Instance;

static int n_errors_logged = 0;
static char last_message[2048];

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    if (status >= fmi3Error) ++n_errors_logged;
    if (strlen(message) >= 1000) { printf("FAIL a message of %zu bytes (the cap is 999)\n", strlen(message)); exit(1); }
    snprintf(last_message, sizeof last_message, "%s", message);
    printf("LOG %d %s: %s\n", (int)status, category ? category : "", message);
}

#define CHECK(call) do { fmi3Status s_ = (call); if (s_ > fmi3Warning) fail("%s -> %d", #call, (int)s_); } while (0)
/* a call that must be refused with fmi3Error and one error message containing `text` */
#define REFUSED(call, text) do {                                                                  \
        int before_ = n_errors_logged;                                                            \
        fmi3Status s_ = (call);                                                                   \
        if (s_ != fmi3Error) fail("%s -> %d, expected fmi3Error", #call, (int)s_);                \
        if (n_errors_logged != before_ + 1 || !strstr(last_message, text))                        \
            fail("%s: expected one error message with \"%s\", got \"%s\"", #call, text, last_message); \
    } while (0)

/* attribute `name` of the start tag beginning at `tag` */
static int tag_attribute(const char *tag, const char *name, char *out, size_t size) {
    return attribute(tag, strchr(tag, '>'), name, out, size);
}

static void *symbol(Fmu *f, const char *name) {
    void *s = dlsym(f->lib, name);
    if (!s) fail("%s: no symbol %s", f->id, name);
    return s;
}

/* the variables of one type: inputs and outputs (Float64), or all (other types) */
static void variables(Fmu *f, const char *xml, const char *type) {
    char open[32];
    snprintf(open, sizeof open, "<%s ", type);
    for (const char *v = strstr(xml, open); v; v = strstr(v + 1, open)) {
        char vr[32], causality[32] = "local", variability[32] = "";
        if (!tag_attribute(v, "valueReference", vr, sizeof vr)) continue;
        tag_attribute(v, "causality", causality, sizeof causality);
        tag_attribute(v, "variability", variability, sizeof variability);
        fmi3ValueReference r = (fmi3ValueReference)atol(vr);
        if (strcmp(type, "Float64") == 0) {
            if (!f->has_fixed_real && strcmp(causality, "parameter") == 0 && strcmp(variability, "fixed") == 0) {
                f->fixed_real = r;
                f->has_fixed_real = 1;
            }
            if (strcmp(causality, "independent") == 0) f->time_vr = r;
            if (strcmp(causality, "input") == 0 && f->n_in < MAX_VARS) f->in[f->n_in++] = r;
            if (strcmp(causality, "output") == 0 && f->n_out < MAX_VARS) f->out[f->n_out++] = r;
        } else if (strcmp(type, "Int32") == 0 && f->n_ints < MAX_VARS) {
            f->ints[f->n_ints++] = r;
        } else if (strcmp(type, "Boolean") == 0 && f->n_bools < MAX_VARS) {
            f->bools[f->n_bools++] = r;
        } else if (strcmp(type, "String") == 0 && f->n_strings < MAX_VARS) {
            f->strings[f->n_strings++] = r;
        }
    }
}

static void load(Fmu *f, const char *dir) {
    memset(f, 0, sizeof *f);
    char path[8192];
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    char *xml = slurp(path);
    const char *root = strstr(xml, "<fmiModelDescription");
    if (!root || !tag_attribute(root, "instantiationToken", f->token, sizeof f->token)) fail("no instantiationToken");
    char version[16];
    if (!tag_attribute(root, "fmiVersion", version, sizeof version) || strcmp(version, "3.0") != 0)
        fail("not an FMI 3.0 modelDescription");
    const char *cs = strstr(xml, "<CoSimulation");
    if (!cs || !tag_attribute(cs, "modelIdentifier", f->id, sizeof f->id)) fail("no modelIdentifier");
    variables(f, xml, "Float64");
    variables(f, xml, "Int32");
    variables(f, xml, "Boolean");
    variables(f, xml, "String");
    free(xml);
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, f->id);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) fail("dlopen %s: %s", path, dlerror());
    snprintf(f->resources, sizeof f->resources, "%s/resources/", dir); /* FMI 3.0: a path, not a URI */
#define LOAD(field, type, name) f->field = (type *)symbol(f, name)
    LOAD(get_version, fmi3GetVersionTYPE, "fmi3GetVersion");
    LOAD(instantiate, fmi3InstantiateCoSimulationTYPE, "fmi3InstantiateCoSimulation");
    LOAD(free_instance, fmi3FreeInstanceTYPE, "fmi3FreeInstance");
    LOAD(set_debug_logging, fmi3SetDebugLoggingTYPE, "fmi3SetDebugLogging");
    LOAD(enter_init, fmi3EnterInitializationModeTYPE, "fmi3EnterInitializationMode");
    LOAD(exit_init, fmi3ExitInitializationModeTYPE, "fmi3ExitInitializationMode");
    LOAD(enter_step_mode, fmi3EnterStepModeTYPE, "fmi3EnterStepMode");
    LOAD(terminate, fmi3TerminateTYPE, "fmi3Terminate");
    LOAD(reset, fmi3ResetTYPE, "fmi3Reset");
    LOAD(get_float64, fmi3GetFloat64TYPE, "fmi3GetFloat64");
    LOAD(set_float64, fmi3SetFloat64TYPE, "fmi3SetFloat64");
    LOAD(get_int32, fmi3GetInt32TYPE, "fmi3GetInt32");
    LOAD(set_int32, fmi3SetInt32TYPE, "fmi3SetInt32");
    LOAD(get_boolean, fmi3GetBooleanTYPE, "fmi3GetBoolean");
    LOAD(set_boolean, fmi3SetBooleanTYPE, "fmi3SetBoolean");
    LOAD(get_string, fmi3GetStringTYPE, "fmi3GetString");
    LOAD(set_string, fmi3SetStringTYPE, "fmi3SetString");
    LOAD(get_uint16, fmi3GetUInt16TYPE, "fmi3GetUInt16");
    LOAD(do_step, fmi3DoStepTYPE, "fmi3DoStep");
    LOAD(get_state, fmi3GetFMUStateTYPE, "fmi3GetFMUState");
    LOAD(set_state, fmi3SetFMUStateTYPE, "fmi3SetFMUState");
    LOAD(free_state, fmi3FreeFMUStateTYPE, "fmi3FreeFMUState");
    LOAD(state_size, fmi3SerializedFMUStateSizeTYPE, "fmi3SerializedFMUStateSize");
    LOAD(serialize, fmi3SerializeFMUStateTYPE, "fmi3SerializeFMUState");
    LOAD(deserialize, fmi3DeserializeFMUStateTYPE, "fmi3DeserializeFMUState");
#undef LOAD
    if (strcmp(f->get_version(), "3.0") != 0) fail("fmi3GetVersion() = %s", f->get_version());
}

static fmi3Instance instantiate(Fmu *f, const char *name) {
    fmi3Instance c = f->instantiate(name, f->token, f->resources, fmi3False, fmi3False, fmi3False, fmi3False,
                                    NULL, 0, NULL, log_message, NULL);
    if (!c) fail("%s: fmi3InstantiateCoSimulation(%s) returned NULL", f->id, f->resources);
    return c;
}

static double time_of(Instance *in) {
    double t = -1.0;
    CHECK(in->fmu->get_float64(in->c, &in->fmu->time_vr, 1, &t, 1));
    return t;
}

/* every Int32, Boolean and String variable read, and written back with the value read */
static void other_types(Instance *in) {
    Fmu *f = in->fmu;
    fmi3Int32 ints[MAX_VARS];
    fmi3Boolean bools[MAX_VARS];
    fmi3String strings[MAX_VARS];
    if (f->n_ints) CHECK(f->get_int32(in->c, f->ints, f->n_ints, ints, f->n_ints));
    if (f->n_bools) CHECK(f->get_boolean(in->c, f->bools, f->n_bools, bools, f->n_bools));
    if (f->n_strings) CHECK(f->get_string(in->c, f->strings, f->n_strings, strings, f->n_strings));
    char *copies[MAX_VARS];
    for (size_t i = 0; i < f->n_strings; ++i) { /* valid only until the next call */
        copies[i] = malloc(strlen(strings[i]) + 1);
        strcpy(copies[i], strings[i]);
        strings[i] = copies[i];
    }
    if (f->n_ints) CHECK(f->set_int32(in->c, f->ints, f->n_ints, ints, f->n_ints));
    if (f->n_bools) CHECK(f->set_boolean(in->c, f->bools, f->n_bools, bools, f->n_bools));
    if (f->n_strings) CHECK(f->set_string(in->c, f->strings, f->n_strings, strings, f->n_strings));
    for (size_t i = 0; i < f->n_strings; ++i) free(copies[i]);
}

static void start(Instance *in, Fmu *f, const char *name) {
    in->fmu = f;
    in->n = 0;
    in->h = 1e-3;
    in->c = instantiate(f, name);
    CHECK(f->set_debug_logging(in->c, fmi3False, 0, NULL));
    CHECK(f->enter_init(in->c, fmi3False, 0.0, 0.0, fmi3True, 1.0));
    other_types(in); /* readable and settable in Initialization Mode */
    double zeros[MAX_VARS] = {0};
    if (f->n_in) CHECK(f->set_float64(in->c, f->in, f->n_in, zeros, f->n_in));
    if (f->n_out) CHECK(f->get_float64(in->c, f->out, f->n_out, in->out, f->n_out));
    CHECK(f->exit_init(in->c));
    if (time_of(in) != 0.0) fail("%s: time after initialization is %g", f->id, time_of(in));
}

/* one step with deterministic inputs; outputs into in->out */
static void step(Instance *in) {
    Fmu *f = in->fmu;
    double u[MAX_VARS], t = in->n * in->h, last = -1.0;
    for (size_t i = 0; i < f->n_in; ++i) u[i] = 1e-5 * sin(0.1 * in->n + (double)i);
    if (f->n_in) CHECK(f->set_float64(in->c, f->in, f->n_in, u, f->n_in));
    fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
    CHECK(f->do_step(in->c, t, in->h, fmi3True, &event, &terminate, &early, &last));
    if (event || terminate || early) fail("%s: doStep outputs %d %d %d", f->id, event, terminate, early);
    if (last != t + in->h || time_of(in) != t + in->h) fail("%s: lastSuccessfulTime %.17g", f->id, last);
    if (f->n_out) CHECK(f->get_float64(in->c, f->out, f->n_out, in->out, f->n_out));
    for (size_t i = 0; i < f->n_out; ++i)
        if (!isfinite(in->out[i])) fail("%s: output %u not finite", f->id, (unsigned)f->out[i]);
    ++in->n;
}

static void run_steps(Instance *in, int steps, double *trace) {
    for (int k = 0; k < steps; ++k) {
        step(in);
        if (trace) memcpy(trace + (size_t)k * in->fmu->n_out, in->out, in->fmu->n_out * sizeof(double));
    }
}

static void same(const double *a, const double *b, size_t n, const char *what) {
    if (memcmp(a, b, n * sizeof(double)) != 0) fail("%s: traces differ", what);
}

/* get/set/serialize/deserialize/free FMU state: resuming from it repeats the run exactly */
static void check_state(Instance *in, int steps) {
    Fmu *f = in->fmu;
    size_t n = (size_t)steps * (f->n_out ? f->n_out : 1);
    double *first = calloc(n, sizeof(double)), *again = calloc(n, sizeof(double));
    fmi3FMUState state = NULL, copy = NULL;
    int n0 = in->n;
    CHECK(f->get_state(in->c, &state));
    run_steps(in, steps, first);
    CHECK(f->set_state(in->c, state));
    in->n = n0;
    run_steps(in, steps, again);
    same(first, again, n, "set FMU state");
    size_t size = 0;
    CHECK(f->state_size(in->c, state, &size));
    fmi3Byte *bytes = malloc(size);
    CHECK(f->serialize(in->c, state, bytes, size));
    CHECK(f->deserialize(in->c, bytes, size, &copy));
    bytes[size / 2] ^= 0x55; /* corrupted: refused, nothing changes */
    fmi3FMUState bad = NULL;
    REFUSED(f->deserialize(in->c, bytes, size, &bad), "fmi3DeserializeFMUState");
    free(bytes);
    CHECK(f->set_state(in->c, copy));
    in->n = n0;
    run_steps(in, steps, again);
    same(first, again, n, "deserialized FMU state");
    CHECK(f->free_state(in->c, &state));
    CHECK(f->free_state(in->c, &copy));
    if (state || copy) fail("fmi3FreeFMUState did not reset the pointer");
    fmi3FMUState loose = NULL; /* freed as fmusim v0.0.39 frees it: the state, not its address */
    CHECK(f->get_state(in->c, &loose));
    CHECK(f->free_state(in->c, (fmi3FMUState *)loose));
    free(first);
    free(again);
}

/* calls FMI 3.0 refuses here, each with one error message naming the FMI 3.0 function */
static void refused_calls(Instance *in) {
    Fmu *f = in->fmu;
    fmi3Boolean event, terminate, early;
    double last, value[2];
    fmi3UInt16 u16;
    REFUSED(f->enter_step_mode(in->c), "fmi3EnterStepMode is not allowed in state StepMode");
    REFUSED(f->enter_init(in->c, fmi3False, 0.0, 0.0, fmi3False, 0.0), "fmi3EnterInitializationMode");
    REFUSED(f->do_step(in->c, in->n * in->h, in->h, fmi3True, NULL, &terminate, &early, &last), "NULL output");
    REFUSED(f->get_uint16(in->c, f->out, 1, &u16, 1), "no variables of that type");
    REFUSED(f->get_float64(in->c, f->out, 1, value, 2), "nValues=2");
    CHECK(f->terminate(in->c));
    REFUSED(f->do_step(in->c, in->n * in->h, in->h, fmi3True, &event, &terminate, &early, &last),
            "fmi3DoStep is not allowed in state Terminated");
    if (strstr(last_message, "fmi2")) fail("an FMI 2.0 name in an FMI 3.0 message: %s", last_message);
    fmi3Boolean flag = fmi3True; /* no Boolean variables: a Float64 read as Boolean is the model's error */
    CHECK(f->get_boolean(in->c, f->out, 0, &flag, 0));
    REFUSED(f->get_boolean(in->c, f->out, 1, &flag, 1), "fmi3GetBoolean");
    if (!flag) fail("fmi3GetBoolean wrote a value after an error");
}

static int cmd_run(int steps, int n, char **dirs) {
    Fmu *fmus = calloc((size_t)n, sizeof(Fmu));
    Instance *a = calloc((size_t)n, sizeof(Instance)), *b = calloc((size_t)n, sizeof(Instance));
    for (int i = 0; i < n; ++i) {
        load(&fmus[i], dirs[i]);
        start(&a[i], &fmus[i], "first");
        start(&b[i], &fmus[i], "second");
    }
    for (int k = 0; k < steps; ++k) /* all instances of all FMUs, interleaved */
        for (int i = 0; i < n; ++i) { step(&a[i]); step(&b[i]); }
    for (int i = 0; i < n; ++i) {
        same(a[i].out, b[i].out, fmus[i].n_out, "two instances of one FMU");
        check_state(&a[i], 5);
        refused_calls(&a[i]);
        fmus[i].free_instance(a[i].c);
        CHECK(fmus[i].reset(b[i].c));
        fmus[i].free_instance(b[i].c); /* reset: Instantiated, where fmi3Terminate is illegal */
        start(&a[i], &fmus[i], "again"); /* instantiate again after freeing */
        run_steps(&a[i], 3, NULL);
        CHECK(fmus[i].terminate(a[i].c));
        fmus[i].free_instance(a[i].c);
        printf("OK %s %zu inputs %zu outputs\n", fmus[i].id, fmus[i].n_in, fmus[i].n_out);
    }
    for (int i = 0; i < n; ++i)
        if (dlclose(fmus[i].lib) != 0) fail("dlclose: %s", dlerror());
    free(fmus); free(a); free(b);
    return 0;
}

/* ------------------------------------------------------------------ the state machine table */
enum { ST_INSTANTIATED, ST_INIT, ST_STEP, ST_TERMINATED, ST_ERROR, N_STATES };
static const char *const STATE_NAMES[N_STATES] = {"Instantiated", "InitializationMode", "StepMode", "Terminated",
                                                  "Error"};

/* a fresh instance in `state`, or NULL if this FMU cannot reach it */
static fmi3Instance in_state(Fmu *f, int state) {
    fmi3Instance c = instantiate(f, "table");
    if (state == ST_INSTANTIATED) return c;
    CHECK(f->enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    if (state == ST_INIT) return c;
    CHECK(f->exit_init(c));
    fmi3Boolean event, terminate, early;
    double last, x = 1.0;
    CHECK(f->do_step(c, 0.0, 1e-3, fmi3True, &event, &terminate, &early, &last));
    if (state == ST_TERMINATED) CHECK(f->terminate(c));
    /* a model error: a fixed parameter set after initialization */
    if (state == ST_ERROR && (!f->has_fixed_real || f->set_float64(c, &f->fixed_real, 1, &x, 1) != fmi3Error)) {
        f->free_instance(c);
        return NULL;
    }
    return c;
}

/* FMI 3.0 co-simulation without Event Mode (section 4.2, the state machine of Figure 30:
   hasEventMode=false), columns as STATE_NAMES; Error admits the getters, FMU state functions
   and fmi3Reset only, as FMI 3.0 section 2.3.1 "Error" says */
typedef struct { const char *name; int allowed[N_STATES]; } Row;
static const Row TABLE[] = {
    {"fmi3SetDebugLogging", {1, 1, 1, 1, 1}},
    {"fmi3EnterInitializationMode", {1, 0, 0, 0, 0}},
    {"fmi3ExitInitializationMode", {0, 1, 0, 0, 0}},
    {"fmi3EnterStepMode", {0, 0, 0, 0, 0}},
    {"fmi3Terminate", {0, 0, 1, 0, 0}},
    {"fmi3Reset", {1, 1, 1, 1, 1}},
    {"fmi3GetFloat64", {0, 1, 1, 1, 1}},
    {"fmi3GetInt32", {0, 1, 1, 1, 1}},
    {"fmi3GetBoolean", {0, 1, 1, 1, 1}},
    {"fmi3GetString", {0, 1, 1, 1, 1}},
    {"fmi3SetFloat64", {1, 1, 1, 0, 0}},
    {"fmi3SetInt32", {1, 1, 1, 0, 0}},
    {"fmi3SetBoolean", {1, 1, 1, 0, 0}},
    {"fmi3SetString", {1, 1, 1, 0, 0}},
    {"fmi3GetFMUState", {1, 1, 1, 1, 1}},
    {"fmi3SetFMUState", {1, 1, 1, 1, 1}},
    {"fmi3FreeFMUState", {1, 1, 1, 1, 1}},
    {"fmi3SerializedFMUStateSize", {1, 1, 1, 1, 1}},
    {"fmi3SerializeFMUState", {1, 1, 1, 1, 1}},
    {"fmi3DeserializeFMUState", {1, 1, 1, 1, 1}},
    {"fmi3DoStep", {0, 0, 1, 0, 0}},
};
#define N_ROWS (sizeof TABLE / sizeof TABLE[0])

/* one call of row `r` with valid arguments (states and bytes from a donor instance); n = 0
   for the types this FMU has no variable of still checks the state */
static fmi3Status call_row(Fmu *f, size_t r, fmi3Instance c, fmi3FMUState donor, const fmi3Byte *bytes, size_t size) {
    fmi3ValueReference out = f->n_out ? f->out[0] : f->time_vr, in = f->n_in ? f->in[0] : out;
    double x = 0.0;
    fmi3Int32 i = 0;
    fmi3Boolean b = fmi3False, event, terminate, early;
    fmi3String str = NULL;
    fmi3FMUState s = NULL;
    fmi3Status st;
    size_t n = 0;
    fmi3Byte *buffer;
    switch (r) {
    case 0: return f->set_debug_logging(c, fmi3False, 0, NULL);
    case 1: return f->enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0);
    case 2: return f->exit_init(c);
    case 3: return f->enter_step_mode(c);
    case 4: return f->terminate(c);
    case 5: return f->reset(c);
    case 6: return f->get_float64(c, &out, 1, &x, 1);
    case 7: return f->get_int32(c, f->ints, f->n_ints ? 1 : 0, &i, f->n_ints ? 1 : 0);
    case 8: return f->get_boolean(c, f->bools, f->n_bools ? 1 : 0, &b, f->n_bools ? 1 : 0);
    case 9: return f->get_string(c, f->strings, 0, &str, 0);
    case 10: return f->set_float64(c, &in, f->n_in ? 1 : 0, &x, f->n_in ? 1 : 0);
    case 11: return f->set_int32(c, f->ints, 0, &i, 0);
    case 12: return f->set_boolean(c, f->bools, 0, &b, 0);
    case 13: return f->set_string(c, f->strings, 0, &str, 0);
    case 14: st = f->get_state(c, &s); if (s) f->free_state(c, &s); return st;
    case 15: return f->set_state(c, donor);
    case 16: return f->free_state(c, &s); /* *s NULL: nothing to free */
    case 17: return f->state_size(c, donor, &n);
    case 18: buffer = malloc(size); st = f->serialize(c, donor, buffer, size); free(buffer); return st;
    case 19: st = f->deserialize(c, bytes, size, &s); if (s) f->free_state(c, &s); return st;
    default: return f->do_step(c, 1e-3, 1e-3, fmi3True, &event, &terminate, &early, &x);
    }
}

static int cmd_table(const char *dir) {
    Fmu f;
    load(&f, dir);
    fmi3Instance donor_instance = in_state(&f, ST_STEP);
    fmi3FMUState donor = NULL;
    CHECK(f.get_state(donor_instance, &donor));
    size_t size = 0;
    CHECK(f.state_size(donor_instance, donor, &size));
    fmi3Byte *bytes = malloc(size);
    CHECK(f.serialize(donor_instance, donor, bytes, size));
    int failures = 0;
    for (size_t r = 0; r < N_ROWS; ++r) {
        for (int state = 0; state < N_STATES; ++state) {
            fmi3Instance c = in_state(&f, state);
            if (c == NULL) {
                printf("SKIP %s in %s: the FMU does not reach it\n", TABLE[r].name, STATE_NAMES[state]);
                continue;
            }
            int errors = n_errors_logged;
            last_message[0] = '\0';
            fmi3Status st = call_row(&f, r, c, donor, bytes, size);
            char lower[sizeof last_message];
            for (size_t k = 0; k < sizeof lower; ++k)
                lower[k] = (char)(last_message[k] >= 'A' && last_message[k] <= 'Z' ? last_message[k] + 32
                                                                                   : last_message[k]);
            int said_illegal = n_errors_logged > errors && strstr(lower, "illegal call sequence") != NULL &&
                               strstr(last_message, TABLE[r].name) != NULL;
            int named = said_illegal && strstr(last_message, STATE_NAMES[state]) != NULL;
            int ok = TABLE[r].allowed[state] ? !said_illegal : (st == fmi3Error && said_illegal);
            printf("%s %s in %s: status %d%s\n", ok ? "PASS" : "FAIL", TABLE[r].name, STATE_NAMES[state], (int)st,
                   named ? " (illegal call sequence, state named)" : said_illegal ? " (illegal call sequence)" : "");
            failures += !ok;
            f.free_instance(c);
        }
    }
    f.free_state(donor_instance, &donor);
    f.free_instance(donor_instance);
    free(bytes);
    return failures != 0;
}

int main(int argc, char **argv) {
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (argc >= 4 && strcmp(argv[1], "run") == 0) return cmd_run(atoi(argv[2]), argc - 3, argv + 3);
    if (argc == 3 && strcmp(argv[1], "table") == 0) return cmd_table(argv[2]);
    fprintf(stderr, "usage: %s run STEPS DIR... | table DIR\n", argv[0]);
    return 2;
}
