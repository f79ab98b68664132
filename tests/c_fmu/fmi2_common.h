/*
 * The FMI 2.0 co-simulation boilerplate the C test FMUs share (CfdSurrogate.c, TypedPorts.c):
 * logging, instantiation, and the functions they do not support. Include it after defining
 *
 *   MODEL_NAME, GUID                    strings
 *   Model                               a struct with `char *name`, `fmi2CallbackFunctions cb`,
 *                                       `fmi2Boolean logging` and `double time`
 *   static void reset_values(Model *)   the start values (called by fmi2Instantiate)
 *
 * Each FMU defines the rest: the experiment phases, the value accessors, DoStep. fmi2FreeInstance
 * frees the Model and its `name` unless the FMU defines OWN_FREE_INSTANCE (TypedPorts.c: its label).
 * An FMU that defines OWN_BOOLEAN_STATUS writes its own fmi2GetBooleanStatus (Sleeper.c: fmi2Terminated);
 * one that defines ONLY_REAL_VARIABLES (its Model then holds `double r[N_REAL]`, indexed by value
 * reference) gets fmi2GetReal and the Integer, Boolean and String accessors (no variables) here.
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
#ifndef OWN_FREE_INSTANCE /* a Model whose name is its only allocation beside itself */
void fmi2FreeInstance(fmi2Component c) {
    Model *m = (Model *)c;
    if (!m) return;
    free(m->name);
    free(m);
}
#endif
#ifndef OWN_BOOLEAN_STATUS
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)c; (void)s; (void)value; return fmi2Discard;
}
#endif
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c; (void)s; (void)value; return fmi2Discard;
}

#ifdef ONLY_REAL_VARIABLES
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Model *m = (Model *)c;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= N_REAL) { logmsg(m, fmi2Error, "GetReal: bad value reference"); return fmi2Error; }
        value[i] = m->r[vr[i]];
    }
    return fmi2OK;
}

static fmi2Status no_vars(fmi2Component c, size_t nvr, const char *what) {
    if (nvr == 0) return fmi2OK;
    logmsg((Model *)c, fmi2Error, what);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[]) {
    (void)vr; (void)v; return no_vars(c, nvr, "GetInteger: no Integer variables");
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[]) {
    (void)vr; (void)v; return no_vars(c, nvr, "GetBoolean: no Boolean variables");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[]) {
    (void)vr; (void)v; return no_vars(c, nvr, "GetString: no String variables");
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[]) {
    (void)vr; (void)v; return no_vars(c, nvr, "SetInteger: no Integer variables");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[]) {
    (void)vr; (void)v; return no_vars(c, nvr, "SetBoolean: no Boolean variables");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[]) {
    (void)vr; (void)v; return no_vars(c, nvr, "SetString: no String variables");
}
#endif

#endif
