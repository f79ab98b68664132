/*
 * The FMI 2.0 co-simulation boilerplate the C test FMUs share (CfdSurrogate.c, TypedPorts.c):
 * logging, instantiation, and the functions they do not support. Include it after defining
 *
 *   MODEL_NAME, GUID                    strings
 *   Model                               a struct with `char *name`, `fmi2CallbackFunctions cb`,
 *                                       `fmi2Boolean logging` and `double time`
 *   static void reset_values(Model *)   the start values (called by fmi2Instantiate)
 *
 * Each FMU defines the rest: FreeInstance, the experiment phases, the value accessors, DoStep.
 */
#ifndef ELEVCOSIM_FMI2_COMMON_H
#define ELEVCOSIM_FMI2_COMMON_H

#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logmsg(Model *m, fmi2Status status, const char *msg) {
    if (m->cb.logger && (m->logging || status >= fmi2Warning))
        m->cb.logger(m->cb.componentEnvironment, m->name, status, status >= fmi2Warning ? "error" : "info", "%s", msg);
}

static fmi2Status unsupported(fmi2Component c, const char *what) {
    logmsg((Model *)c, fmi2Error, what);
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    ((Model *)c)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)resourceLocation; (void)visible;
    if (!functions) return NULL;
#ifndef FMU_TYPE_OK /* me_common.h: model exchange too */
#define FMU_TYPE_OK(type) ((type) == fmi2CoSimulation)
#endif
    if (!FMU_TYPE_OK(fmuType) || !fmuGUID || strcmp(fmuGUID, GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "error",
                              MODEL_NAME ": wrong FMU type or GUID");
        return NULL;
    }
    Model *m = (Model *)calloc(1, sizeof(Model));
    if (!m) return NULL;
    const char *name = instanceName ? instanceName : MODEL_NAME;
    m->name = (char *)malloc(strlen(name) + 1);
    if (!m->name) { free(m); return NULL; }
    strcpy(m->name, name);
    m->cb = *functions;
    m->logging = loggingOn;
    reset_values(m);
    return m;
}

/* ---------------------------------------------------------------- state (not supported) */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "GetFMUstate unsupported"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "SetFMUstate unsupported"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "FreeFMUstate unsupported"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; return unsupported(c, "SerializedFMUstateSize unsupported");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; return unsupported(c, "SerializeFMUstate unsupported");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)s; (void)b; (void)n; return unsupported(c, "DeSerializeFMUstate unsupported");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "GetDirectionalDerivative unsupported");
}

/* ---------------------------------------------------------------- co-simulation extras */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "SetRealInputDerivatives unsupported");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "GetRealOutputDerivatives unsupported");
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c; (void)s; *value = fmi2OK; return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Model *m = (Model *)c;
    if (s == fmi2LastSuccessfulTime) { *value = m->time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c; (void)s; (void)value; return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)c; (void)s; (void)value; return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c; (void)s; (void)value; return fmi2Discard;
}

#endif
