/*
 * The interface between the FMI core (ec_core.c, with the FMI 2.0 and 3.0 entry points in
 * ec_fmi2.c / ec_fmi3.c) and the model of one FMU (aero_load.c, rail_excitation.c,
 * elevator_dynamics.c). It mirrors fmus/_runtime.py's AdapterSlave: the core owns the
 * variable values, the state machine, the time grid, declared bounds, the FMU state
 * format and logging; a model implements the AdapterSlave hooks (_initialize, _step,
 * _retune, _get/_set_internal_state) and nothing about FMI.
 *
 * Variables are indexed by value reference: the Python FMUs number them 0, 1, ... in
 * variable_specs() order, and the generated <fmu>_variables.h (fmus/native_variables.py,
 * from those specs) gives the table and one enum constant per name, so the native
 * interface equals the Python one by construction.
 */
#ifndef EC_MODEL_H
#define EC_MODEL_H

#include <stddef.h>
#include <stdint.h>

typedef enum { EC_OK = 0, EC_WARNING = 1, EC_DISCARD = 2, EC_ERROR = 3 } ec_status;
typedef enum { EC_REAL = 0, EC_INTEGER = 1, EC_STRING = 2 } ec_type;
typedef enum { EC_PARAMETER = 0, EC_INPUT = 1, EC_OUTPUT = 2 } ec_causality;

/* one variable as declared by its VarSpec (fmus/_runtime.py) */
typedef struct {
    const char *name;
    ec_type type;
    ec_causality causality;
    int tunable;              /* parameters: variability tunable */
    double start;             /* Real and Integer parameters and inputs */
    const char *start_string; /* String parameters */
    int has_min, has_max;     /* declared range (inclusive) */
    double min, max;
} ec_variable;

/* a variable's current value; strings are owned by the core (copied on set) */
typedef union {
    double r;
    int32_t i;
    const char *s;
} ec_value;

/* longest message a hook writes (the core cuts what it hands a host to 1000 bytes) */
#define EC_MESSAGE_MAX 1024

struct ec_model;

/* what a model sees of its instance (the core's own fields live beside it) */
typedef struct ec_instance {
    const struct ec_model *model;
    ec_value *values;       /* [model->n_variables], by value reference */
    double t_start;         /* setupExperiment / enterInitializationMode start time [s] */
    double step_size;       /* the reference communication step once fixed [s], else 0 */
    const char *resources;  /* the unzipped FMU's resources folder (a path), or NULL */
    void *data;             /* the model's own state: model->data_size bytes, zeroed at instantiation */
    char message[EC_MESSAGE_MAX]; /* a hook returning EC_ERROR/EC_DISCARD writes why here */
} ec_instance;

/* the hooks of one FMU, as AdapterSlave's (every hook may be NULL but step) */
typedef struct ec_model {
    const char *name;                 /* FMU_NAME = modelIdentifier */
    size_t n_variables;
    const ec_variable *variables;     /* [n_variables], by value reference */
    size_t data_size;
    /* _initialize: build from the parameters, outputs at t_start (exitInitializationMode,
       and in Initialization Mode when an output is read after a change). The core calls
       release and zeroes inst->data before every call, so each starts from scratch. */
    ec_status (*initialize)(ec_instance *inst);
    /* _step: advance from t by h, outputs at the end (the core has checked the state
       machine, finite arguments and that h > 0) */
    ec_status (*step)(ec_instance *inst, double t, double h);
    /* _retune: tunable parameters were set since the last step */
    ec_status (*retune)(ec_instance *inst);
    /* _get_internal_state / _set_internal_state: bytes the model alone reads back
       (the core adds the values, its own fields, a format version and a CRC) */
    size_t (*state_size)(const ec_instance *inst);
    void (*state_save)(const ec_instance *inst, unsigned char *out);
    ec_status (*state_load)(ec_instance *inst, const unsigned char *in, size_t size);
    /* free what the model allocated in inst->data (instance freed or reset) */
    void (*release)(ec_instance *inst);
} ec_model;

/* services of the core to the hooks (ec_core.c) ------------------------------------ */

/* relative tolerance of a step size against the reference step (fmus._runtime.STEP_RTOL) */
#define EC_STEP_RTOL 1e-6

/* AdapterSlave.step_end_time: the end of the step t -> t + h; the first call fixes the
   reference step inst->step_size; a step of that size from a grid point t_start + n h ends at
   t_start + (n + 1) h exactly (time is never accumulated), any other at t + h */
ec_status ec_step_end_time(ec_instance *inst, double t, double h, double *end);
/* AdapterSlave.step_index: n of the communication point t = t_start + n h (strict: EC_ERROR
   with AdapterSlave's message when h <= 0 or t is off the grid) */
ec_status ec_step_index(ec_instance *inst, double t, double h, int64_t *n);
/* AdapterSlave.on_grid */
int ec_on_grid(const ec_instance *inst, double t, int64_t n, double h);

/* GridSourceSlave (fmus/_source.py), the source FMUs' hooks: outputs that are a function of time
   (evaluate(inst, t) writes them). ec_source_initialize: build(inst), then the outputs at t_start;
   ec_source_step: the outputs at the step's end (ec_step_end_time) */
typedef ec_status (*ec_source_hook)(ec_instance *inst);
typedef ec_status (*ec_source_evaluate)(ec_instance *inst, double t);
ec_status ec_source_initialize(ec_instance *inst, ec_source_hook build, ec_source_evaluate evaluate);
ec_status ec_source_step(ec_instance *inst, double t, double h, ec_source_evaluate evaluate);

/* for the hooks: write inst->message (printf-style, cut to EC_MESSAGE_MAX) and return status.
   The message is what the Python FMU's exception reads as f"{type(exc).__name__}: {exc}",
   e.g. ec_fail(inst, EC_ERROR, "StepError: profile='table' needs profile_file"): the core
   prefixes it as AdapterSlave does ("<instance>: initialization failed: ...",
   "<instance>: doStep(t=0.001, h=0.001) failed: ..."), so both FMUs log the same line. */
ec_status ec_fail(ec_instance *inst, ec_status status, const char *format, ...);

#endif
