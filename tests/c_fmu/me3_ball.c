/*
 * Me3Ball: MEBall (a bouncing ball: state events, state reinitialisation) as an FMI 3.0 Model
 * Exchange FMU in plain C, so the FMI 3.0 path of the master's integration (cosim.me) is tested
 * where the Reference FMUs are not built. Float64 variables (value reference: name):
 *
 *   0 time   1 h (state, output, event indicator)   2 der(h)   3 v (state, output)   4 der(v)
 *   5 g (-9.81)   6 e (0.7, tunable)   7 v_min (0.1)   8 h0 (1, the start height)
 *
 * der(h) = v, der(v) = g; at h = 0 falling, v = -e v; below v_min the ball rests (v = g = 0).
 * Every other FMI 3.0 function exists (FMPy loads them all) and returns fmi3Error.
 */
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define INSTANTIATION_TOKEN "{6a3b1c9d-2e4f-4a70-9b1e-me3ba11b0004}"
#define N_F 9

#pragma GCC diagnostic ignored "-Wunused-parameter" /* the unsupported functions ignore theirs */

enum { TIME, H, DER_H, V, DER_V, G, E, V_MIN, H0 };

typedef struct {
    double f[N_F];
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    bool initializing;
} Model;

static void derivatives(Model *m) {
    m->f[DER_H] = m->f[V];
    m->f[DER_V] = m->f[G];
}

static void starts(Model *m) {
    memset(m->f, 0, sizeof m->f);
    m->f[H] = m->f[H0] = 1.0;
    m->f[G] = -9.81;
    m->f[E] = 0.7;
    m->f[V_MIN] = 0.1;
    derivatives(m);
}

static fmi3Status fail(Model *m, const char *message) {
    if (m->log) m->log(m->env, fmi3Error, "logStatusError", message);
    return fmi3Error;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    Model *m = instance;
    if (nvr != nValues) return fail(m, "nValues does not match the variables");
    if (m->initializing) m->f[H] = m->f[H0];
    derivatives(m);
    for (size_t k = 0; k < nvr; ++k) {
        if (vr[k] >= N_F) return fail(m, "value reference out of range");
        values[k] = m->f[vr[k]];
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    Model *m = instance;
    if (nvr != nValues) return fail(m, "nValues does not match the variables");
    for (size_t k = 0; k < nvr; ++k) {
        if (vr[k] >= N_F || vr[k] == TIME) return fail(m, "variable cannot be set");
        m->f[vr[k]] = values[k];
    }
    return fmi3OK;
}

#define NO_ACCESS(T)                                                                                     \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                \
                          fmi3##T values[], size_t nValues) {                                            \
        return fail(instance, "no variables of this type");                                              \
    }                                                                                                    \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                \
                          const fmi3##T values[], size_t nValues) {                                      \
        return fail(instance, "no variables of this type");                                              \
    }

NO_ACCESS(Float32)
NO_ACCESS(Int8)
NO_ACCESS(UInt8)
NO_ACCESS(Int16)
NO_ACCESS(UInt16)
NO_ACCESS(Int32)
NO_ACCESS(UInt32)
NO_ACCESS(Int64)
NO_ACCESS(UInt64)
NO_ACCESS(Boolean)
NO_ACCESS(String)

/* ------------------------------------------------------------------------------ life cycle */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    if (instantiationToken == NULL || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "wrong instantiationToken");
        return NULL;
    }
    Model *m = calloc(1, sizeof *m);
    if (m == NULL) return NULL;
    m->env = instanceEnvironment;
    m->log = logMessage;
    starts(m);
    return m;
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Model *m = instance;
    m->f[TIME] = startTime;
    m->initializing = true;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Model *m = instance;
    m->f[H] = m->f[H0];
    m->f[V] = 0.0;
    m->initializing = false;
    derivatives(m);
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) { return fmi3OK; }

fmi3Status fmi3Reset(fmi3Instance instance) {
    starts(instance);
    return fmi3OK;
}

/* ------------------------------------------------------------------------------ model exchange */

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return fmi3OK; }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    Model *m = instance;
    bool bounce = m->f[H] <= 0.0 && m->f[V] < 0.0;
    if (bounce) {
        m->f[H] = 0.0;
        m->f[V] = -m->f[E] * m->f[V];
        if (m->f[V] < m->f[V_MIN]) m->f[V] = m->f[G] = 0.0;
    }
    *discreteStatesNeedUpdate = false;
    *terminateSimulation = false;
    *nominalsOfContinuousStatesChanged = false;
    *valuesOfContinuousStatesChanged = bounce;
    *nextEventTimeDefined = false;
    *nextEventTime = 0.0;
    derivatives(m);
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { return fmi3OK; }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    *enterEventMode = false;
    *terminateSimulation = false;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ((Model *)instance)->f[TIME] = time;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    Model *m = instance;
    if (nx != 2) return fail(m, "two states");
    m->f[H] = x[0];
    m->f[V] = x[1];
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx) {
    Model *m = instance;
    if (nx != 2) return fail(m, "two states");
    derivatives(m);
    dx[0] = m->f[DER_H];
    dx[1] = m->f[DER_V];
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t nz) {
    Model *m = instance;
    if (nz != 1) return fail(m, "one event indicator");
    z[0] = m->f[H];
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    Model *m = instance;
    if (nx != 2) return fail(m, "two states");
    x[0] = m->f[H];
    x[1] = m->f[V];
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    for (size_t k = 0; k < nx; ++k) nominals[k] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    *n = 1;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    *n = 2;
    return fmi3OK;
}

/* ------------------------------------------------------------------------------ not supported */

#define UNSUPPORTED return fail(instance, "not supported by Me3Ball")

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) { return NULL; }
fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) { return NULL; }
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) { UNSUPPORTED; }
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) { UNSUPPORTED; }
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) { UNSUPPORTED; }
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) { UNSUPPORTED; }
#include "fmi3_unsupported.h"
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { UNSUPPORTED; }
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) { UNSUPPORTED; }
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) { UNSUPPORTED; }
