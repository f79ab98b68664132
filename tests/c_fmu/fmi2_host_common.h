/*
 * What both C test hosts share: loading an unpacked FMU (modelDescription attributes,
 * dlopen, symbols), the resource URI, and a logger that prints or counts messages.
 * Included once by fmi2_host.c and fmi2_fuzz.c (a header of definitions, not a library).
 */
#ifndef FMI2_HOST_COMMON_H
#define FMI2_HOST_COMMON_H
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_util.h"

#define MAX_VARS 256

typedef struct {
    void *lib;
    char dir[4096], id[256], guid[256], uri[16384];
    fmi2ValueReference in[MAX_VARS], out[MAX_VARS];
    size_t n_in, n_out;
    fmi2ValueReference fixed_real;        /* a fixed Real parameter (has_fixed_real) */
    int has_fixed_real;
    fmi2ValueReference int_param[MAX_VARS]; /* Integer parameters with a declared max */
    long int_max[MAX_VARS];
    size_t n_int_params;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2DoStepTYPE *do_step;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
    fmi2GetIntegerTYPE *get_integer;
    fmi2SetIntegerTYPE *set_integer;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetStringTYPE *get_string;
    fmi2SetStringTYPE *set_string;
    fmi2SetDebugLoggingTYPE *set_debug_logging;
    fmi2GetStatusTYPE *get_status;
    fmi2CancelStepTYPE *cancel_step;
} Fmu;

static pthread_mutex_t print_lock = PTHREAD_MUTEX_INITIALIZER;
static int n_errors_logged = 0;
static int n_long_messages = 0;     /* messages that do not fit a 1000-byte buffer (FMI4cpp's) */
static int log_quiet = 0;           /* count, do not print */
static char last_message[1000];
/* a host mutex the logger takes (hosts that serialize their logging) */
static pthread_mutex_t *logger_takes = NULL;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    char text[1000]; /* as FMI4cpp formats it */
    va_list args;
    va_start(args, message);
    int n = vsnprintf(text, sizeof text, message, args);
    va_end(args);
    (void)env; (void)category;
    if (logger_takes) pthread_mutex_lock(logger_takes);
    pthread_mutex_lock(&print_lock);
    if (status >= fmi2Error) ++n_errors_logged;
    if (n < 0 || (size_t)n >= sizeof text || strlen(message) >= sizeof text) ++n_long_messages;
    memcpy(last_message, text, sizeof text);
    if (!log_quiet) {
        printf("LOG %d %s: %s\n", (int)status, name ? name : "", text);
        fflush(stdout);
    }
    pthread_mutex_unlock(&print_lock);
    if (logger_takes) pthread_mutex_unlock(logger_takes);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

#define CHECK(call) do { fmi2Status s_ = (call); if (s_ > fmi2Warning) fail("%s -> %d", #call, (int)s_); } while (0)

/* file:///percent/encoded/path/resources (RFC 3986: unreserved and '/' stay) */
static void file_uri(const char *dir, char *out, size_t size) {
    const char *hex = "0123456789ABCDEF";
    const char *env = getenv("HOST_URI");
    size_t o = (size_t)snprintf(out, size, "%s", env && strcmp(env, "short") == 0 ? "file:" : "file://");
    char path[8192];
    snprintf(path, sizeof path, "%s/resources", dir);
    for (const unsigned char *p = (const unsigned char *)path; *p && o + 4 < size; ++p) {
        if ((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9') ||
            strchr("-._~/", *p)) {
            out[o++] = (char)*p;
        } else {
            out[o++] = '%'; out[o++] = hex[*p >> 4]; out[o++] = hex[*p & 15];
        }
    }
    out[o] = '\0';
}

static void *symbol(Fmu *f, const char *name) {
    void *s = dlsym(f->lib, name);
    if (!s) fail("%s: no symbol %s", f->id, name);
    return s;
}

static void load(Fmu *f, const char *dir) {
    memset(f, 0, sizeof *f);
    snprintf(f->dir, sizeof f->dir, "%s", dir);
    char path[8192];
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    char *xml = slurp(path);
    const char *root = strstr(xml, "<fmiModelDescription");
    if (!root || !attribute(root, root + strlen(root), "guid", f->guid, sizeof f->guid)) fail("no guid");
    const char *cs = strstr(xml, "<CoSimulation");
    if (!cs || !attribute(cs, cs + strlen(cs), "modelIdentifier", f->id, sizeof f->id)) fail("no id");
    for (const char *v = strstr(xml, "<ScalarVariable"); v; v = strstr(v + 1, "<ScalarVariable")) {
        const char *end = strstr(v, "</ScalarVariable>");
        char vr[32], causality[32] = "local";
        if (!end || !attribute(v, end, "valueReference", vr, sizeof vr)) continue;
        attribute(v, end, "causality", causality, sizeof causality);
        const char *type = strchr(v + 1, '<');
        char variability[32] = "", max[64] = "";
        attribute(v, end, "variability", variability, sizeof variability);
        if (strcmp(causality, "parameter") == 0 && strncmp(type, "<Integer", 8) == 0 &&
            attribute(type, end, "max", max, sizeof max) && f->n_int_params < MAX_VARS) {
            f->int_param[f->n_int_params] = (fmi2ValueReference)atol(vr);
            f->int_max[f->n_int_params++] = atol(max);
        }
        if (strcmp(causality, "parameter") == 0 && strcmp(variability, "fixed") == 0 &&
            strncmp(type, "<Real", 5) == 0 && !f->has_fixed_real) {
            f->fixed_real = (fmi2ValueReference)atol(vr);
            f->has_fixed_real = 1;
        }
        if (strncmp(type, "<Real", 5) != 0) continue;
        if (strcmp(causality, "input") == 0 && f->n_in < MAX_VARS) f->in[f->n_in++] = (fmi2ValueReference)atol(vr);
        if (strcmp(causality, "output") == 0 && f->n_out < MAX_VARS) f->out[f->n_out++] = (fmi2ValueReference)atol(vr);
    }
    free(xml);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, f->id);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) fail("dlopen %s: %s", path, dlerror());
    file_uri(dir, f->uri, sizeof f->uri);
    f->instantiate = (fmi2InstantiateTYPE *)symbol(f, "fmi2Instantiate");
    f->free_instance = (fmi2FreeInstanceTYPE *)symbol(f, "fmi2FreeInstance");
    f->setup = (fmi2SetupExperimentTYPE *)symbol(f, "fmi2SetupExperiment");
    f->enter_init = (fmi2EnterInitializationModeTYPE *)symbol(f, "fmi2EnterInitializationMode");
    f->exit_init = (fmi2ExitInitializationModeTYPE *)symbol(f, "fmi2ExitInitializationMode");
    f->terminate = (fmi2TerminateTYPE *)symbol(f, "fmi2Terminate");
    f->reset = (fmi2ResetTYPE *)symbol(f, "fmi2Reset");
    f->get_real = (fmi2GetRealTYPE *)symbol(f, "fmi2GetReal");
    f->set_real = (fmi2SetRealTYPE *)symbol(f, "fmi2SetReal");
    f->do_step = (fmi2DoStepTYPE *)symbol(f, "fmi2DoStep");
    f->get_state = (fmi2GetFMUstateTYPE *)symbol(f, "fmi2GetFMUstate");
    f->set_state = (fmi2SetFMUstateTYPE *)symbol(f, "fmi2SetFMUstate");
    f->free_state = (fmi2FreeFMUstateTYPE *)symbol(f, "fmi2FreeFMUstate");
    f->state_size = (fmi2SerializedFMUstateSizeTYPE *)symbol(f, "fmi2SerializedFMUstateSize");
    f->serialize = (fmi2SerializeFMUstateTYPE *)symbol(f, "fmi2SerializeFMUstate");
    f->deserialize = (fmi2DeSerializeFMUstateTYPE *)symbol(f, "fmi2DeSerializeFMUstate");
    f->get_integer = (fmi2GetIntegerTYPE *)symbol(f, "fmi2GetInteger");
    f->set_integer = (fmi2SetIntegerTYPE *)symbol(f, "fmi2SetInteger");
    f->get_boolean = (fmi2GetBooleanTYPE *)symbol(f, "fmi2GetBoolean");
    f->set_boolean = (fmi2SetBooleanTYPE *)symbol(f, "fmi2SetBoolean");
    f->get_string = (fmi2GetStringTYPE *)symbol(f, "fmi2GetString");
    f->set_string = (fmi2SetStringTYPE *)symbol(f, "fmi2SetString");
    f->set_debug_logging = (fmi2SetDebugLoggingTYPE *)symbol(f, "fmi2SetDebugLogging");
    f->get_status = (fmi2GetStatusTYPE *)symbol(f, "fmi2GetStatus");
    f->cancel_step = (fmi2CancelStepTYPE *)symbol(f, "fmi2CancelStep");
}

#endif
