/*
 * The FMI core of the native FMUs (see ec_core.h): the state machine of
 * fmus/wrapper/elevcosim_fmi2.c, the value semantics of fmus/_runtime.py AdapterSlave and
 * the FMU-state discipline of fmus/_bridge.py, in C99 with libc and libm only: no global
 * mutable state (instances are independent, any host thread may call), no exit, abort or
 * unbounded loop, every failure a status with a message.
 */
#include "ec_core.h"
#include "ec_repr.h"
#include "ec_text.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef EC_MODEL
#include "ec_config.h"
#endif
#ifndef EC_MODEL_IDENTIFIER
#error "EC_MODEL_IDENTIFIER must name the FMU (ec_config.h or -D)"
#endif
#ifndef EC_GUID
#define EC_GUID ""
#endif

extern const ec_model EC_MODEL;

enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3, ST_FATAL = 4 };
enum { PHASE_INSTANTIATED = 0, PHASE_INITIALIZATION = 1, PHASE_STEPPING = 2 };

#define MESSAGE_MAX 4096
#define FAILURE_MAX 2048
#define STATE_TAG 0x45435354u /* "ECST": tells our states from foreign pointers */
#define STATE_MAGIC "ECFMUST"
#define STATE_FORMAT 1
#define HEADER_SIZE 11 /* magic (8), format (2), machine (1) */

struct ec_state {
    unsigned tag;
    int machine;
    size_t size;
    unsigned char *bytes;
};

struct ec_core {
    ec_instance inst; /* what the model sees */
    int fmi_version;
    char *name;
    ec_log_function log;
    void *environment;
    int logging_on;
    int machine;          /* EC_S_*: the FMI state machine */
    int worst_logged;     /* worst status logged in the running call */
    char last_error[EC_LOG_MAX];
    char reason[EC_LOG_MAX]; /* the error that put the instance in EC_S_ERROR */
    /* AdapterSlave's fields */
    int phase, initialized, dirty, retuned;
    int has_failure;
    char failure[FAILURE_MAX];
    double time;          /* FMI 3.0 `time` */
    char *resources;
};

/* ====================================================================== text */
/* Python's repr() of a str (ASCII control characters escaped, the rest as is) */
static void py_string(const char *s, char *out, size_t size) {
    int has_single = strchr(s, '\'') != NULL, has_double = strchr(s, '"') != NULL;
    char quote = has_single && !has_double ? '"' : '\'';
    size_t o = 0;
    if (size < 8) { if (size) out[0] = '\0'; return; }
    out[o++] = quote;
    for (const unsigned char *p = (const unsigned char *)s; *p && o + 6 < size; ++p) {
        if (*p == '\\' || *p == (unsigned char)quote) { out[o++] = '\\'; out[o++] = (char)*p; }
        else if (*p == '\n') { out[o++] = '\\'; out[o++] = 'n'; }
        else if (*p == '\r') { out[o++] = '\\'; out[o++] = 'r'; }
        else if (*p == '\t') { out[o++] = '\\'; out[o++] = 't'; }
        else if (*p < 0x20 || *p == 0x7f) o += (size_t)snprintf(out + o, size - o, "\\x%02x", *p);
        else out[o++] = (char)*p;
    }
    out[o++] = quote;
    out[o] = '\0';
}

/* a variable's bound or value as Python prints it: float repr for Real, int for Integer */
static void py_number(ec_type type, double x, char *out, size_t size) {
    if (type == EC_INTEGER) snprintf(out, size, "%.0f", x);
    else ec_repr_float(x, out, size);
}

/* `src` into `dst` (`size` bytes), cut if longer (a byte cut, for internal records) */
static void copy_text(char *dst, size_t size, const char *src) {
    size_t n = strlen(src);
    if (n >= size) n = size - 1;
    memcpy(dst, src, n);
    dst[n] = '\0';
}

static char *copy_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *copy = malloc(n);
    if (copy) memcpy(copy, s, n);
    return copy;
}

/* ====================================================================== services to the models */
ec_status ec_fail(ec_instance *inst, ec_status status, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(inst->message, sizeof inst->message, format, args);
    va_end(args);
    return status;
}

ec_status ec_source_initialize(ec_instance *inst, ec_source_hook build, ec_source_evaluate evaluate) {
    ec_status status = build(inst);
    return status == EC_OK ? evaluate(inst, inst->t_start) : status;
}

ec_status ec_source_step(ec_instance *inst, double t, double h, ec_source_evaluate evaluate) {
    double end;
    ec_status status = ec_step_end_time(inst, t, h, &end);
    return status == EC_OK ? evaluate(inst, end) : status;
}

int ec_on_grid(const ec_instance *inst, double t, int64_t n, double h) {
    double scale = h > fabs(t) ? h : fabs(t);
    return fabs(inst->t_start + (double)n * h - t) <= 1e-9 * scale;
}

/* Python's round() of a quotient to an integer (half to even), as a double; 0 with the
   message Python raises for nan and inf */
static int py_round(ec_instance *inst, double q, double *n) {
    if (isnan(q)) { ec_fail(inst, EC_ERROR, "ValueError: cannot convert float NaN to integer"); return 0; }
    if (isinf(q)) { ec_fail(inst, EC_ERROR, "OverflowError: cannot convert float infinity to integer"); return 0; }
    double r = floor(q), d = q - r;
    if (d > 0.5 || (d == 0.5 && fmod(r, 2.0) != 0.0)) r += 1.0;
    *n = r;
    return 1;
}

static int on_grid_double(const ec_instance *inst, double t, double n, double h) {
    double scale = h > fabs(t) ? h : fabs(t);
    return fabs(inst->t_start + n * h - t) <= 1e-9 * scale;
}

ec_status ec_step_end_time(ec_instance *inst, double t, double h, double *end) {
    char text[40];
    if (!(h > 0.0)) {
        ec_repr_float(h, text, sizeof text);
        return ec_fail(inst, EC_ERROR, "StepError: communication step size must be > 0, got %s", text);
    }
    if (inst->step_size == 0.0) inst->step_size = h;
    double ref = inst->step_size, n;
    if (fabs(h - ref) <= EC_STEP_RTOL * ref) {
        if (!py_round(inst, (t - inst->t_start) / ref, &n)) return EC_ERROR;
        if (n >= 0 && on_grid_double(inst, t, n, ref)) {
            *end = inst->t_start + (n + 1.0) * ref;
            return EC_OK;
        }
    }
    *end = t + h;
    return EC_OK;
}

ec_status ec_step_index(ec_instance *inst, double t, double h, int64_t *n) {
    char tt[40], ts[40], th[40];
    double q;
    if (!(h > 0.0)) {
        ec_repr_float(h, th, sizeof th);
        return ec_fail(inst, EC_ERROR, "StepError: communication step size must be > 0, got %s", th);
    }
    if (!py_round(inst, (t - inst->t_start) / h, &q)) return EC_ERROR;
    if (q < 0 || q > 4.0e18 || !on_grid_double(inst, t, q, h)) {
        ec_repr_float(t, tt, sizeof tt);
        ec_repr_float(inst->t_start, ts, sizeof ts);
        ec_repr_float(h, th, sizeof th);
        return ec_fail(inst, EC_ERROR, "StepError: communication point t=%s is not on the grid t_start + n*h "
                       "(t_start=%s, h=%s)", tt, ts, th);
    }
    *n = (int64_t)q;
    return EC_OK;
}

/* ====================================================================== logging */
static const char *category_of(int status) {
    switch (status) {
    case ST_OK: return "logAll";
    case ST_WARNING: return "logStatusWarning";
    case ST_DISCARD: return "logStatusDiscard";
    case ST_ERROR: return "logStatusError";
    default: return "logStatusFatal";
    }
}

static void emit(ec_log_function log, void *environment, const char *name, int status, const char *message) {
    if (log != NULL) log(environment, name, status, category_of(status), message);
}

static void core_log(ec_core *c, int status, const char *format, ...) {
    char message[MESSAGE_MAX];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    if (status > c->worst_logged) c->worst_logged = status;
    if (status >= ST_ERROR) copy_text(c->last_error, sizeof c->last_error, message);
    if (status == ST_OK && !c->logging_on) return;
    emit(c->log, c->environment, c->name, status, message);
}

/* a model-side failure: "<instance>: <what>" logged, the instance refuses to step until reset */
static int fail_call(ec_core *c, int status, const char *what) {
    copy_text(c->failure, sizeof c->failure, what);
    c->has_failure = 1;
    core_log(c, status, "%s: %s", c->name, c->failure);
    return status;
}

/* ====================================================================== the state machine */
const char *ec_state_name(int state) {
    switch (state) {
    case EC_S_INSTANTIATED: return "Instantiated";
    case EC_S_INIT: return "InitializationMode";
    case EC_S_STEP_COMPLETE: return "StepComplete";
    case EC_S_STEP_FAILED: return "StepFailed";
    case EC_S_TERMINATED: return "Terminated";
    case EC_S_ERROR: return "Error";
    default: return "Fatal";
    }
}

int ec_machine_state(const ec_core *c) { return c ? c->machine : EC_S_FATAL; }
double ec_time(const ec_core *c) { return c ? c->time : 0.0; }

int ec_illegal(ec_core *c, const char *function) {
    if (c == NULL) return ST_ERROR;
    if (c->machine == EC_S_ERROR)
        core_log(c, ST_ERROR, "%s: %s is not allowed in state Error (illegal call sequence): the instance is in an "
                 "error state since \"%s\"; call fmi2Reset or restore a saved FMU state", c->name, function, c->reason);
    else
        core_log(c, ST_ERROR, "%s: %s is not allowed in state %s (illegal call sequence)", c->name, function,
                 ec_state_name(c->machine));
    return ST_ERROR;
}

int ec_refuse(ec_core *c, const char *function, const char *what) {
    if (c == NULL) return ST_ERROR;
    core_log(c, ST_ERROR, "%s: %s: %s", c->name, function, what);
    return ST_ERROR;
}

int ec_error(ec_core *c, const char *format, ...) {
    if (c == NULL) return ST_ERROR;
    char text[MESSAGE_MAX];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    core_log(c, ST_ERROR, "%s: %s", c->name, text);
    return ST_ERROR;
}

int ec_unsupported(ec_core *c, const char *function) {
    if (c == NULL) return ST_ERROR;
    core_log(c, ST_ERROR, "%s: %s is not supported by this FMU", c->name, function);
    return ST_ERROR;
}

int ec_get_status(ec_core *c, const char *function) {
    if (c == NULL) return ST_ERROR;
    if (!(c->machine & (EC_S_STEP_COMPLETE | EC_S_STEP_FAILED | EC_S_TERMINATED))) return ec_illegal(c, function);
    return ST_DISCARD;
}

static int begin(ec_core *c, const char *function, int allowed) {
    if (c == NULL) return 0;
    if (!(c->machine & allowed)) { ec_illegal(c, function); return 0; }
    c->worst_logged = ST_OK;
    return 1;
}

/* a status never says OK (or Warning) when a message of its call says error */
static int finish(ec_core *c, int status) {
    if (c->worst_logged >= ST_ERROR && status <= ST_WARNING) status = c->worst_logged;
    return status;
}

/* with a transition: an error moves the instance to Error, a fatal to Fatal */
static int finish_moving(ec_core *c, int status) {
    status = finish(c, status);
    if (status == ST_FATAL) {
        c->machine = EC_S_FATAL;
    } else if (status == ST_ERROR && c->machine != EC_S_ERROR) {
        c->machine = EC_S_ERROR;
        memcpy(c->reason, c->last_error, sizeof c->reason);
    }
    return status;
}

/* ====================================================================== instance */
static const ec_model *model(void) { return &EC_MODEL; }
static size_t n_variables(void) { return EC_MODEL.n_variables; }

static void release_model(ec_core *c) {
    if (c->inst.data != NULL) {
        if (model()->release != NULL) model()->release(&c->inst);
        memset(c->inst.data, 0, model()->data_size);
    }
}

static void free_strings(ec_core *c) {
    for (size_t i = 0; i < n_variables(); ++i)
        if (model()->variables[i].type == EC_STRING) {
            free((char *)c->inst.values[i].s);
            c->inst.values[i].s = NULL;
        }
}

/* every variable at its start value, AdapterSlave's fields as after __init__ (0: out of memory) */
static int start_values(ec_core *c) {
    free_strings(c);
    int ok = 1;
    for (size_t i = 0; i < n_variables(); ++i) {
        const ec_variable *v = &model()->variables[i];
        if (v->type == EC_STRING) {
            c->inst.values[i].s = copy_string(v->start_string ? v->start_string : "");
            ok &= c->inst.values[i].s != NULL;
        } else if (v->type == EC_INTEGER) {
            c->inst.values[i].i = (int32_t)v->start;
        } else {
            c->inst.values[i].r = v->causality == EC_OUTPUT ? 0.0 : v->start;
        }
    }
    c->inst.t_start = 0.0;
    c->inst.step_size = 0.0;
    c->inst.message[0] = '\0';
    c->phase = PHASE_INSTANTIATED;
    c->initialized = 0;
    c->dirty = 1;
    c->retuned = 0;
    c->has_failure = 0;
    c->failure[0] = '\0';
    c->time = 0.0;
    return ok;
}

static void free_core(ec_core *c) {
    if (c == NULL) return;
    if (c->inst.values != NULL) {
        release_model(c);
        free_strings(c);
    }
    free(c->inst.values);
    free(c->inst.data);
    free(c->resources);
    free(c->name);
    free(c);
}

static void log_before(ec_log_function log, void *environment, const char *name, const char *format, ...) {
    char message[MESSAGE_MAX];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    emit(log, environment, name, ST_ERROR, message);
}

static int not_utf8(ec_log_function log, void *environment, const char *name, const char *what, const char *value) {
    long at = value ? ec_utf8_invalid_at(value, NULL) : -1;
    if (at < 0) return 0;
    log_before(log, environment, name, "fmi2Instantiate: the %s is not valid UTF-8 (byte 0x%02X at offset %ld): "
               "FMI 2.0 strings are UTF-8", what, (unsigned)(unsigned char)value[at], at);
    return 1;
}

ec_core *ec_instantiate(int fmi_version, const char *name, const char *guid, const char *resource_location,
                        int cosimulation, int logging_on, ec_log_function log, void *environment) {
    name = name ? name : "";
    if (not_utf8(log, environment, "(instance name not UTF-8)", "instance name", name) ||
        not_utf8(log, environment, name, "GUID", guid))
        return NULL;
    if (!cosimulation) {
        log_before(log, environment, name, "%s: this FMU supports Co-Simulation only", name);
        return NULL;
    }
    const char *problem = NULL;
    char *dir = ec_resource_dir(resource_location, &problem);
    if (problem != NULL) {
        log_before(log, environment, name, "%s: %s (fmuResourceLocation=%s)", name, problem,
                   resource_location ? resource_location : "NULL");
        return NULL;
    }
    if (guid == NULL || strcmp(guid, EC_GUID) != 0) {
        char quoted[600];
        py_string(guid ? guid : "", quoted, sizeof quoted);
        log_before(log, environment, name, "%s: GUID %s does not match this FMU (%s, %s): the host passed another "
                   "FMU's modelDescription", name, quoted, EC_MODEL_IDENTIFIER, EC_GUID);
        free(dir);
        return NULL;
    }
    ec_core *c = calloc(1, sizeof *c);
    int ok = c != NULL && (c->name = copy_string(name)) != NULL &&
             (c->inst.values = calloc(n_variables() ? n_variables() : 1, sizeof *c->inst.values)) != NULL &&
             (c->inst.data = calloc(1, model()->data_size ? model()->data_size : 1)) != NULL;
    if (ok) {
        c->fmi_version = fmi_version;
        c->log = log;
        c->environment = environment;
        c->logging_on = logging_on;
        c->machine = EC_S_INSTANTIATED;
        c->resources = dir;
        c->inst.model = model();
        c->inst.resources = dir;
        ok = start_values(c);
    }
    if (!ok) {
        if (c != NULL) c->resources = dir; else free(dir);
        free_core(c);
        log_before(log, environment, name, "%s: out of memory", name);
        return NULL;
    }
    return c;
}

void ec_free_instance(ec_core *c) { free_core(c); }

int ec_set_debug_logging(ec_core *c, int logging_on, size_t n_categories, const char *const categories[]) {
    if (!begin(c, "fmi2SetDebugLogging", EC_S_ALIVE)) return ST_ERROR;
    if (n_categories > 0 && categories == NULL)
        return finish(c, ec_refuse(c, "fmi2SetDebugLogging", "NULL categories with nCategories > 0"));
    c->logging_on = logging_on;
    return finish(c, ST_OK);
}

int ec_setup_experiment(ec_core *c, int tolerance_defined, double tolerance, double start, int stop_defined,
                        double stop) {
    if (!begin(c, "fmi2SetupExperiment", EC_S_INSTANTIATED)) return ST_ERROR;
    if (!isfinite(start) || (stop_defined && !(stop >= start && isfinite(stop))) ||
        (tolerance_defined && !(tolerance > 0 && isfinite(tolerance)))) {
        char what[256];
        snprintf(what, sizeof what, "startTime=%g, stopTime=%g (defined: %d), tolerance=%g (defined: %d): times must "
                 "be finite, stop >= start, tolerance > 0", start, stop, stop_defined, tolerance, tolerance_defined);
        return finish_moving(c, ec_refuse(c, "fmi2SetupExperiment", what));
    }
    c->inst.t_start = start;
    c->time = start;
    return finish_moving(c, ST_OK);
}

int ec_enter_initialization_mode(ec_core *c) {
    if (!begin(c, "fmi2EnterInitializationMode", EC_S_INSTANTIATED)) return ST_ERROR;
    c->phase = PHASE_INITIALIZATION;
    c->dirty = 1;
    c->machine = EC_S_INIT;
    return finish_moving(c, ST_OK);
}

/* AdapterSlave.check_parameters: every declared min and max of the numeric parameters */
static int check_parameters(ec_core *c) {
    for (size_t i = 0; i < n_variables(); ++i) {
        const ec_variable *v = &model()->variables[i];
        if (v->causality != EC_PARAMETER || v->type == EC_STRING) continue;
        double value = v->type == EC_INTEGER ? (double)c->inst.values[i].i : c->inst.values[i].r;
        char bound[40], got[40];
        py_number(v->type, value, got, sizeof got);
        if (v->has_max && !(value <= v->max)) {
            py_number(v->type, v->max, bound, sizeof bound);
            ec_fail(&c->inst, EC_ERROR, "StepError: %s must be <= %s (its declared max), got %s", v->name, bound, got);
            return 0;
        }
        if (v->has_min && !(value >= v->min)) {
            py_number(v->type, v->min, bound, sizeof bound);
            ec_fail(&c->inst, EC_ERROR, "StepError: %s must be >= %s (its declared min), got %s", v->name, bound, got);
            return 0;
        }
    }
    return 1;
}

/* AdapterSlave._initialize_now: (re)initialize; a failure is logged only when final */
static int initialize_now(ec_core *c, int final) {
    c->has_failure = 0;
    c->failure[0] = '\0';
    c->initialized = 0;
    c->dirty = 0;
    release_model(c); /* every initialization starts from zeroed model data */
    c->inst.message[0] = '\0';
    int status = check_parameters(c) ? (model()->initialize ? (int)model()->initialize(&c->inst) : ST_OK) : ST_ERROR;
    if (status == ST_WARNING) core_log(c, ST_WARNING, "%s: %s", c->name, c->inst.message);
    if (status <= ST_WARNING) {
        c->initialized = 1;
        return ST_OK;
    }
    snprintf(c->failure, sizeof c->failure, "initialization failed: %s", c->inst.message);
    c->has_failure = 1;
    if (final) core_log(c, ST_ERROR, "%s: %s", c->name, c->failure);
    return ST_ERROR;
}

int ec_exit_initialization_mode(ec_core *c) {
    if (!begin(c, "fmi2ExitInitializationMode", EC_S_INIT)) return ST_ERROR;
    c->phase = PHASE_STEPPING;
    int status = ST_OK;
    if (c->dirty || !c->initialized) status = initialize_now(c, 1);
    else if (c->has_failure) status = (core_log(c, ST_ERROR, "%s: %s", c->name, c->failure), ST_ERROR);
    if (status <= ST_WARNING) c->machine = EC_S_STEP_COMPLETE;
    return finish_moving(c, status);
}

int ec_terminate(ec_core *c) {
    if (!begin(c, "fmi2Terminate", EC_S_STEP_COMPLETE | EC_S_STEP_FAILED)) return ST_ERROR;
    c->machine = EC_S_TERMINATED;
    return finish_moving(c, ST_OK);
}

int ec_reset(ec_core *c) {
    if (!begin(c, "fmi2Reset", EC_S_ALIVE)) return ST_ERROR;
    release_model(c);
    if (!start_values(c)) {
        core_log(c, ST_FATAL, "%s: fmi2Reset could not create a new model instance; the instance is unusable "
                 "(free it)", c->name);
        return finish_moving(c, ST_FATAL);
    }
    c->machine = EC_S_INSTANTIATED;
    return finish_moving(c, ST_OK);
}

int ec_do_step(ec_core *c, double t, double h) {
    if (!begin(c, "fmi2DoStep", EC_S_STEP_COMPLETE)) return ST_ERROR;
    char tt[40], th[40], what[FAILURE_MAX + EC_MESSAGE_MAX];
    if (!(h > 0.0) || !isfinite(h) || !isfinite(t)) {
        snprintf(what, sizeof what, "doStep(t=%.17g, h=%.17g) refused: the step size must be > 0 and both finite", t, h);
        return finish(c, ec_refuse(c, "fmi2DoStep", what)); /* a refused argument changes nothing */
    }
    if (c->has_failure) {
        ec_repr_float(t, tt, sizeof tt); /* messages are formatted only when there is one: this is the per-step call */
        core_log(c, ST_ERROR, "%s: refusing doStep at t=%s: the instance is in an error state (%s); call fmi2Reset or "
                 "restore a saved FMU state", c->name, tt, c->failure);
        return finish_moving(c, ST_ERROR);
    }
    if (c->phase != PHASE_STEPPING || !c->initialized) {
        core_log(c, ST_ERROR, "%s: doStep called before exitInitializationMode", c->name);
        return finish_moving(c, ST_ERROR);
    }
    int status = ST_OK;
    c->inst.message[0] = '\0';
    if (c->retuned && model()->retune != NULL) status = (int)model()->retune(&c->inst);
    if (status <= ST_WARNING) {
        c->retuned = 0;
        status = (int)model()->step(&c->inst, t, h);
    }
    if (status >= ST_ERROR) {
        ec_repr_float(t, tt, sizeof tt);
        ec_repr_float(h, th, sizeof th);
        snprintf(what, sizeof what, "doStep(t=%s, h=%s) failed: %s", tt, th, c->inst.message);
        return finish_moving(c, fail_call(c, ST_ERROR, what));
    }
    if (status != ST_OK && c->inst.message[0]) core_log(c, status, "%s: %s", c->name, c->inst.message);
    if (status == ST_DISCARD) c->machine = EC_S_STEP_FAILED;
    else c->time = t + h;
    return finish_moving(c, status);
}

/* ====================================================================== values */
static const ec_variable *variable(uint32_t vr) { return vr < n_variables() ? &model()->variables[vr] : NULL; }
static int is_time(const ec_core *c, uint32_t vr) { return c->fmi_version == 3 && vr == n_variables(); }

/* AdapterSlave._guard around pythonfmu's accessors: a wrong reference or type is a failure */
static int bad_reference(ec_core *c, const char *function, uint32_t vr, const char *type) {
    char what[256];
    if (variable(vr) == NULL) snprintf(what, sizeof what, "%s failed: KeyError: %lu", function, (unsigned long)vr);
    else snprintf(what, sizeof what, "%s failed: TypeError: Variable with valueReference=%lu is not of type %s!",
                  function, (unsigned long)vr, type);
    return fail_call(c, ST_ERROR, what);
}

/* the checks shared by every accessor: state, NULL arrays, references of type `type` */
static int access(ec_core *c, const char *function, int allowed, const uint32_t vr[], size_t n, const void *value,
                  ec_type type, const char *type_name, int *status) {
    if (!begin(c, function, allowed)) { *status = ST_ERROR; return 0; }
    if (n == 0) { *status = finish_moving(c, ST_OK); return 0; }
    if (vr == NULL || value == NULL) {
        *status = finish_moving(c, ec_refuse(c, function, "NULL value reference or value array"));
        return 0;
    }
    for (size_t k = 0; k < n; ++k) {
        const ec_variable *v = variable(vr[k]);
        if (type == EC_REAL && is_time(c, vr[k])) continue;
        if (v == NULL || v->type != type) {
            *status = finish_moving(c, bad_reference(c, function, vr[k], type_name));
            return 0;
        }
    }
    return 1;
}

/* in Initialization Mode outputs are initial unknowns: computed from the current parameters
   and inputs when something changed (a failure is only recorded: exitInitializationMode logs it) */
static void probe_outputs(ec_core *c, const uint32_t vr[], size_t n) {
    if (c->phase != PHASE_INITIALIZATION || !c->dirty) return;
    for (size_t k = 0; k < n; ++k) {
        const ec_variable *v = variable(vr[k]);
        if (v != NULL && v->causality == EC_OUTPUT) {
            initialize_now(c, 0);
            return;
        }
    }
}

int ec_get_real(ec_core *c, const uint32_t vr[], size_t n, double value[]) {
    int status;
    if (!access(c, "fmi2GetReal", EC_S_READABLE, vr, n, value, EC_REAL, "Real", &status)) return status;
    probe_outputs(c, vr, n);
    for (size_t k = 0; k < n; ++k) value[k] = is_time(c, vr[k]) ? c->time : c->inst.values[vr[k]].r;
    return finish_moving(c, ST_OK);
}

int ec_get_integer(ec_core *c, const uint32_t vr[], size_t n, int32_t value[]) {
    int status;
    if (!access(c, "fmi2GetInteger", EC_S_READABLE, vr, n, value, EC_INTEGER, "Integer", &status)) return status;
    for (size_t k = 0; k < n; ++k) value[k] = c->inst.values[vr[k]].i;
    return finish_moving(c, ST_OK);
}

int ec_get_boolean(ec_core *c, const uint32_t vr[], size_t n, int value[]) {
    int status; /* no Boolean variables: every reference is refused */
    access(c, "fmi2GetBoolean", EC_S_READABLE, vr, n, value, (ec_type)-1, "Boolean", &status);
    return status;
}

int ec_get_string(ec_core *c, const uint32_t vr[], size_t n, const char *value[]) {
    int status;
    if (!access(c, "fmi2GetString", EC_S_READABLE, vr, n, value, EC_STRING, "String", &status)) return status;
    for (size_t k = 0; k < n; ++k) value[k] = c->inst.values[vr[k]].s;
    return finish_moving(c, ST_OK);
}

/* AdapterSlave._setter for variable `vr` (0 after a failure, logged) */
static int settable(ec_core *c, const char *function, const char *type_name, uint32_t vr) {
    const ec_variable *v = variable(vr);
    char what[FAILURE_MAX], old[600];
    if (v->causality == EC_OUTPUT) {
        snprintf(what, sizeof what, "%s failed: TypeError: 'NoneType' object is not callable", function);
        fail_call(c, ST_ERROR, what);
        return 0;
    }
    if (v->causality == EC_PARAMETER && !v->tunable && c->phase == PHASE_STEPPING) {
        if (v->type == EC_STRING) py_string(c->inst.values[vr].s, old, sizeof old);
        else if (v->type == EC_INTEGER) snprintf(old, sizeof old, "%ld", (long)c->inst.values[vr].i);
        else ec_repr_float(c->inst.values[vr].r, old, sizeof old);
        snprintf(what, sizeof what, "%s failed: StepError: parameter '%s' is fixed after initialization; fmi2Set%s "
                 "refused (the value stays %s)", function, v->name, type_name, old);
        fail_call(c, ST_ERROR, what);
        return 0;
    }
    return 1;
}

static void mark_set(ec_core *c, uint32_t vr) {
    c->dirty = 1;
    if (variable(vr)->causality == EC_PARAMETER && c->phase == PHASE_STEPPING) c->retuned = 1;
}

/* the refusal of FMI 3.0's `time` (fmus/_bridge.py Instance3: the call fails, the instance does not) */
static int time_not_settable(ec_core *c, const char *function) {
    core_log(c, ST_ERROR, "%s: %s failed: ValueError: variable 'time' (value reference %lu) is the independent "
             "variable and cannot be set", c->name, function, (unsigned long)n_variables());
    return ST_ERROR;
}

int ec_set_real(ec_core *c, const uint32_t vr[], size_t n, const double value[]) {
    int status;
    if (!access(c, "fmi2SetReal", EC_S_WRITABLE, vr, n, value, EC_REAL, "Real", &status)) return status;
    for (size_t k = 0; k < n; ++k)
        if (is_time(c, vr[k])) return finish_moving(c, time_not_settable(c, "fmi2SetReal"));
    for (size_t k = 0; k < n; ++k) {
        if (!settable(c, "fmi2SetReal", "Real", vr[k])) return finish_moving(c, ST_ERROR);
        c->inst.values[vr[k]].r = value[k];
        mark_set(c, vr[k]);
    }
    return finish_moving(c, ST_OK);
}

int ec_set_integer(ec_core *c, const uint32_t vr[], size_t n, const int32_t value[]) {
    int status;
    if (!access(c, "fmi2SetInteger", EC_S_WRITABLE, vr, n, value, EC_INTEGER, "Integer", &status)) return status;
    for (size_t k = 0; k < n; ++k) {
        if (!settable(c, "fmi2SetInteger", "Integer", vr[k])) return finish_moving(c, ST_ERROR);
        c->inst.values[vr[k]].i = value[k];
        mark_set(c, vr[k]);
    }
    return finish_moving(c, ST_OK);
}

int ec_set_boolean(ec_core *c, const uint32_t vr[], size_t n, const int value[]) {
    int status;
    access(c, "fmi2SetBoolean", EC_S_WRITABLE, vr, n, value, (ec_type)-1, "Boolean", &status);
    return status;
}

int ec_set_string(ec_core *c, const uint32_t vr[], size_t n, const char *const value[]) {
    int status;
    if (!access(c, "fmi2SetString", EC_S_WRITABLE, vr, n, value, EC_STRING, "String", &status)) return status;
    for (size_t k = 0; k < n; ++k) { /* the bridge decodes every value before the slave sees one */
        const char *reason = NULL, *s = value[k] ? value[k] : "";
        long at = ec_utf8_invalid_at(s, &reason);
        if (at >= 0) {
            core_log(c, ST_ERROR, "%s: fmi2SetString failed: UnicodeDecodeError: 'utf-8' codec can't decode byte "
                     "0x%02x in position %ld: %s", c->name, (unsigned)(unsigned char)s[at], at, reason);
            return finish_moving(c, ST_ERROR);
        }
    }
    for (size_t k = 0; k < n; ++k) {
        if (!settable(c, "fmi2SetString", "String", vr[k])) return finish_moving(c, ST_ERROR);
        char *copy = copy_string(value[k] ? value[k] : "");
        if (copy == NULL) return finish_moving(c, ec_refuse(c, "fmi2SetString", "out of memory"));
        free((char *)c->inst.values[vr[k]].s);
        c->inst.values[vr[k]].s = copy;
        mark_set(c, vr[k]);
    }
    return finish_moving(c, ST_OK);
}

/* ====================================================================== FMU states
 * Bytes (little-endian whatever the platform, so a state moves between them):
 *   "ECFMUST\0", u16 format, u8 FMI state, text model identifier, text GUID, u32 CRC-32 of the payload;
 *   payload: u32 n; n values ('f' f64 | 'i' i32 | 's' text); t_start f64; u8 has step, step f64;
 *   u8 phase, initialized, dirty, retuned, has failure; text failure; time f64; u32 m, m model bytes.
 * text = u32 length + UTF-8 bytes. */
typedef struct {
    unsigned char *data;
    size_t size, at;
} Writer;

static void put(Writer *w, const void *bytes, size_t n) {
    if (w->data != NULL) memcpy(w->data + w->at, bytes, n);
    w->at += n;
}
static void put_u8(Writer *w, unsigned v) { unsigned char b = (unsigned char)v; put(w, &b, 1); }
static void put_u32(Writer *w, uint32_t v) {
    unsigned char b[4] = {(unsigned char)v, (unsigned char)(v >> 8), (unsigned char)(v >> 16), (unsigned char)(v >> 24)};
    put(w, b, 4);
}
static void put_f64(Writer *w, double x) {
    uint64_t bits;
    memcpy(&bits, &x, 8);
    put_u32(w, (uint32_t)bits);
    put_u32(w, (uint32_t)(bits >> 32));
}
static void put_text(Writer *w, const char *s) {
    size_t n = strlen(s);
    put_u32(w, (uint32_t)n);
    put(w, s, n);
}

static uint32_t crc32_of(const unsigned char *data, size_t n) {
    static const uint32_t nibble[16] = {
        0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu, 0x76DC4190u, 0x6B6B51F4u, 0x4DB26158u, 0x5005713Cu,
        0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu, 0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu};
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        crc ^= data[i];
        crc = (crc >> 4) ^ nibble[crc & 15];
        crc = (crc >> 4) ^ nibble[crc & 15];
    }
    return crc ^ 0xFFFFFFFFu;
}

static size_t model_state_size(const ec_core *c) {
    return c->initialized && model()->state_size != NULL ? model()->state_size(&c->inst) : 0;
}

static void write_payload(const ec_core *c, Writer *w, size_t model_size) {
    put_u32(w, (uint32_t)n_variables());
    for (size_t i = 0; i < n_variables(); ++i) {
        const ec_variable *v = &model()->variables[i];
        if (v->type == EC_STRING) { put_u8(w, 's'); put_text(w, c->inst.values[i].s); }
        else if (v->type == EC_INTEGER) { put_u8(w, 'i'); put_u32(w, (uint32_t)c->inst.values[i].i); }
        else { put_u8(w, 'f'); put_f64(w, c->inst.values[i].r); }
    }
    put_f64(w, c->inst.t_start);
    put_u8(w, c->inst.step_size != 0.0);
    put_f64(w, c->inst.step_size);
    put_u8(w, (unsigned)c->phase);
    put_u8(w, (unsigned)c->initialized);
    put_u8(w, (unsigned)c->dirty);
    put_u8(w, (unsigned)c->retuned);
    put_u8(w, (unsigned)c->has_failure);
    put_text(w, c->failure);
    put_f64(w, c->time);
    put_u32(w, (uint32_t)model_size);
    if (model_size) {
        if (w->data != NULL) model()->state_save(&c->inst, w->data + w->at);
        w->at += model_size;
    }
}

static void write_header(Writer *w, int machine, uint32_t crc) {
    put(w, STATE_MAGIC, 8); /* with its terminator */
    put_u8(w, STATE_FORMAT & 0xFF);
    put_u8(w, STATE_FORMAT >> 8);
    put_u8(w, (unsigned)machine);
    put_text(w, EC_MODEL_IDENTIFIER);
    put_text(w, EC_GUID);
    put_u32(w, crc);
}

static ec_state *new_state(const ec_core *c, int machine) {
    size_t model_size = model_state_size(c);
    Writer head = {NULL, 0, 0}, body = {NULL, 0, 0};
    write_header(&head, machine, 0);
    write_payload(c, &body, model_size);
    ec_state *s = calloc(1, sizeof *s);
    unsigned char *bytes = malloc(head.at + body.at);
    if (s == NULL || bytes == NULL) { free(s); free(bytes); return NULL; }
    Writer out = {bytes + head.at, body.at, 0};
    write_payload(c, &out, model_size);
    Writer header = {bytes, head.at, 0};
    write_header(&header, machine, crc32_of(bytes + head.at, body.at));
    s->tag = STATE_TAG;
    s->machine = machine;
    s->size = head.at + body.at;
    s->bytes = bytes;
    return s;
}

typedef struct {
    const unsigned char *data;
    size_t size, at;
    char *why; /* FAILURE_MAX bytes: "StateFormatError: ..." once a read fails */
} Reader;

static int format_error(Reader *r, const char *format, ...) {
    if (r->why[0]) return 0;
    int n = snprintf(r->why, FAILURE_MAX, "StateFormatError: ");
    va_list args;
    va_start(args, format);
    vsnprintf(r->why + n, FAILURE_MAX - (size_t)n, format, args);
    va_end(args);
    return 0;
}

static const unsigned char *take(Reader *r, size_t n) {
    if (r->why[0]) return NULL;
    if (n > r->size - r->at) {
        format_error(r, "the FMU state is truncated: %lu bytes needed at offset %lu of %lu", (unsigned long)n,
                     (unsigned long)r->at, (unsigned long)r->size);
        return NULL;
    }
    const unsigned char *p = r->data + r->at;
    r->at += n;
    return p;
}
static unsigned get_u8(Reader *r) { const unsigned char *p = take(r, 1); return p ? p[0] : 0; }
static uint32_t get_u32(Reader *r) {
    const unsigned char *p = take(r, 4);
    return p ? (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24 : 0;
}
static double get_f64(Reader *r) {
    uint64_t lo = get_u32(r), hi = get_u32(r), bits = lo | hi << 32;
    double x;
    memcpy(&x, &bits, 8);
    return x;
}
/* a text (u32 length + bytes) as a malloc'd string, or NULL */
static char *get_text(Reader *r) {
    uint32_t n = get_u32(r);
    if (r->why[0]) return NULL;
    if (n > r->size - r->at) {
        format_error(r, "the FMU state claims %lu items at offset %lu, more than its bytes", (unsigned long)n,
                     (unsigned long)r->at);
        return NULL;
    }
    const unsigned char *p = take(r, n);
    char *s = p ? malloc((size_t)n + 1) : NULL;
    if (s == NULL) { format_error(r, "out of memory"); return NULL; }
    memcpy(s, p, n);
    s[n] = '\0';
    if (memchr(s, '\0', n) != NULL || ec_utf8_invalid_at(s, NULL) >= 0) {
        free(s);
        format_error(r, "the FMU state has a string that is not UTF-8 at offset %lu", (unsigned long)r->at);
        return NULL;
    }
    return s;
}

static int known_machine(unsigned m) {
    return m == EC_S_INSTANTIATED || m == EC_S_INIT || m == EC_S_STEP_COMPLETE || m == EC_S_STEP_FAILED ||
           m == EC_S_TERMINATED || m == EC_S_ERROR;
}

/* check the header and CRC of `bytes`; on success r->at is the payload's offset and *machine set */
static int read_header(Reader *r, int *machine) {
    if (r->size < HEADER_SIZE || memcmp(r->data, STATE_MAGIC, 8) != 0)
        return format_error(r, "the %lu bytes are not a serialized FMU state of elevator-cosim (no ECFMUST header)",
                            (unsigned long)r->size);
    r->at = 8;
    unsigned version = get_u8(r);
    version |= get_u8(r) << 8;
    unsigned m = get_u8(r);
    if (version != STATE_FORMAT)
        return format_error(r, "FMU state format version %u; this FMU reads version %u", version, STATE_FORMAT);
    char *fmu = get_text(r), *guid = fmu ? get_text(r) : NULL;
    int same = fmu && guid && strcmp(fmu, EC_MODEL_IDENTIFIER) == 0 && strcmp(guid, EC_GUID) == 0;
    if (fmu && guid && !same)
        format_error(r, "the FMU state belongs to '%.200s' (GUID %.200s), not to this FMU '%s' (GUID %s)", fmu, guid,
                     EC_MODEL_IDENTIFIER, EC_GUID);
    free(fmu);
    free(guid);
    if (!same) return 0;
    if (!known_machine(m)) return format_error(r, "the FMU state records an unknown FMI state code %u", m);
    uint32_t crc = get_u32(r);
    if (r->why[0]) return 0;
    if (crc32_of(r->data + r->at, r->size - r->at) != crc)
        return format_error(r, "the FMU state is truncated or corrupted (CRC-32 mismatch over %lu bytes)",
                            (unsigned long)(r->size - r->at));
    *machine = (int)m;
    return 1;
}

/* what the payload holds, decoded (values in a fresh array; strings malloc'd) */
typedef struct {
    ec_value *values;
    double t_start, step_size, time;
    int has_step, phase, initialized, dirty, retuned, has_failure;
    char *failure;
    const unsigned char *model_bytes;
    size_t model_size;
} Snapshot;

static void free_snapshot(Snapshot *s) {
    if (s->values != NULL)
        for (size_t i = 0; i < n_variables(); ++i)
            if (model()->variables[i].type == EC_STRING) free((char *)s->values[i].s);
    free(s->values);
    free(s->failure);
    memset(s, 0, sizeof *s);
}

static int read_payload(Reader *r, Snapshot *s) {
    uint32_t n = get_u32(r);
    if (r->why[0]) return 0;
    if (n != n_variables())
        return format_error(r, "the FMU state holds %lu variables; %s has %lu", (unsigned long)n, EC_MODEL_IDENTIFIER,
                            (unsigned long)n_variables());
    s->values = calloc(n ? n : 1, sizeof *s->values);
    if (s->values == NULL) return format_error(r, "out of memory");
    for (size_t i = 0; i < n && !r->why[0]; ++i) {
        const ec_variable *v = &model()->variables[i];
        unsigned tag = get_u8(r), want = v->type == EC_STRING ? 's' : v->type == EC_INTEGER ? 'i' : 'f';
        if (r->why[0]) break;
        if (tag != want)
            return format_error(r, "the FMU state has the type tag '%c' for %s at offset %lu, expected '%c'",
                                tag >= 0x20 && tag < 0x7f ? (int)tag : '?', v->name, (unsigned long)(r->at - 1),
                                (int)want);
        if (tag == 's') s->values[i].s = get_text(r);
        else if (tag == 'i') s->values[i].i = (int32_t)get_u32(r);
        else s->values[i].r = get_f64(r);
    }
    s->t_start = get_f64(r);
    s->has_step = (int)get_u8(r);
    s->step_size = get_f64(r);
    s->phase = (int)get_u8(r);
    s->initialized = (int)get_u8(r);
    s->dirty = (int)get_u8(r);
    s->retuned = (int)get_u8(r);
    s->has_failure = (int)get_u8(r);
    s->failure = get_text(r);
    s->time = get_f64(r);
    uint32_t m = get_u32(r);
    if (r->why[0]) return 0;
    if (s->phase > PHASE_STEPPING || s->initialized > 1 || s->dirty > 1 || s->retuned > 1 || s->has_failure > 1 ||
        s->has_step > 1 || (s->has_step && !(s->step_size > 0.0)) || (!s->has_step && s->step_size != 0.0) ||
        !isfinite(s->t_start) || !isfinite(s->step_size) || !isfinite(s->time) || (!s->initialized && m != 0))
        return format_error(r, "the FMU state's own fields are malformed");
    if (strlen(s->failure) >= FAILURE_MAX) return format_error(r, "the FMU state's failure message is too long");
    s->model_bytes = take(r, m);
    s->model_size = m;
    if (r->why[0]) return 0;
    if (r->at != r->size)
        return format_error(r, "%lu stray bytes after the FMU state", (unsigned long)(r->size - r->at));
    return 1;
}

/* decode `bytes`; 0 with r.why set when they are not a state of this FMU */
static int decode(const unsigned char *bytes, size_t size, char *why, int *machine, Snapshot *s) {
    Reader r = {bytes, size, 0, why};
    why[0] = '\0';
    memset(s, 0, sizeof *s);
    if (read_header(&r, machine) && read_payload(&r, s)) return 1;
    free_snapshot(s);
    return 0;
}

/* AdapterSlave._check_restored_values: each value within its declared range, parameters finite */
static int check_restored(ec_core *c, const Snapshot *s) {
    for (size_t i = 0; i < n_variables(); ++i) {
        const ec_variable *v = &model()->variables[i];
        if (v->type == EC_STRING) continue;
        double x = v->type == EC_INTEGER ? (double)s->values[i].i : s->values[i].r;
        char got[40], lo[40] = "None", hi[40] = "None";
        py_number(v->type, x, got, sizeof got);
        if (v->type == EC_REAL && v->causality == EC_PARAMETER && !isfinite(x)) {
            ec_fail(&c->inst, EC_ERROR, "StepError: FMU state: %s=%s must be finite", v->name, got);
            return 0;
        }
        if ((v->has_min && x < v->min) || (v->has_max && x > v->max)) {
            if (v->has_min) py_number(v->type, v->min, lo, sizeof lo);
            if (v->has_max) py_number(v->type, v->max, hi, sizeof hi);
            ec_fail(&c->inst, EC_ERROR, "StepError: FMU state: %s=%s is outside its declared range [%s, %s]", v->name,
                    got, lo, hi);
            return 0;
        }
    }
    return 1;
}

/* AdapterSlave._restore: the values and fields of a decoded snapshot, then the model's own */
static int restore(ec_core *c, Snapshot *s) {
    c->inst.message[0] = '\0';
    if (!check_restored(c, s)) return 0;
    for (size_t i = 0; i < n_variables(); ++i) {
        if (model()->variables[i].type == EC_STRING) {
            free((char *)c->inst.values[i].s);
            c->inst.values[i].s = s->values[i].s;
            s->values[i].s = NULL; /* moved */
        } else {
            c->inst.values[i] = s->values[i];
        }
    }
    c->inst.t_start = s->t_start;
    c->inst.step_size = s->has_step ? s->step_size : 0.0;
    c->phase = s->phase;
    c->initialized = s->initialized;
    c->dirty = s->dirty;
    c->retuned = s->retuned;
    c->has_failure = s->has_failure;
    copy_text(c->failure, sizeof c->failure, s->failure);
    c->time = s->time;
    if (!c->initialized) return 1;
    if (model()->state_load == NULL) return s->model_size == 0 || (ec_fail(&c->inst, EC_ERROR, "StepError: the "
                                                                           "model keeps no state"), 0);
    return model()->state_load(&c->inst, s->model_bytes, s->model_size) <= EC_WARNING;
}

static ec_state *our_state(ec_core *c, const char *function, ec_state *state) {
    if (state == NULL) { ec_refuse(c, function, "NULL FMU state"); return NULL; }
    if (state->tag != STATE_TAG || state->bytes == NULL) {
        ec_refuse(c, function, "not an FMU state of this FMU (freed, or from another FMU)");
        return NULL;
    }
    return state;
}

int ec_is_state(const void *pointer) { return pointer != NULL && ((const ec_state *)pointer)->tag == STATE_TAG; }

/* store `fresh` in *state (FMI 2.0: a non-NULL *state of ours is overwritten) */
static void keep_state(ec_state **state, ec_state *fresh) {
    ec_state *old = *state;
    if (old != NULL && old->tag == STATE_TAG) {
        free(old->bytes);
        *old = *fresh;
        free(fresh);
    } else {
        *state = fresh;
    }
}

int ec_get_state(ec_core *c, ec_state **state) {
    if (!begin(c, "fmi2GetFMUstate", EC_S_ALIVE)) return ST_ERROR;
    if (state == NULL) return finish(c, ec_refuse(c, "fmi2GetFMUstate", "NULL FMU state pointer"));
    ec_state *fresh = new_state(c, c->machine);
    if (fresh == NULL) return finish(c, ec_refuse(c, "fmi2GetFMUstate", "out of memory"));
    keep_state(state, fresh);
    return finish(c, ST_OK);
}

int ec_set_state(ec_core *c, ec_state *state) {
    if (!begin(c, "fmi2SetFMUstate", EC_S_ALIVE)) return ST_ERROR;
    if (our_state(c, "fmi2SetFMUstate", state) == NULL) return finish(c, ST_ERROR);
    char why[FAILURE_MAX], what[FAILURE_MAX + 64];
    int machine = EC_S_INSTANTIATED;
    Snapshot s;
    if (!decode(state->bytes, state->size, why, &machine, &s)) { /* a state we wrote: only a bug gets here */
        snprintf(what, sizeof what, "fmi2SetFMUstate failed: %s", why);
        return finish_moving(c, fail_call(c, ST_ERROR, what));
    }
    int ok = restore(c, &s);
    free_snapshot(&s);
    if (!ok) {
        snprintf(what, sizeof what, "fmi2SetFMUstate failed: %s", c->inst.message);
        return finish_moving(c, fail_call(c, ST_ERROR, what));
    }
    c->machine = machine;
    return finish_moving(c, ST_OK);
}

int ec_free_state(ec_core *c, ec_state **state) {
    if (!begin(c, "fmi2FreeFMUstate", EC_S_ALIVE)) return ST_ERROR;
    if (state == NULL) return finish(c, ec_refuse(c, "fmi2FreeFMUstate", "NULL FMU state pointer"));
    if (*state == NULL) return finish(c, ST_OK);
    if (our_state(c, "fmi2FreeFMUstate", *state) == NULL) return finish(c, ST_ERROR);
    free((*state)->bytes);
    (*state)->bytes = NULL;
    (*state)->tag = 0;
    free(*state);
    *state = NULL;
    return finish(c, ST_OK);
}

int ec_state_size(ec_core *c, ec_state *state, size_t *size) {
    if (!begin(c, "fmi2SerializedFMUstateSize", EC_S_ALIVE)) return ST_ERROR;
    if (size == NULL) return finish(c, ec_refuse(c, "fmi2SerializedFMUstateSize", "NULL size pointer"));
    if (our_state(c, "fmi2SerializedFMUstateSize", state) == NULL) return finish(c, ST_ERROR);
    *size = state->size;
    return finish(c, ST_OK);
}

int ec_serialize_state(ec_core *c, ec_state *state, unsigned char bytes[], size_t size) {
    if (!begin(c, "fmi2SerializeFMUstate", EC_S_ALIVE)) return ST_ERROR;
    if (bytes == NULL) return finish(c, ec_refuse(c, "fmi2SerializeFMUstate", "NULL byte buffer"));
    if (our_state(c, "fmi2SerializeFMUstate", state) == NULL) return finish(c, ST_ERROR);
    if (size < state->size) {
        core_log(c, ST_ERROR, "%s: fmi2SerializeFMUstate failed: ValueError: buffer of %lu bytes for a state of %lu "
                 "bytes (call fmi2SerializedFMUstateSize first)", c->name, (unsigned long)size,
                 (unsigned long)state->size);
        return finish(c, ST_ERROR);
    }
    memcpy(bytes, state->bytes, state->size);
    return finish(c, ST_OK);
}

int ec_deserialize_state(ec_core *c, const unsigned char bytes[], size_t size, ec_state **state) {
    if (!begin(c, "fmi2DeSerializeFMUstate", EC_S_ALIVE)) return ST_ERROR;
    if (state == NULL || bytes == NULL)
        return finish(c, ec_refuse(c, "fmi2DeSerializeFMUstate", state == NULL ? "NULL FMU state pointer"
                                                                                : "NULL byte buffer"));
    char why[FAILURE_MAX];
    int machine = EC_S_INSTANTIATED;
    Snapshot s;
    if (!decode(bytes, size, why, &machine, &s)) {
        core_log(c, ST_ERROR, "%s: fmi2DeSerializeFMUstate failed: %s", c->name, why);
        return finish(c, ST_ERROR); /* a refused state leaves the instance as it was */
    }
    free_snapshot(&s);
    ec_state *fresh = calloc(1, sizeof *fresh);
    unsigned char *copy = malloc(size ? size : 1);
    if (fresh == NULL || copy == NULL) {
        free(fresh);
        free(copy);
        return finish(c, ec_refuse(c, "fmi2DeSerializeFMUstate", "out of memory"));
    }
    memcpy(copy, bytes, size);
    fresh->tag = STATE_TAG;
    fresh->machine = machine;
    fresh->size = size;
    fresh->bytes = copy;
    keep_state(state, fresh);
    return finish(c, ST_OK);
}
