/*
 * elevator-cosim FMI 3.0 co-simulation wrapper: the binary of our FMI 3.0 Python FMUs.
 *
 * One core, compiled twice: this file includes the FMI 2.0 wrapper (elevcosim_fmi2.c)
 * as its core and adds the FMI 3.0 entry points as thin adapters over it, so both
 * binaries share one state machine, one FMU-state format, one bridge protocol, one
 * thread-state and logging discipline. The FMI 2.0 binary is compiled from
 * elevcosim_fmi2.c alone, unchanged. Here the FMI 2.0 functions are compiled without
 * their header's export attribute (-fvisibility=hidden keeps them internal: the FMI 3.0
 * binary exports only fmi3* symbols) and called directly.
 *
 * What the adapters add:
 *  - an fmi3Instance is an Fmu3 holding the core instance and the host's
 *    instanceEnvironment / logMessage callback; the core's FMI 2.0 logger is an adapter
 *    that formats the message (the core doubles '%' for an FMI 2.0 logger's format) and
 *    renames FMI 2.0 API names to their FMI 3.0 counterparts, so every message names the
 *    function the host called (fmi2GetReal -> fmi3GetFloat64, ...), still at most LOG_MAX
 *    bytes with its terminator, cut on a UTF-8 boundary;
 *  - fmi3EnterInitializationMode = fmi2SetupExperiment + fmi2EnterInitializationMode;
 *  - fmi3DoStep's outputs: eventHandlingNeeded, earlyReturn always false (no Event
 *    Mode, no early return), terminateSimulation true only after a discarded step,
 *    lastSuccessfulTime t + h after a successful step, else t;
 *  - fmi3Boolean (C bool) converted to and from the core's int booleans; nValues must
 *    equal nValueReferences (every variable is a scalar);
 *  - the FMI 3.0 state machine: the core's states map one to one (StepComplete is
 *    Step Mode); hasEventMode=false, so Event Mode is never entered and
 *    fmi3EnterStepMode / fmi3EnterEventMode are refused with a message; Configuration
 *    Mode, clocks, derivatives, the other variable types and the Model Exchange /
 *    Scheduled Execution functions return fmi3Error with a message.
 * The independent variable `time` (FMI 3.0 requires one) is served by the bridge
 * (fmus/_bridge.py, Instance3), which also keeps it in FMU states.
 */
#include "fmi2TypesPlatform.h"
#include "fmi2FunctionTypes.h"
/* skip fmi2Functions.h: its declarations would export the FMI 2.0 symbols */
#define fmi2Functions_h
#define fmi2Version "2.0"

#include "elevcosim_fmi2.c"

#include "fmi3Functions.h"

#define FMU3_TAG 0x45434633u /* "ECF3": tells our instances from foreign pointers */

typedef struct {
    unsigned tag;
    fmi2Component core;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
} Fmu3;

/* The core's FMI 2.0 logger: format (undoubling '%'), rename, hand to the FMI 3.0 callback. */
static void log_adapter(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Fmu3 *f = (Fmu3 *)environment;
    (void)name;
    if (f == NULL || f->log_message == NULL || message == NULL) return;
    char text[LOG_MAX], out[LOG_MAX];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    ec_fmi3_text(text, out); /* renamed and cut (fmus/native/ec_text.h) */
    f->log_message(f->environment, (fmi3Status)status, category, out);
}

/* Log through the host's callback without a core instance (instantiation failures). */
static void log3(fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message, const char *fmt, ...) {
    if (log_message == NULL) return;
    char text[LOG_MAX];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    log_message(environment, fmi3Error, "logStatusError", text);
}

static Fmu3 *fmu3(fmi3Instance instance) {
    Fmu3 *f = (Fmu3 *)instance;
    return f != NULL && f->tag == FMU3_TAG ? f : NULL;
}
#define CORE(instance) (fmu3(instance) ? fmu3(instance)->core : NULL)

/* fmi3Error with a message for a bad argument of an adapter (nothing is done). */
static fmi3Status refuse(fmi3Instance instance, const char *function, const char *what) {
    Component *c = (Component *)CORE(instance);
    if (c == NULL) return fmi3Error;
    component_logf(c, fmi2Error, "%s: %s: %s", c->name, function, what);
    flush_log(c);
    return fmi3Error;
}

/* ------------------------------------------------------------------ common functions */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return (fmi3Status)fmi2SetDebugLogging(CORE(instance), loggingOn ? fmi2True : fmi2False, nCategories,
                                           categories);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    /* no Event Mode (hasEventMode=false: eventModeUsed is ignored), no early return,
     * no intermediate variables: those arguments change nothing */
    (void)eventModeUsed; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    Fmu3 *f = calloc(1, sizeof *f);
    if (f == NULL) {
        log3(instanceEnvironment, logMessage, "%s: out of memory", instanceName ? instanceName : "");
        return NULL;
    }
    f->tag = FMU3_TAG;
    f->environment = instanceEnvironment;
    f->log_message = logMessage;
    fmi2CallbackFunctions callbacks;
    memset(&callbacks, 0, sizeof callbacks);
    callbacks.logger = log_adapter;
    callbacks.componentEnvironment = f;
    f->core = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, resourcePath, &callbacks,
                              visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    if (f->core == NULL) {
        free(f);
        return NULL;
    }
    return (fmi3Instance)f;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    log3(instanceEnvironment, logMessage, "%s: this FMU supports Co-Simulation only", instanceName ? instanceName : "");
    return NULL;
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
    log3(instanceEnvironment, logMessage, "%s: this FMU supports Co-Simulation only", instanceName ? instanceName : "");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Fmu3 *f = fmu3(instance);
    if (f == NULL) return;
    fmi2FreeInstance(f->core); /* its last messages still go through f */
    f->tag = 0;
    free(f);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    fmi2Component c = CORE(instance);
    fmi2Status status = fmi2SetupExperiment(c, toleranceDefined ? fmi2True : fmi2False, tolerance, startTime,
                                            stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (status > fmi2Warning) return (fmi3Status)status;
    fmi2Status entered = fmi2EnterInitializationMode(c);
    return (fmi3Status)(entered > status ? entered : status);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return (fmi3Status)fmi2ExitInitializationMode(CORE(instance));
}
fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)fmi2Terminate(CORE(instance)); }
fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)fmi2Reset(CORE(instance)); }

/* ------------------------------------------------------------------ no Event Mode */
static fmi3Status no_event_mode(fmi3Instance instance, const char *function) {
    Component *c = (Component *)CORE(instance);
    if (c == NULL) return fmi3Error;
    component_logf(c, fmi2Error, "%s: %s is not allowed in state %s (illegal call sequence): this FMU has no "
                   "Event Mode (hasEventMode=false); it is in Step Mode from fmi3ExitInitializationMode on",
                   c->name, function, state_name(c->state));
    flush_log(c);
    return fmi3Error;
}
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return no_event_mode(instance, "fmi3EnterEventMode"); }
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { return no_event_mode(instance, "fmi3EnterStepMode"); }

/* ------------------------------------------------------------------ values */
/* Every variable is a scalar: nValues must be nValueReferences. */
static int scalar_counts(fmi3Instance instance, const char *function, size_t nvr, size_t nValues) {
    if (nvr == nValues) return 1;
    char what[160];
    snprintf(what, sizeof what, "nValues=%zu but nValueReferences=%zu (this FMU has scalar variables only)",
             nValues, nvr);
    refuse(instance, function, what);
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    if (!scalar_counts(instance, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2GetReal(CORE(instance), vr, nvr, values);
}
fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    if (!scalar_counts(instance, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2SetReal(CORE(instance), vr, nvr, values);
}
/* fmi3Int32 is the core's fmi2Integer (int, 32 bits on every platform we build for) */
fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues) {
    if (!scalar_counts(instance, "fmi3GetInt32", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2GetInteger(CORE(instance), vr, nvr, (fmi2Integer *)values);
}
fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues) {
    if (!scalar_counts(instance, "fmi3SetInt32", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2SetInteger(CORE(instance), vr, nvr, (const fmi2Integer *)values);
}
fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3String values[],
                         size_t nValues) {
    if (!scalar_counts(instance, "fmi3GetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2GetString(CORE(instance), vr, nvr, values);
}
fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3String values[], size_t nValues) {
    if (!scalar_counts(instance, "fmi3SetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2SetString(CORE(instance), vr, nvr, values);
}

/* fmi3Boolean is a C bool, the core's fmi2Boolean an int: converted through a buffer */
fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues) {
    if (!scalar_counts(instance, "fmi3GetBoolean", nvr, nValues)) return fmi3Error;
    if (nvr == 0 || values == NULL) return (fmi3Status)fmi2GetBoolean(CORE(instance), vr, nvr, NULL);
    fmi2Boolean *buffer = calloc(nvr, sizeof *buffer);
    if (buffer == NULL) return refuse(instance, "fmi3GetBoolean", "out of memory");
    fmi2Status status = fmi2GetBoolean(CORE(instance), vr, nvr, buffer);
    if (status <= fmi2Warning)
        for (size_t i = 0; i < nvr; ++i) values[i] = buffer[i] != fmi2False;
    free(buffer);
    return (fmi3Status)status;
}
fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    if (!scalar_counts(instance, "fmi3SetBoolean", nvr, nValues)) return fmi3Error;
    if (nvr == 0 || values == NULL) return (fmi3Status)fmi2SetBoolean(CORE(instance), vr, nvr, NULL);
    fmi2Boolean *buffer = malloc(nvr * sizeof *buffer);
    if (buffer == NULL) return refuse(instance, "fmi3SetBoolean", "out of memory");
    for (size_t i = 0; i < nvr; ++i) buffer[i] = values[i] ? fmi2True : fmi2False;
    fmi2Status status = fmi2SetBoolean(CORE(instance), vr, nvr, buffer);
    free(buffer);
    return (fmi3Status)status;
}

/* the types no variable of these FMUs has */
static fmi3Status no_such_type(fmi3Instance instance, const char *function) {
    return refuse(instance, function, "this FMU has no variables of that type (only Float64, Int32, Boolean, String)");
}
/* ------------------------------------------------------------------ stepping */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    if (CORE(instance) == NULL) return fmi3Error;
    if (eventHandlingNeeded == NULL || terminateSimulation == NULL || earlyReturn == NULL ||
        lastSuccessfulTime == NULL)
        return refuse(instance, "fmi3DoStep", "NULL output argument (eventHandlingNeeded, terminateSimulation, "
                      "earlyReturn and lastSuccessfulTime are required)");
    fmi2Status status = fmi2DoStep(CORE(instance), currentCommunicationPoint, communicationStepSize,
                                   noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    *eventHandlingNeeded = fmi3False;
    *earlyReturn = fmi3False;
    *terminateSimulation = status == fmi2Discard ? fmi3True : fmi3False;
    *lastSuccessfulTime = status <= fmi2Warning ? currentCommunicationPoint + communicationStepSize
                                                : currentCommunicationPoint;
    return (fmi3Status)status;
}

/* ------------------------------------------------------------------ FMU states (the core's) */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)fmi2GetFMUstate(CORE(instance), FMUState);
}
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return (fmi3Status)fmi2SetFMUstate(CORE(instance), FMUState);
}
/* The C fmusim of the Reference FMUs (v0.0.39, FMISaveFMUStateToFile) passes the FMU state
 * itself, not its address: dereferenced as an fmi3FMUState*, it crashed the host. Our states
 * are malloc'd (16-byte aligned), so a real fmi3FMUState* never points at 4 bytes equal to
 * STATE_TAG (its low byte 0x54 is no aligned address): such a call is recognised and the
 * state freed, as the host meant (fmi3OK; only the NULLing of the host's pointer is not
 * possible). fmusim ends with exit code 1 on any warning, so none is logged. */
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Component *c = (Component *)CORE(instance);
    if (c != NULL && FMUState != NULL && ((StateBox *)FMUState)->tag == STATE_TAG) {
        fmi3FMUState state = (fmi3FMUState)FMUState;
        return (fmi3Status)fmi2FreeFMUstate(c, &state);
    }
    return (fmi3Status)fmi2FreeFMUstate(c, FMUState);
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    return (fmi3Status)fmi2SerializedFMUstateSize(CORE(instance), FMUState, size);
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    return (fmi3Status)fmi2SerializeFMUstate(CORE(instance), FMUState, (fmi2Byte *)serializedState, size);
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    return (fmi3Status)fmi2DeSerializeFMUstate(CORE(instance), (const fmi2Byte *)serializedState, size, FMUState);
}

/* ------------------------------------------------------------------ not supported */
static fmi3Status not_supported(fmi3Instance instance, const char *function) {
    fmi2Component c = CORE(instance);
    return c == NULL ? fmi3Error : (fmi3Status)unsupported(c, function);
}
#include "ec_fmi3_refusals.h" /* fmus/native/: the refusing entry points, shared */
