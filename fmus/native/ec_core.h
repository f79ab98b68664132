/*
 * The FMI core of the native FMUs: one instance type, one state machine, one FMU-state
 * format and one logging discipline for the FMI 2.0 (ec_fmi2.c) and FMI 3.0 (ec_fmi3.c)
 * entry points, as fmus/wrapper/elevcosim_fmi2.c is for the Python FMUs. The entry
 * points are thin: they convert types and call these functions, which take the FMI 2.0
 * function name for their messages (ec_fmi3.c renames them as the Python FMI 3.0
 * wrapper does, so both builds say what the Python FMUs say).
 *
 * Semantics follow fmus/_runtime.py AdapterSlave (phases, dirty/retuned, initialization
 * probes when an output is read in Initialization Mode, check_parameters, check_value,
 * the failure that makes the instance refuse to step) and fmus/_bridge.py (messages
 * "<instance>: <function> failed: <Type>: <text>", the typed FMU-state format with CRC-32).
 *
 * The model is chosen at compile time: EC_MODEL names its `const ec_model` (with
 * EC_MODEL_IDENTIFIER and EC_GUID), either as -D flags or, without them, from the
 * generated ec_config.h that the builder writes beside the sources (sources/ compile
 * with no flags).
 */
#ifndef EC_CORE_H
#define EC_CORE_H

#include <stddef.h>
#include <stdint.h>

#include "ec_model.h"

/* the FMI 2.0 co-simulation states, bits (a function's allowed states are a mask); also the
   codes an FMU state records (as the Python wrapper's) */
enum {
    EC_S_INSTANTIATED = 1, EC_S_INIT = 2, EC_S_STEP_COMPLETE = 4, EC_S_STEP_FAILED = 8, EC_S_TERMINATED = 16,
    EC_S_ERROR = 32, EC_S_FATAL = 64
};
#define EC_S_ALIVE (EC_S_INSTANTIATED | EC_S_INIT | EC_S_STEP_COMPLETE | EC_S_STEP_FAILED | EC_S_TERMINATED | EC_S_ERROR)
#define EC_S_READABLE (EC_S_INIT | EC_S_STEP_COMPLETE | EC_S_STEP_FAILED | EC_S_TERMINATED | EC_S_ERROR)
#define EC_S_WRITABLE (EC_S_INSTANTIATED | EC_S_INIT | EC_S_STEP_COMPLETE)

/* the host's logger as the core calls it: `message` is plain text (no format), status 0..4 */
typedef void (*ec_log_function)(void *environment, const char *instance, int status, const char *category,
                                const char *message);

typedef struct ec_core ec_core;

/* an FMU state: the serialized bytes and the FMI state it was taken in */
typedef struct ec_state ec_state;

/* life cycle ------------------------------------------------------------------------ */
/* NULL after logging why; fmi_version 2 or 3 (3: the independent variable `time` has the
   value reference n_variables) */
ec_core *ec_instantiate(int fmi_version, const char *name, const char *guid, const char *resource_location,
                        int cosimulation, int logging_on, ec_log_function log, void *environment);
void ec_free_instance(ec_core *c);
int ec_set_debug_logging(ec_core *c, int logging_on, size_t n_categories, const char *const categories[]);
int ec_setup_experiment(ec_core *c, int tolerance_defined, double tolerance, double start, int stop_defined,
                        double stop);
int ec_enter_initialization_mode(ec_core *c);
int ec_exit_initialization_mode(ec_core *c);
int ec_terminate(ec_core *c);
int ec_reset(ec_core *c);
int ec_do_step(ec_core *c, double t, double h);

/* values (FMI 2.0 names in the messages: fmi2GetReal ...) ----------------------------- */
int ec_get_real(ec_core *c, const uint32_t vr[], size_t n, double value[]);
int ec_set_real(ec_core *c, const uint32_t vr[], size_t n, const double value[]);
int ec_get_integer(ec_core *c, const uint32_t vr[], size_t n, int32_t value[]);
int ec_set_integer(ec_core *c, const uint32_t vr[], size_t n, const int32_t value[]);
int ec_get_boolean(ec_core *c, const uint32_t vr[], size_t n, int value[]);
int ec_set_boolean(ec_core *c, const uint32_t vr[], size_t n, const int value[]);
int ec_get_string(ec_core *c, const uint32_t vr[], size_t n, const char *value[]);
int ec_set_string(ec_core *c, const uint32_t vr[], size_t n, const char *const value[]);

/* FMU states -------------------------------------------------------------------------- */
int ec_get_state(ec_core *c, ec_state **state);
int ec_set_state(ec_core *c, ec_state *state);
int ec_free_state(ec_core *c, ec_state **state);
int ec_state_size(ec_core *c, ec_state *state, size_t *size);
int ec_serialize_state(ec_core *c, ec_state *state, unsigned char bytes[], size_t size);
int ec_deserialize_state(ec_core *c, const unsigned char bytes[], size_t size, ec_state **state);
/* whether `pointer` is a live state of ours (fmusim passes the state where its address belongs) */
int ec_is_state(const void *pointer);

/* the rest ---------------------------------------------------------------------------- */
/* fmi2Error with "<instance>: <function> is not supported by this FMU" */
int ec_unsupported(ec_core *c, const char *function);
/* fmi2Error with "<instance>: <function> is not allowed in state <state> (illegal call sequence)" */
int ec_illegal(ec_core *c, const char *function);
/* fmi2GetStatus & co: fmi2Discard (doStep is synchronous) where FMI allows the call */
int ec_get_status(ec_core *c, const char *function);
/* fmi2Error with "<instance>: <formatted text>" */
int ec_error(ec_core *c, const char *format, ...);
/* fmi2Error with "<instance>: <function>: <what>" (a bad argument of an entry point) */
int ec_refuse(ec_core *c, const char *function, const char *what);
/* the FMI state (EC_S_*) and its name */
int ec_machine_state(const ec_core *c);
const char *ec_state_name(int state);
/* fmi3: the independent variable (start time, then t + h after each successful step) */
double ec_time(const ec_core *c);

#endif
