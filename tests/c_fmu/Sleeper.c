/*
 * Sleeper: an FMI 2.0 Co-Simulation FMU in plain C whose fmi2DoStep takes long, never returns,
 * or ends the simulation, on demand (a third-party FMU with a long communication step, or the
 * Reference FMUs' Stair, which stops itself at t = 9 s). Variables (value reference: name):
 *
 *   0 y            output: the time at the end of the last step [s]
 *   1 u            input, copied to the output x
 *   2 x            output = u
 *   3 sleep_at     parameter (-1): the doStep from this time on sleeps sleep_for seconds (once)
 *   4 sleep_for    parameter (1): wall seconds of that sleep; negative: it never returns
 *   5 terminate_at parameter (-1): the doStep from this time on returns fmi2Discard, and
 *                  fmi2GetBooleanStatus(fmi2Terminated) is then true (the FMU ended the simulation)
 *
 * The sleep is nanosleep resumed after every signal: the host's signal handlers run (in C), but
 * control returns to the host only when the time is up, as with a long computation.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define MODEL_NAME "Sleeper"
#define GUID "{5d0c2a47-7e1b-4f38-9a26-0c8e1f3b5a27}"
#define OWN_BOOLEAN_STATUS

enum { VR_Y = 0, VR_U = 1, VR_X = 2, VR_SLEEP_AT = 3, VR_SLEEP_FOR = 4, VR_TERMINATE_AT = 5, N_REAL = 6 };

typedef struct {
    double r[N_REAL];
    double time;
    int slept;
    int terminated;
    char *name;
    fmi2CallbackFunctions cb;
    fmi2Boolean logging;
} Model;

static void reset_values(Model *m) {
    memset(m->r, 0, sizeof m->r);
    m->r[VR_SLEEP_AT] = -1.0;
    m->r[VR_SLEEP_FOR] = 1.0;
    m->r[VR_TERMINATE_AT] = -1.0;
    m->time = 0.0;
    m->slept = 0;
    m->terminated = 0;
}

#define ONLY_REAL_VARIABLES
#include "fmi2_common.h"

/* Sleep `seconds` of wall time (forever if negative), resuming after every signal. */
static void sleep_through_signals(double seconds) {
    if (seconds < 0.0) {
        for (;;) pause();
    }
    struct timespec left = {(time_t)seconds, (long)((seconds - (double)(time_t)seconds) * 1e9)};
    while (nanosleep(&left, &left) != 0 && errno == EINTR) {
    }
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Model *m = (Model *)c;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = m->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ((Model *)c)->time = start;
    ((Model *)c)->r[VR_Y] = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    reset_values((Model *)c);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Model *m = (Model *)c;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= N_REAL || vr[i] == VR_Y || vr[i] == VR_X) {
            logmsg(m, fmi2Error, "SetReal: value reference is not settable");
            return fmi2Error;
        }
        m->r[vr[i]] = value[i];
    }
    m->r[VR_X] = m->r[VR_U];
    return fmi2OK;
}


fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Model *m = (Model *)c;
    (void)noSetPrior;
    if (m->terminated) {
        logmsg(m, fmi2Error, "Sleeper: doStep after the FMU ended the simulation");
        return fmi2Error;
    }
    if (m->r[VR_TERMINATE_AT] >= 0.0 && t + 0.5 * h >= m->r[VR_TERMINATE_AT]) {
        char msg[96];
        snprintf(msg, sizeof msg, "Sleeper: the simulation ends at t = %g s (terminate_at)", t);
        logmsg(m, fmi2Discard, msg);
        m->terminated = 1;
        return fmi2Discard;
    }
    if (!m->slept && m->r[VR_SLEEP_AT] >= 0.0 && t + 0.5 * h >= m->r[VR_SLEEP_AT]) {
        m->slept = 1;
        sleep_through_signals(m->r[VR_SLEEP_FOR]);
    }
    m->time = t + h;
    m->r[VR_Y] = m->time;
    return fmi2OK;
}
