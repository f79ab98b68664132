/*
 * Fmi3Ports: an FMI 3.0 Co-Simulation FMU in plain C, a feedthrough with state over the FMI 3.0
 * types a host moves (Float64, Float32, Int32, UInt8, UInt16, Int64, Boolean) and two Float64
 * arrays of three elements. Variables (value reference: name, type, causality):
 *
 *   0 time Float64 independent      1 u Float64 input           2 y Float64 output = x + gain u
 *   3 x Float64 local (state, x += h u per step)                 4 gain Float64 tunable parameter (2)
 *   5 k Int32 input                 6 n Int32 output = k + count 7 count Int32 output (steps taken)
 *   8 b Boolean input               9 q Boolean output = b xor (count odd)
 *  10 w Float64 input [3] (1 2 3)  11 z Float64 output [3], z[j] = j w[j] + x (j = 1..3)
 *  12 m UInt8 input                13 m2 UInt16 output = 2 m + count
 *  14 f Float32 output = (float) y 15 big Int64 parameter (5)   16 big_out Int64 output = big + count
 *  17 terminate_at Float64 parameter (-1): fmi3DoStep sets terminateSimulation once time >= it (>= 0)
 *  18 tol Float64 output: the tolerance fmi3EnterInitializationMode received (-1 if none)
 *
 * Outputs are recomputed whenever an input is set, after initialization and after each step.
 * FMU state get/set/free is supported (serialization is not). Every other FMI 3.0 function
 * exists (FMPy loads them all) and returns fmi3Error. The FMI 3.0 headers are FMPy's copy
 * (tests/c_fmu/build.py), not part of this repository.
 */
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define INSTANTIATION_TOKEN "{3c1f5a2e-9b7d-4e61-8f0a-2d6c4b9e3f03}"

#pragma GCC diagnostic ignored "-Wunused-parameter" /* the unsupported functions ignore theirs */

enum { T_FLOAT64, T_FLOAT32, T_INT32, T_UINT8, T_UINT16, T_INT64, T_BOOLEAN };

/* the values of one instance; an FMU state is a copy */
typedef struct {
    double f[14];  /* time u y x gain w[3] z[3] f terminate_at tol */
    long long i[7]; /* k n count m m2 big big_out */
    bool b[2];     /* b q */
} Values;

enum { F_TIME, F_U, F_Y, F_X, F_GAIN, F_W, F_Z = F_W + 3, F_F = F_Z + 3, F_TERMINATE_AT, F_TOL };
enum { I_K, I_N, I_COUNT, I_M, I_M2, I_BIG, I_BIG_OUT };
enum { B_B, B_Q };

typedef struct {
    int type;
    int offset; /* into the storage of the type: f (Float64, Float32), i (integers) or b */
    int size;
    int settable;
} Var;

static const Var VARS[] = {
    {T_FLOAT64, F_TIME, 1, 0}, {T_FLOAT64, F_U, 1, 1}, {T_FLOAT64, F_Y, 1, 0}, {T_FLOAT64, F_X, 1, 0},
    {T_FLOAT64, F_GAIN, 1, 1}, {T_INT32, I_K, 1, 1}, {T_INT32, I_N, 1, 0}, {T_INT32, I_COUNT, 1, 0},
    {T_BOOLEAN, B_B, 1, 1}, {T_BOOLEAN, B_Q, 1, 0}, {T_FLOAT64, F_W, 3, 1}, {T_FLOAT64, F_Z, 3, 0},
    {T_UINT8, I_M, 1, 1}, {T_UINT16, I_M2, 1, 0}, {T_FLOAT32, F_F, 1, 0}, {T_INT64, I_BIG, 1, 1},
    {T_INT64, I_BIG_OUT, 1, 0}, {T_FLOAT64, F_TERMINATE_AT, 1, 1}, {T_FLOAT64, F_TOL, 1, 0},
};
#define N_VARS (sizeof(VARS) / sizeof(VARS[0]))

typedef struct {
    Values v;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    bool logging;
} Model;

static void starts(Values *v) {
    memset(v, 0, sizeof *v);
    v->f[F_GAIN] = 2.0;
    for (int j = 0; j < 3; ++j) v->f[F_W + j] = j + 1.0;
    v->f[F_TERMINATE_AT] = -1.0;
    v->f[F_TOL] = -1.0;
    v->i[I_BIG] = 5;
}

static void update(Values *v) {
    long long count = v->i[I_COUNT];
    v->f[F_Y] = v->f[F_X] + v->f[F_GAIN] * v->f[F_U];
    for (int j = 0; j < 3; ++j) v->f[F_Z + j] = (j + 1) * v->f[F_W + j] + v->f[F_X];
    v->f[F_F] = (double)(float)v->f[F_Y];
    v->i[I_N] = v->i[I_K] + count;
    v->i[I_M2] = 2 * v->i[I_M] + count;
    v->i[I_BIG_OUT] = v->i[I_BIG] + count;
    v->b[B_Q] = v->b[B_B] != (count % 2 == 1);
}

static fmi3Status fail(Model *m, const char *message) {
    if (m->log) m->log(m->env, fmi3Error, "logStatusError", message);
    return fmi3Error;
}

/* the variable of reference vr if it has type t (and may be set, when setting) */
static const Var *find(Model *m, fmi3ValueReference vr, int t, int setting) {
    char text[96];
    if (vr >= N_VARS || VARS[vr].type != t) {
        snprintf(text, sizeof text, "value reference %u is not a variable of this type", (unsigned)vr);
        fail(m, text);
        return NULL;
    }
    if (setting && !VARS[vr].settable) {
        snprintf(text, sizeof text, "variable %u cannot be set", (unsigned)vr);
        fail(m, text);
        return NULL;
    }
    return &VARS[vr];
}

/* fmi3Get<T> / fmi3Set<T> of a type kept in storage S (f, i or b) */
#define ACCESS(T, TYPE, S)                                                                               \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                \
                          fmi3##T values[], size_t nValues) {                                            \
        Model *m = instance;                                                                             \
        size_t k = 0;                                                                                    \
        for (size_t r = 0; r < nvr; ++r) {                                                               \
            const Var *var = find(m, vr[r], TYPE, 0);                                                    \
            if (var == NULL) return fmi3Error;                                                           \
            if (k + (size_t)var->size > nValues) return fail(m, "nValues too small");                     \
            for (int j = 0; j < var->size; ++j) values[k++] = (fmi3##T)m->v.S[var->offset + j];           \
        }                                                                                                \
        return k == nValues ? fmi3OK : fail(m, "nValues does not match the variables");                  \
    }                                                                                                    \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                \
                          const fmi3##T values[], size_t nValues) {                                      \
        Model *m = instance;                                                                             \
        size_t k = 0;                                                                                    \
        for (size_t r = 0; r < nvr; ++r) {                                                               \
            const Var *var = find(m, vr[r], TYPE, 1);                                                    \
            if (var == NULL) return fmi3Error;                                                           \
            if (k + (size_t)var->size > nValues) return fail(m, "nValues too small");                     \
            for (int j = 0; j < var->size; ++j) m->v.S[var->offset + j] = values[k++];                    \
        }                                                                                                \
        update(&m->v);                                                                                   \
        return k == nValues ? fmi3OK : fail(m, "nValues does not match the variables");                  \
    }

ACCESS(Float64, T_FLOAT64, f)
ACCESS(Float32, T_FLOAT32, f)
ACCESS(Int32, T_INT32, i)
ACCESS(UInt8, T_UINT8, i)
ACCESS(UInt16, T_UINT16, i)
ACCESS(Int64, T_INT64, i)
ACCESS(Boolean, T_BOOLEAN, b)

/* types this FMU has no variables of */
#define NO_ACCESS(T)                                                                                     \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                \
                          fmi3##T values[], size_t nValues) {                                            \
        return fail(instance, "no variables of this type");                                              \
    }                                                                                                    \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                \
                          const fmi3##T values[], size_t nValues) {                                      \
        return fail(instance, "no variables of this type");                                              \
    }

NO_ACCESS(Int8)
NO_ACCESS(Int16)
NO_ACCESS(UInt32)
NO_ACCESS(UInt64)
NO_ACCESS(String)

/* ------------------------------------------------------------------------------ life cycle */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ((Model *)instance)->logging = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    if (instantiationToken == NULL || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "wrong instantiationToken");
        return NULL;
    }
    Model *m = calloc(1, sizeof *m);
    if (m == NULL) return NULL;
    m->env = instanceEnvironment;
    m->log = logMessage;
    m->logging = loggingOn;
    starts(&m->v);
    update(&m->v);
    return m;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Model *m = instance;
    if (m == NULL) return;
    free(m);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Model *m = instance;
    m->v.f[F_TOL] = toleranceDefined ? tolerance : -1.0;
    m->v.f[F_TIME] = startTime;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    update(&((Model *)instance)->v);
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) { return fmi3OK; }

fmi3Status fmi3Reset(fmi3Instance instance) {
    Model *m = instance;
    starts(&m->v);
    update(&m->v);
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    Model *m = instance;
    Values *v = &m->v;
    double t = v->f[F_TIME], tol = 1e-9 * (t > 1.0 ? t : (t < -1.0 ? -t : 1.0));
    if (currentCommunicationPoint > t + tol || currentCommunicationPoint < t - tol)
        return fail(m, "currentCommunicationPoint is not the time of the last step's end");
    v->f[F_X] += communicationStepSize * v->f[F_U];
    v->i[I_COUNT] += 1;
    v->f[F_TIME] = currentCommunicationPoint + communicationStepSize;
    update(v);
    *eventHandlingNeeded = false;
    *earlyReturn = false;
    *terminateSimulation = v->f[F_TERMINATE_AT] >= 0.0 && v->f[F_TIME] >= v->f[F_TERMINATE_AT];
    *lastSuccessfulTime = v->f[F_TIME];
    return fmi3OK;
}

/* ------------------------------------------------------------------------------ FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Values *copy = *FMUState != NULL ? *FMUState : malloc(sizeof *copy);
    if (copy == NULL) return fail(instance, "out of memory");
    *copy = ((Model *)instance)->v;
    *FMUState = copy;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    if (FMUState == NULL) return fail(instance, "no FMU state");
    ((Model *)instance)->v = *(Values *)FMUState;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

/* ------------------------------------------------------------------------------ not supported */

#define UNSUPPORTED return fail(instance, "not supported by Fmi3Ports")

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    return NULL;
}
fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    return NULL;
}
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { UNSUPPORTED; }
#include "fmi3_unsupported.h"
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) { UNSUPPORTED; }
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { UNSUPPORTED; }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) { UNSUPPORTED; }
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { UNSUPPORTED; }
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) { UNSUPPORTED; }
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) { UNSUPPORTED; }
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) { UNSUPPORTED; }
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) { UNSUPPORTED; }
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) { UNSUPPORTED; }
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) { UNSUPPORTED; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) { UNSUPPORTED; }
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { UNSUPPORTED; }
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) { UNSUPPORTED; }
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) { UNSUPPORTED; }
