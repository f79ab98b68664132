/*
 * TypedPorts: an FMI 2.0 Co-Simulation FMU in plain C with every variable type a host has to
 * move, and the habits of other tools' exports that a host has to cope with:
 *
 *   - Integer, Enumeration (type Mode: Off = 1, Low = 2, High = 3) and Boolean inputs and
 *     outputs, a String parameter (its length is an Integer output);
 *   - structured and quoted names as Modelica tools write them: `a.b[1].c`, `X[1]`, `der(x)`
 *     (a local), `'quoted name'`;
 *   - `held`, an input that fmi2ExitInitializationMode resets to 0 (as Hopsan exports do), so
 *     a value set only before initialization is lost;
 *   - `tol`, the tolerance fmi2SetupExperiment received (-1 if none), and a DefaultExperiment
 *     tolerance of 1e-5 in the modelDescription.
 *
 * Outputs (recomputed whenever an input is set, and after each step):
 *   count        steps taken
 *   y_int        2 u_int + count
 *   y_enum       (u_enum + count) mod 3 + 1
 *   y_bool       u_bool xor (count odd)
 *   X[1]         gain a.b[1].c + u_enum + 0.5 u_bool + 0.25 u_int
 *   der(x)       2 X[1]              (local)
 *   'quoted name'  the time of the last communication point
 *   held_out     held
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MODEL_NAME "TypedPorts"
#define GUID "{5f0d3c1e-7a0b-4f6e-9d51-7e9ed0a70001}"

enum { R_ABC = 0, R_HELD, R_GAIN, R_X1, R_DERX, R_QUOTED, R_TOL, R_HELD_OUT, N_REAL };
enum { I_U_INT = 0, I_U_ENUM, I_Y_INT, I_Y_ENUM, I_COUNT, I_LABEL_LENGTH, N_INT };
enum { B_U_BOOL = 0, B_Y_BOOL, N_BOOL };
enum { S_LABEL = 0, N_STRING };

/* which variables a host may set (inputs and parameters) */
static const int REAL_SETTABLE[N_REAL] = {1, 1, 1, 0, 0, 0, 0, 0};
static const int INT_SETTABLE[N_INT] = {1, 1, 0, 0, 0, 0};
static const int BOOL_SETTABLE[N_BOOL] = {1, 0};

typedef struct {
    double r[N_REAL];
    int i[N_INT];
    int b[N_BOOL];
    char *label;
    double time;
    char *name;
    fmi2CallbackFunctions cb;
    fmi2Boolean logging;
} Model;

static void update(Model *m) {
    int count = m->i[I_COUNT];
    m->i[I_Y_INT] = 2 * m->i[I_U_INT] + count;
    m->i[I_Y_ENUM] = (m->i[I_U_ENUM] + count) % 3 + 1;
    m->b[B_Y_BOOL] = (m->b[B_U_BOOL] != 0) != (count % 2 == 1);
    m->r[R_X1] = m->r[R_GAIN] * m->r[R_ABC] + m->i[I_U_ENUM] + 0.5 * (m->b[B_U_BOOL] != 0) + 0.25 * m->i[I_U_INT];
    m->r[R_DERX] = 2.0 * m->r[R_X1];
    m->r[R_QUOTED] = m->time;
    m->r[R_HELD_OUT] = m->r[R_HELD];
    m->i[I_LABEL_LENGTH] = (int)strlen(m->label);
}

static int set_label(Model *m, const char *text) {
    char *copy = (char *)malloc(strlen(text) + 1);
    if (!copy) return 0;
    strcpy(copy, text);
    free(m->label);
    m->label = copy;
    return 1;
}

static void reset_values(Model *m) {
    memset(m->r, 0, sizeof m->r);
    memset(m->i, 0, sizeof m->i);
    memset(m->b, 0, sizeof m->b);
    m->r[R_GAIN] = 1.0;
    m->r[R_TOL] = -1.0;
    m->i[I_U_ENUM] = 1;
    m->time = 0.0;
    set_label(m, "none");
    update(m);
}

#define OWN_FREE_INSTANCE /* frees its label too */
#include "fmi2_common.h"

void fmi2FreeInstance(fmi2Component c) {
    Model *m = (Model *)c;
    if (!m) return;
    free(m->label);
    free(m->name);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    Model *m = (Model *)c;
    (void)stopDef; (void)stop;
    m->time = start;
    m->r[R_TOL] = tolDef ? tol : -1.0;
    update(m);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    m->r[R_HELD] = 0.0; /* as a Hopsan export: the input's value before initialization is gone */
    update(m);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    reset_values((Model *)c);
    return fmi2OK;
}

/* ---------------------------------------------------------------- values */

static fmi2Status bad(Model *m, const char *what) {
    logmsg(m, fmi2Error, what);
    return fmi2Error;
}

/* fmi2Get<Type> / fmi2Set<Type> over one of the value arrays; setting recomputes the outputs */
#define ACCESSORS(Type, ctype, array, count, settable, convert)                                            \
    fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, ctype value[]) {   \
        Model *m = (Model *)c;                                                                             \
        for (size_t k = 0; k < nvr; ++k) {                                                                 \
            if (vr[k] >= count) return bad(m, "Get" #Type ": bad value reference");                       \
            value[k] = m->array[vr[k]];                                                                    \
        }                                                                                                  \
        return fmi2OK;                                                                                     \
    }                                                                                                      \
    fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,                   \
                             const ctype value[]) {                                                        \
        Model *m = (Model *)c;                                                                             \
        for (size_t k = 0; k < nvr; ++k) {                                                                 \
            if (vr[k] >= count || !settable[vr[k]]) return bad(m, "Set" #Type ": not settable");          \
            m->array[vr[k]] = convert(value[k]);                                                           \
        }                                                                                                  \
        update(m);                                                                                         \
        return fmi2OK;                                                                                     \
    }

#define AS_IS(x) (x)
#define AS_BOOLEAN(x) ((x) ? fmi2True : fmi2False)

ACCESSORS(Real, fmi2Real, r, N_REAL, REAL_SETTABLE, AS_IS)
ACCESSORS(Integer, fmi2Integer, i, N_INT, INT_SETTABLE, AS_IS)
ACCESSORS(Boolean, fmi2Boolean, b, N_BOOL, BOOL_SETTABLE, AS_BOOLEAN)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    Model *m = (Model *)c;
    for (size_t k = 0; k < nvr; ++k) {
        if (vr[k] >= N_STRING) return bad(m, "GetString: bad value reference");
        value[k] = m->label;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    Model *m = (Model *)c;
    for (size_t k = 0; k < nvr; ++k) {
        if (vr[k] >= N_STRING || !value[k]) return bad(m, "SetString: bad value reference or NULL");
        if (!set_label(m, value[k])) return bad(m, "SetString: out of memory");
    }
    update(m);
    return fmi2OK;
}

/* ---------------------------------------------------------------- co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Model *m = (Model *)c;
    (void)noSetPrior;
    m->time = t + h;
    m->i[I_COUNT] += 1;
    update(m);
    return fmi2OK;
}
