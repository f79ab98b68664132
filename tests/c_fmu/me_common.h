/*
 * FMI 2.0 model exchange boilerplate of the ME test FMUs (MEBall.c, MEStair.c, MEOscillator.c):
 * the whole FMI 2.0 API over one array of Real values. Include it after defining
 *
 *   MODEL_NAME, GUID                   strings
 *   N_REAL, N_STATES, N_INDICATORS     sizes; r[] holds every variable (value reference = index)
 *   STATES, DERIVATIVES                value references of the states and of their derivatives
 *   HAS_CS                             1: co-simulation too (fmi2DoStep: RK4, `cs_substeps` per step,
 *                                      inputs held; the model must have no events)
 *   static void reset_values(Model *)              r[] at instantiation
 *   static void derivatives(Model *)               r[DERIVATIVES] (and outputs) from time, states, inputs
 *   static void indicators(const Model *, double *z)
 *   static void event_update(Model *, fmi2EventInfo *)  at an event: discrete changes, reinit, next time event
 *   static void initial_states(Model *)            states from their start parameters (initialization)
 *
 * Model has `double r[N_REAL]`, `double time`, the instance name and callbacks.
 */
#ifndef ELEVCOSIM_ME_COMMON_H
#define ELEVCOSIM_ME_COMMON_H

#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    double r[N_REAL];
    double time;
    char *name;
    fmi2CallbackFunctions cb;
    fmi2Boolean logging;
    int initializing;
} Model;

static const fmi2ValueReference STATE_VR[] = STATES;
static const fmi2ValueReference DER_VR[] = DERIVATIVES;

static void reset_values(Model *m);
static void derivatives(Model *m);
static void indicators(const Model *m, double *z);
static void event_update(Model *m, fmi2EventInfo *info);
static void initial_states(Model *m);

/* instantiation, logging, FMU state, serialization and status: the CS FMUs' boilerplate */
#define FMU_TYPE_OK(type) ((type) == fmi2ModelExchange || ((type) == fmi2CoSimulation && HAS_CS))
#include "fmi2_common.h"

static fmi2Status bad_reference(Model *m, fmi2ValueReference vr) {
    (void)vr;
    logmsg(m, fmi2Error, "value reference out of range");
    return fmi2Error;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ((Model *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Model *)c)->initializing = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    initial_states(m);
    m->initializing = 0;
    derivatives(m);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    Model *m = (Model *)c;
    reset_values(m);
    m->time = 0.0;
    m->initializing = 0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Model *m = (Model *)c;
    if (m->initializing) initial_states(m);
    derivatives(m);
    for (size_t k = 0; k < n; ++k) {
        if (vr[k] >= N_REAL) return bad_reference(m, vr[k]);
        value[k] = m->r[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Model *m = (Model *)c;
    for (size_t k = 0; k < n; ++k) {
        if (vr[k] >= N_REAL) return bad_reference(m, vr[k]);
        m->r[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "no Integer variables") : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "no Integer variables") : fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "no Boolean variables") : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "no Boolean variables") : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "no String variables") : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "no String variables") : fmi2OK;
}

/* ---- model exchange ---------------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Model *m = (Model *)c;
    memset(info, 0, sizeof *info);
    event_update(m, info);
    derivatives(m);
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetPrior, fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)c; (void)noSetPrior;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ((Model *)c)->time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    Model *m = (Model *)c;
    if (nx != N_STATES) return unsupported(c, "wrong number of states");
    for (size_t k = 0; k < nx; ++k) m->r[STATE_VR[k]] = x[k];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Model *m = (Model *)c;
    if (nx != N_STATES) return unsupported(c, "wrong number of states");
    derivatives(m);
    for (size_t k = 0; k < nx; ++k) dx[k] = m->r[DER_VR[k]];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    Model *m = (Model *)c;
    if (nz != N_INDICATORS) return unsupported(c, "wrong number of event indicators");
    indicators(m, z);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Model *m = (Model *)c;
    if (nx != N_STATES) return unsupported(c, "wrong number of states");
    for (size_t k = 0; k < nx; ++k) x[k] = m->r[STATE_VR[k]];
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)c;
    for (size_t k = 0; k < nx; ++k) x[k] = 1.0;
    return fmi2OK;
}

/* ---- co-simulation (HAS_CS): the same equations, RK4 with inputs held over the step ------ */

static void rk4_step(Model *m, double h) {
    double x0[N_STATES + 1], k[4][N_STATES + 1];
    const double t0 = m->time;
    static const double stage[4] = {0.0, 0.5, 0.5, 1.0};
    for (int i = 0; i < N_STATES; ++i) x0[i] = m->r[STATE_VR[i]];
    for (int s = 0; s < 4; ++s) {
        m->time = t0 + stage[s] * h;
        for (int i = 0; i < N_STATES; ++i)
            m->r[STATE_VR[i]] = s == 0 ? x0[i] : x0[i] + stage[s] * h * k[s - 1][i];
        derivatives(m);
        for (int i = 0; i < N_STATES; ++i) k[s][i] = m->r[DER_VR[i]];
    }
    for (int i = 0; i < N_STATES; ++i)
        m->r[STATE_VR[i]] = x0[i] + h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    m->time = t0 + h;
    derivatives(m);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Model *m = (Model *)c;
    (void)noSetPrior;
#if !HAS_CS
    (void)t; (void)h; (void)m; (void)rk4_step;
    return unsupported(c, "model exchange only");
#else
    int n = (int)m->r[CS_SUBSTEPS_VR];
    if (n < 1) n = 1;
    m->time = t;
    for (int s = 0; s < n; ++s) rk4_step(m, h / n);
    m->time = t + h;
    return fmi2OK;
#endif
}

#endif
