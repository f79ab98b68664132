/*
 * CfdSurrogate: an FMI 2.0 Co-Simulation FMU written in plain C, standing in
 * for a user's own aerodynamic model (e.g. a surrogate fitted to CFD runs).
 *
 *   F_hx = 0.5 * C_hx(v) * rho * v^2 * area                     [N]
 *
 * C_hx(v) interpolates linearly in a five-point table at the fixed speeds
 * V_TABLE (clamped outside); the five coefficients are tunable parameters
 * C_hx_0 .. C_hx_4. The output is a direct algebraic function of the input,
 * so it is valid as soon as v is set (direct feedthrough), in every mode.
 *
 * fail_at >= 0 makes doStep return fmi2Error once the communication point
 * reaches it: a deterministic failure for testing hosts. crash_at >= 0 makes
 * doStep write through a NULL pointer there instead (the process dies by
 * SIGSEGV, as a buggy third-party FMU does), and hang_at >= 0 makes it wait
 * forever (pause(): signals arrive, but control never returns to the host).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define MODEL_NAME "CfdSurrogate"
#define GUID "{8c4e810f-3df3-4a00-8276-176fa3c9f001}"
#define N_TABLE 5

enum {
    VR_RHO = 0, VR_AREA = 1, VR_C0 = 2, /* 2..6: C_hx_0..C_hx_4 */
    VR_V = 7, VR_F_HX = 8, VR_C_HX = 9, VR_FAIL_AT = 10, VR_CRASH_AT = 11, VR_HANG_AT = 12,
    N_REAL = 13
};

static const double V_TABLE[N_TABLE] = {0.0, 2.0, 4.0, 6.0, 8.0}; /* [m/s] */
static const double C_DEFAULT[N_TABLE] = {1.20, 1.18, 1.16, 1.15, 1.14};

typedef enum { ST_INSTANTIATED, ST_INIT, ST_STEP, ST_TERMINATED, ST_ERROR } State;

typedef struct {
    double r[N_REAL];
    double time;
    State state;
    char *name;
    fmi2CallbackFunctions cb;
    fmi2Boolean logging;
} Model;

static double coefficient(const Model *m, double v) {
    double s = v < 0 ? -v : v; /* the table is symmetric in the direction of travel */
    if (s <= V_TABLE[0]) return m->r[VR_C0];
    for (int k = 1; k < N_TABLE; ++k) {
        if (s <= V_TABLE[k]) {
            double w = (s - V_TABLE[k - 1]) / (V_TABLE[k] - V_TABLE[k - 1]);
            return (1.0 - w) * m->r[VR_C0 + k - 1] + w * m->r[VR_C0 + k];
        }
    }
    return m->r[VR_C0 + N_TABLE - 1];
}

/* Outputs are recomputed whenever an input or parameter changes. */
static void update(Model *m) {
    double v = m->r[VR_V];
    double c = coefficient(m, v);
    m->r[VR_C_HX] = c;
    m->r[VR_F_HX] = 0.5 * c * m->r[VR_RHO] * v * v * m->r[VR_AREA];
}

static void reset_values(Model *m) {
    m->r[VR_RHO] = 1.225;
    m->r[VR_AREA] = 3.8;
    for (int k = 0; k < N_TABLE; ++k) m->r[VR_C0 + k] = C_DEFAULT[k];
    m->r[VR_V] = 0.0;
    m->r[VR_FAIL_AT] = -1.0;
    m->r[VR_CRASH_AT] = -1.0;
    m->r[VR_HANG_AT] = -1.0;
    m->time = 0.0;
    update(m);
}

#define ONLY_REAL_VARIABLES
#include "fmi2_common.h"

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ((Model *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Model *)c)->state = ST_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    update(m);
    m->state = ST_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Model *)c)->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Model *m = (Model *)c;
    reset_values(m);
    m->state = ST_INSTANTIATED;
    return fmi2OK;
}

/* ---------------------------------------------------------------- values */

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Model *m = (Model *)c;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= N_REAL || vr[i] == VR_F_HX || vr[i] == VR_C_HX) {
            logmsg(m, fmi2Error, "SetReal: value reference is not settable");
            return fmi2Error;
        }
        m->r[vr[i]] = value[i];
    }
    update(m);
    return fmi2OK;
}


/* ---------------------------------------------------------------- co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Model *m = (Model *)c;
    (void)noSetPrior;
    double fail_at = m->r[VR_FAIL_AT];
    if (m->r[VR_CRASH_AT] >= 0.0 && t + 0.5 * h >= m->r[VR_CRASH_AT]) {
        volatile double *nowhere = NULL;
        *nowhere = t; /* the requested crash: SIGSEGV */
    }
    while (m->r[VR_HANG_AT] >= 0.0 && t + 0.5 * h >= m->r[VR_HANG_AT]) pause(); /* the requested hang */
    if (fail_at >= 0.0 && t + 0.5 * h >= fail_at) {
        char msg[128];
        snprintf(msg, sizeof msg, "CfdSurrogate: requested failure at t = %g s (fail_at = %g)", t, fail_at);
        logmsg(m, fmi2Error, msg);
        m->state = ST_ERROR;
        return fmi2Error;
    }
    m->time = t + h;
    update(m);
    return fmi2OK;
}
