/*
 * FMI 2.0 co-simulation entry points of a native FMU: thin adapters over the core
 * (ec_core.c), which owns the state machine, the values, the FMU states and the messages.
 * What is FMI 2.0's own here: the logger (its message is a format: every '%' doubled, at
 * most EC_LOG_MAX bytes with the terminator, cut on a UTF-8 boundary), fmi2Component =
 * the core instance, fmi2FMUstate = the core's state.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "ec_core.h"
#include "ec_text.h"
#include "fmi2Functions.h"

typedef struct {
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
} Logger2;

/* the core's logger: `environment` is the instance's copy of the host's logger */
static void log_fmi2(void *environment, const char *instance, int status, const char *category, const char *message) {
    const Logger2 *l = (const Logger2 *)environment;
    if (l == NULL || l->logger == NULL) return;
    char text[EC_LOG_MAX];
    ec_log_text(message, 1, text);
    l->logger(l->environment, instance, (fmi2Status)status, category, text);
}

typedef struct {
    Logger2 logger; /* first: the core's environment pointer is this block */
    ec_core *core;
} Fmu2;

#define CORE(c) ((c) ? ((Fmu2 *)(c))->core : NULL)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)visible;
    Fmu2 *f = calloc(1, sizeof *f);
    Logger2 host = {functions ? functions->logger : NULL, functions ? functions->componentEnvironment : NULL};
    if (f == NULL) {
        log_fmi2(&host, instanceName ? instanceName : "", 3, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    f->logger = host;
    f->core = ec_instantiate(2, instanceName, fmuGUID, fmuResourceLocation, fmuType == fmi2CoSimulation,
                             loggingOn != fmi2False, log_fmi2, &f->logger);
    if (f->core == NULL) {
        free(f);
        return NULL;
    }
    return (fmi2Component)f;
}

void fmi2FreeInstance(fmi2Component c) {
    if (c == NULL) return;
    ec_free_instance(CORE(c));
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    return (fmi2Status)ec_set_debug_logging(CORE(c), loggingOn != fmi2False, nCategories, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    return (fmi2Status)ec_setup_experiment(CORE(c), toleranceDefined != fmi2False, tolerance, startTime,
                                           stopTimeDefined != fmi2False, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return (fmi2Status)ec_enter_initialization_mode(CORE(c)); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return (fmi2Status)ec_exit_initialization_mode(CORE(c)); }
fmi2Status fmi2Terminate(fmi2Component c) { return (fmi2Status)ec_terminate(CORE(c)); }
fmi2Status fmi2Reset(fmi2Component c) { return (fmi2Status)ec_reset(CORE(c)); }

/* fmi2ValueReference is unsigned int, the core's uint32_t: the same type on every platform we build for */
typedef char vr_is_32_bits[sizeof(fmi2ValueReference) == sizeof(uint32_t) ? 1 : -1];
typedef char integer_is_32_bits[sizeof(fmi2Integer) == sizeof(int32_t) ? 1 : -1];
#define VR(vr) ((const uint32_t *)(vr))

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return (fmi2Status)ec_get_real(CORE(c), VR(vr), nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return (fmi2Status)ec_get_integer(CORE(c), VR(vr), nvr, (int32_t *)value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return (fmi2Status)ec_get_boolean(CORE(c), VR(vr), nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return (fmi2Status)ec_get_string(CORE(c), VR(vr), nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return (fmi2Status)ec_set_real(CORE(c), VR(vr), nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return (fmi2Status)ec_set_integer(CORE(c), VR(vr), nvr, (const int32_t *)value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return (fmi2Status)ec_set_boolean(CORE(c), VR(vr), nvr, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return (fmi2Status)ec_set_string(CORE(c), VR(vr), nvr, value);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    return (fmi2Status)ec_do_step(CORE(c), currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    return (fmi2Status)ec_get_state(CORE(c), (ec_state **)state);
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    return (fmi2Status)ec_set_state(CORE(c), (ec_state *)state);
}
/* fmusim v0.0.39 (FMISaveFMUStateToFile, FMIRestoreFMUStateFromFile) passes the FMU state itself,
 * not its address, as ec_fmi3.c explains: such a call frees the state, as the host meant. */
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    if (CORE(c) != NULL && ec_is_state(state)) {
        ec_state *own = (ec_state *)state;
        return (fmi2Status)ec_free_state(CORE(c), &own);
    }
    return (fmi2Status)ec_free_state(CORE(c), (ec_state **)state);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    return (fmi2Status)ec_state_size(CORE(c), (ec_state *)state, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    return (fmi2Status)ec_serialize_state(CORE(c), (ec_state *)state, (unsigned char *)bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    return (fmi2Status)ec_deserialize_state(CORE(c), (const unsigned char *)bytes, size, (ec_state **)state);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return (fmi2Status)ec_unsupported(CORE(c), "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)ec_unsupported(CORE(c), "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)ec_unsupported(CORE(c), "fmi2GetRealOutputDerivatives");
}
/* doStep never returns fmi2Pending: there is no step in progress to cancel */
fmi2Status fmi2CancelStep(fmi2Component c) { return (fmi2Status)ec_illegal(CORE(c), "fmi2CancelStep"); }

#define STATUS_QUERY(function, type)                                                   \
    fmi2Status function(fmi2Component c, const fmi2StatusKind s, type *value) {          \
        (void)s; (void)value;                                                            \
        return (fmi2Status)ec_get_status(CORE(c), #function);                            \
    }
STATUS_QUERY(fmi2GetStatus, fmi2Status)
STATUS_QUERY(fmi2GetRealStatus, fmi2Real)
STATUS_QUERY(fmi2GetIntegerStatus, fmi2Integer)
STATUS_QUERY(fmi2GetBooleanStatus, fmi2Boolean)
STATUS_QUERY(fmi2GetStringStatus, fmi2String)
