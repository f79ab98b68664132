/*
 * FMI 3.0 co-simulation entry points of a native FMU: thin adapters over the core
 * (ec_core.c), as fmus/wrapper/elevcosim_fmi3.c is over the Python FMUs' core, and with
 * the same rules, so a native FMI 3.0 FMU says and does what the Python one does:
 *  - the core's messages name FMI 2.0 functions; the logger adapter renames them to the
 *    function the host called (fmi2GetReal -> fmi3GetFloat64, ...), at most EC_LOG_MAX
 *    bytes with the terminator, cut on a UTF-8 boundary;
 *  - fmi3EnterInitializationMode = setupExperiment + enterInitializationMode;
 *  - fmi3DoStep: eventHandlingNeeded and earlyReturn false, terminateSimulation true only
 *    after a discarded step, lastSuccessfulTime t + h after a successful step, else t;
 *  - `time` (the independent variable, value reference = number of variables) is served by
 *    the core and kept in FMU states;
 *  - hasEventMode=false: Event Mode, Configuration Mode, clocks, derivatives, the other
 *    variable types and the Model Exchange / Scheduled Execution functions give fmi3Error
 *    with a message.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ec_core.h"
#include "ec_text.h"
#include "fmi3Functions.h"

#define FMU3_TAG 0x45434633u /* "ECF3": tells our instances from foreign pointers */

typedef struct {
    unsigned tag;
    ec_core *core;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
} Fmu3;

static void log3(void *environment, const char *instance, int status, const char *category, const char *message) {
    const Fmu3 *f = (const Fmu3 *)environment;
    (void)instance;
    if (f == NULL || f->log_message == NULL) return;
    char out[EC_LOG_MAX];
    ec_fmi3_text(message, out);
    f->log_message(f->environment, (fmi3Status)status, category, out);
}

static Fmu3 *fmu3(fmi3Instance instance) {
    Fmu3 *f = (Fmu3 *)instance;
    return f != NULL && f->tag == FMU3_TAG ? f : NULL;
}
#define CORE(instance) (fmu3(instance) ? fmu3(instance)->core : NULL)

/* ------------------------------------------------------------------ common functions */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return (fmi3Status)ec_set_debug_logging(CORE(instance), loggingOn, nCategories, categories);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    /* no Event Mode (hasEventMode=false), no early return, no intermediate variables */
    (void)visible; (void)eventModeUsed; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    Fmu3 *f = calloc(1, sizeof *f);
    Fmu3 host = {FMU3_TAG, NULL, instanceEnvironment, logMessage};
    if (f == NULL) {
        log3(&host, instanceName, fmi3Error, "logStatusError", "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    *f = host;
    f->core = ec_instantiate(3, instanceName, instantiationToken, resourcePath, 1, loggingOn, log3, f);
    if (f->core == NULL) {
        free(f);
        return NULL;
    }
    return (fmi3Instance)f;
}

static fmi3Instance co_simulation_only(fmi3String instanceName, fmi3InstanceEnvironment environment,
                                       fmi3LogMessageCallback logMessage) {
    Fmu3 host = {FMU3_TAG, NULL, environment, logMessage};
    char text[EC_LOG_MAX];
    snprintf(text, sizeof text, "%s: this FMU supports Co-Simulation only", instanceName ? instanceName : "");
    log3(&host, instanceName, fmi3Error, "logStatusError", text);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    return co_simulation_only(instanceName, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return co_simulation_only(instanceName, instanceEnvironment, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) {
    Fmu3 *f = fmu3(instance);
    if (f == NULL) return;
    ec_free_instance(f->core);
    f->tag = 0;
    free(f);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ec_core *c = CORE(instance);
    int status = ec_setup_experiment(c, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    if (status > fmi3Warning) return (fmi3Status)status;
    int entered = ec_enter_initialization_mode(c);
    return (fmi3Status)(entered > status ? entered : status);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return (fmi3Status)ec_exit_initialization_mode(CORE(instance));
}
fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)ec_terminate(CORE(instance)); }
fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)ec_reset(CORE(instance)); }

/* ------------------------------------------------------------------ no Event Mode */
static fmi3Status no_event_mode(fmi3Instance instance, const char *function) {
    ec_core *c = CORE(instance);
    if (c == NULL) return fmi3Error;
    return (fmi3Status)ec_error(c, "%s is not allowed in state %s (illegal call sequence): this FMU has no Event "
                                "Mode (hasEventMode=false); it is in Step Mode from fmi3ExitInitializationMode on",
                                function, ec_state_name(ec_machine_state(c)));
}
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return no_event_mode(instance, "fmi3EnterEventMode"); }
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { return no_event_mode(instance, "fmi3EnterStepMode"); }

/* ------------------------------------------------------------------ values */
typedef char vr_is_32_bits[sizeof(fmi3ValueReference) == sizeof(uint32_t) ? 1 : -1];

/* Every variable is a scalar: nValues must be nValueReferences. */
static int scalar_counts(fmi3Instance instance, const char *function, size_t nvr, size_t nValues) {
    if (nvr == nValues) return 1;
    char what[160];
    snprintf(what, sizeof what, "nValues=%lu but nValueReferences=%lu (this FMU has scalar variables only)",
             (unsigned long)nValues, (unsigned long)nvr);
    ec_refuse(CORE(instance), function, what);
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    if (!scalar_counts(instance, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    return (fmi3Status)ec_get_real(CORE(instance), vr, nvr, values);
}
fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    if (!scalar_counts(instance, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    return (fmi3Status)ec_set_real(CORE(instance), vr, nvr, values);
}
fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues) {
    if (!scalar_counts(instance, "fmi3GetInt32", nvr, nValues)) return fmi3Error;
    return (fmi3Status)ec_get_integer(CORE(instance), vr, nvr, values);
}
fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues) {
    if (!scalar_counts(instance, "fmi3SetInt32", nvr, nValues)) return fmi3Error;
    return (fmi3Status)ec_set_integer(CORE(instance), vr, nvr, values);
}
fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3String values[],
                         size_t nValues) {
    if (!scalar_counts(instance, "fmi3GetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)ec_get_string(CORE(instance), vr, nvr, values);
}
fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3String values[], size_t nValues) {
    if (!scalar_counts(instance, "fmi3SetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)ec_set_string(CORE(instance), vr, nvr, values);
}

/* fmi3Boolean is a C bool, the core's booleans int: converted through a buffer */
fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues) {
    if (!scalar_counts(instance, "fmi3GetBoolean", nvr, nValues)) return fmi3Error;
    if (nvr == 0 || values == NULL) return (fmi3Status)ec_get_boolean(CORE(instance), vr, nvr, NULL);
    int *buffer = calloc(nvr, sizeof *buffer);
    if (buffer == NULL) return (fmi3Status)ec_refuse(CORE(instance), "fmi3GetBoolean", "out of memory");
    int status = ec_get_boolean(CORE(instance), vr, nvr, buffer);
    if (status <= fmi3Warning)
        for (size_t i = 0; i < nvr; ++i) values[i] = buffer[i] != 0;
    free(buffer);
    return (fmi3Status)status;
}
fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    if (!scalar_counts(instance, "fmi3SetBoolean", nvr, nValues)) return fmi3Error;
    if (nvr == 0 || values == NULL) return (fmi3Status)ec_set_boolean(CORE(instance), vr, nvr, NULL);
    int *buffer = malloc(nvr * sizeof *buffer);
    if (buffer == NULL) return (fmi3Status)ec_refuse(CORE(instance), "fmi3SetBoolean", "out of memory");
    for (size_t i = 0; i < nvr; ++i) buffer[i] = values[i] ? 1 : 0;
    int status = ec_set_boolean(CORE(instance), vr, nvr, buffer);
    free(buffer);
    return (fmi3Status)status;
}

/* the types no variable of these FMUs has */
static fmi3Status no_such_type(fmi3Instance instance, const char *function) {
    return (fmi3Status)ec_refuse(CORE(instance), function,
                                 "this FMU has no variables of that type (only Float64, Int32, Boolean, String)");
}
/* ------------------------------------------------------------------ stepping */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ec_core *c = CORE(instance);
    if (c == NULL) return fmi3Error;
    if (eventHandlingNeeded == NULL || terminateSimulation == NULL || earlyReturn == NULL ||
        lastSuccessfulTime == NULL)
        return (fmi3Status)ec_refuse(c, "fmi3DoStep", "NULL output argument (eventHandlingNeeded, "
                                     "terminateSimulation, earlyReturn and lastSuccessfulTime are required)");
    int status = ec_do_step(c, currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *earlyReturn = fmi3False;
    *terminateSimulation = status == fmi3Discard ? fmi3True : fmi3False;
    *lastSuccessfulTime = status <= fmi3Warning ? currentCommunicationPoint + communicationStepSize
                                                : currentCommunicationPoint;
    return (fmi3Status)status;
}

/* ------------------------------------------------------------------ FMU states (the core's) */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)ec_get_state(CORE(instance), (ec_state **)FMUState);
}
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return (fmi3Status)ec_set_state(CORE(instance), (ec_state *)FMUState);
}
/* The C fmusim of the Reference FMUs (v0.0.39, FMISaveFMUStateToFile) passes the FMU state
 * itself, not its address; our states are malloc'd (aligned), so a real fmi3FMUState* never
 * points at the 4 bytes of our tag: such a call frees the state, as the host meant (no
 * warning: fmusim ends with exit code 1 on any). */
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ec_core *c = CORE(instance);
    if (c != NULL && ec_is_state(FMUState)) {
        ec_state *state = (ec_state *)FMUState;
        return (fmi3Status)ec_free_state(c, &state);
    }
    return (fmi3Status)ec_free_state(c, (ec_state **)FMUState);
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    return (fmi3Status)ec_state_size(CORE(instance), (ec_state *)FMUState, size);
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    return (fmi3Status)ec_serialize_state(CORE(instance), (ec_state *)FMUState, serializedState, size);
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    return (fmi3Status)ec_deserialize_state(CORE(instance), serializedState, size, (ec_state **)FMUState);
}

/* ------------------------------------------------------------------ not supported */
static fmi3Status not_supported(fmi3Instance instance, const char *function) {
    return (fmi3Status)ec_unsupported(CORE(instance), function);
}
#include "ec_fmi3_refusals.h"
