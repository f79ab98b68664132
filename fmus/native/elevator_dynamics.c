/*
 * The ElevatorDynamics FMU's model (fmus/elevator_dynamics.py): aero loads + rail excitation ->
 * car vibration, over the 17-DOF dynamics of ec_dynamics.c.
 *
 * Timing contract (as the Python FMU's): inputs set before exitInitializationMode are those at
 * t_start (the consistent initial acceleration follows from them); inputs set before doStep(t, h)
 * are those at t + h, and the outputs after it the state at t + h. The Newmark step is
 * h / substeps, fixed by the first doStep (until then the model is built for 1 ms / substeps and
 * rebuilt from the initial inputs if the step differs); another h, or a communication point that
 * is not the FMU's time, is refused with the Python's messages. With substeps > 1 the inputs are
 * interpolated linearly between the previous and the new communication point.
 *
 * Messages are the Python exceptions' "<Type>: <text>" (the core prefixes "initialization
 * failed: " or "doStep(t=.., h=..) failed: ", as AdapterSlave does).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ec_dynamics.h"
#include "ec_model.h"
#include "ec_repr.h"
#include "elevator_dynamics_variables.h"

#define V(name) EC_ELEVATOR_DYNAMICS_##name
#define N_U EC_N_INPUT
#define N_PARAMETERS (V(matrices) + 1)

/* _DEFAULT_STEP: the provisional communication step until the first doStep fixes it */
static const double DEFAULT_STEP = 1e-3;
/* fmus._runtime.STEP_RTOL */
static const double STEP_RTOL = EC_STEP_RTOL;

typedef struct {
    ec_dynamics dyn;
    double key[1 + N_PARAMETERS]; /* dt and every parameter the model was built from (_model_key) */
    int n_sub;                    /* substeps, fixed at initialization */
    int64_t n_comm;               /* communication steps since the start */
    double t_expected, t_tolerance;
    double u_init[N_U], u_prev[N_U];
} model_data;

/* what an FMU state holds beyond the core's values (_get_internal_state) */
typedef struct {
    double dt;
    double u_init[N_U], u_prev[N_U];
    ec_dynamics_state s;
    ec_tracker_state tracker;
} saved_state;

static const char *const INPUT_NAMES[N_U] = {"F_hx", "F_hy", "M_pm", "M_ym", "M_rm", "e_1", "e_2", "e_3", "e_4",
                                             "e_5", "e_6", "e_7", "e_8", "e_9", "e_10", "e_11", "e_12"};

static model_data *data_of(const ec_instance *inst) { return (model_data *)inst->data; }

static double real(const ec_instance *inst, int vr) { return inst->values[vr].r; }
static int integer(const ec_instance *inst, int vr) { return inst->values[vr].i; }

/* _inputs(): the 17 inputs in AERO_NAMES + EXCITATION_NAMES order (StepError if not finite) */
static ec_status inputs(ec_instance *inst, double *u)
{
    double sum = 0.0;
    for (int i = 0; i < N_U; i++) {
        u[i] = real(inst, V(F_hx) + i);
        sum += u[i];
    }
    if (isfinite(sum))
        return EC_OK;
    char bad[EC_MESSAGE_MAX] = "";
    size_t at = 0;
    for (int i = 0; i < N_U; i++)
        if (!isfinite(u[i]) && at < sizeof bad)
            at += (size_t)snprintf(bad + at, sizeof bad - at, "%s%s", at ? ", " : "", INPUT_NAMES[i]);
    return ec_fail(inst, EC_ERROR, "StepError: inputs must be finite: %s", at ? bad : "their sum overflows");
}

/* ElevatorParams.__post_init__ on the structural parameters, in field order */
static ec_status check_params(ec_instance *inst, ec_params *p)
{
    double *field = (double *)p;
    char text[40];
    for (int i = 0; i < EC_N_PARAMS; i++) {
        const char *name = ec_elevator_dynamics_variables[i].name;
        double value = field[i] = real(inst, i);
        ec_repr_float(value, text, sizeof text);
        if (value != value)
            return ec_fail(inst, EC_ERROR, "ValueError: ElevatorParams.%s must be a real number, got %s", name, text);
        if (i == V(nu_r)) {
            if (!(value >= 0.0 && value < 0.5))
                return ec_fail(inst, EC_ERROR, "ValueError: ElevatorParams.nu_r must be in [0, 0.5), got %s", text);
        } else if (value <= 0.0) {
            return ec_fail(inst, EC_ERROR, "ValueError: ElevatorParams.%s must be > 0, got %s", name, text);
        }
    }
    return EC_OK;
}

/* ModelVariant.from_codes (a bad code is a StepError with the ValueError's text) */
static ec_status variant_of(ec_instance *inst, ec_variant *variant)
{
    static const int vrs[2] = {V(excitation_signs), V(matrices)};
    for (int k = 0; k < 2; k++) {
        int code = integer(inst, vrs[k]);
        if (code < 0 || code > 1)
            return ec_fail(inst, EC_ERROR, "StepError: %s must be 0..1, got %d", ec_elevator_dynamics_variables[vrs[k]].name,
                           code);
    }
    variant->excitation_signs = integer(inst, V(excitation_signs));
    variant->matrices = integer(inst, V(matrices));
    return EC_OK;
}

/* _model_key(dt) */
static void model_key(const ec_instance *inst, double dt, double *key)
{
    key[0] = dt;
    for (int i = 0; i < N_PARAMETERS; i++)
        key[1 + i] = ec_elevator_dynamics_variables[i].type == EC_REAL ? real(inst, i) : integer(inst, i);
}

/* _make_model(dt) */
static ec_status make_model(ec_instance *inst, double dt)
{
    model_data *d = data_of(inst);
    ec_params params;
    ec_variant variant;
    if (check_params(inst, &params) != EC_OK || variant_of(inst, &variant) != EC_OK)
        return EC_ERROR;
    if (ec_dynamics_init(&d->dyn, &params, dt, integer(inst, V(stiffness_mode)), real(inst, V(beta)),
                         real(inst, V(gamma)), variant, inst->message, sizeof inst->message) != EC_DYN_OK)
        return EC_ERROR;
    model_key(inst, dt, d->key);
    return EC_OK;
}

/* _publish(): the outputs are the model's current ones; the next communication point */
static void publish(ec_instance *inst)
{
    model_data *d = data_of(inst);
    double out[EC_N_OUTPUTS];
    ec_dynamics_outputs(&d->dyn, out);
    for (int i = 0; i < EC_N_OUTPUTS; i++)
        inst->values[V(a_cx) + i].r = out[i];
    double h = inst->step_size;
    d->t_expected = h != 0.0 ? inst->t_start + (double)d->n_comm * h : inst->t_start;
    double scale = h > fabs(d->t_expected) ? h : fabs(d->t_expected);
    d->t_tolerance = 1e-9 * scale;
}

static ec_status advance(ec_instance *inst, const double *u)
{
    model_data *d = data_of(inst);
    if (ec_dynamics_advance(&d->dyn, u, inst->message, sizeof inst->message) != EC_DYN_OK)
        return EC_ERROR;
    return EC_OK;
}

/* _start(dt): (re)build the model with step dt and initialize it from the initial inputs */
static ec_status start(ec_instance *inst, double dt)
{
    model_data *d = data_of(inst);
    if (make_model(inst, dt) != EC_OK)
        return EC_ERROR;
    if (ec_dynamics_initialize(&d->dyn, d->u_init, d->u_init + EC_N_AERO, inst->t_start, inst->message,
                               sizeof inst->message) != EC_DYN_OK)
        return EC_ERROR;
    d->n_comm = 0;
    publish(inst);
    return EC_OK;
}

static ec_status initialize(ec_instance *inst)
{
    model_data *d = data_of(inst);
    d->n_sub = integer(inst, V(substeps));
    if (d->n_sub < 1)
        return ec_fail(inst, EC_ERROR, "StepError: substeps must be >= 1, got %d", d->n_sub);
    if (inputs(inst, d->u_init) != EC_OK)
        return EC_ERROR;
    memcpy(d->u_prev, d->u_init, sizeof d->u_prev);
    /* dt is unknown until the first doStep; the initial state does not depend on it */
    return start(inst, DEFAULT_STEP / d->n_sub);
}

/* _fix_step_size(h) */
static ec_status fix_step_size(ec_instance *inst, double h)
{
    model_data *d = data_of(inst);
    if (inst->step_size == 0.0) {
        inst->step_size = h;
        double dt = h / d->n_sub;
        if (dt != d->dyn.coeffs.dt)
            return start(inst, dt);
    } else if (fabs(h - inst->step_size) > STEP_RTOL * inst->step_size) {
        char from[40], to[40];
        ec_repr_float(inst->step_size, from, sizeof from);
        ec_repr_float(h, to, sizeof to);
        return ec_fail(inst, EC_ERROR, "StepError: communication step size changed from %s to %s; the Newmark step "
                       "is fixed at the first doStep (canHandleVariableCommunicationStepSize=false)", from, to);
    }
    return EC_OK;
}

/* _checked_step(t, h): *nothing = 1 for a sliver of a step at the FMU's own time */
static ec_status checked_step(ec_instance *inst, double t, double h, int *nothing)
{
    model_data *d = data_of(inst);
    char tt[40], tf[40];
    *nothing = 0;
    if (inst->step_size != 0.0 && h <= STEP_RTOL * inst->step_size) {
        double allowed = d->t_tolerance > STEP_RTOL * inst->step_size ? d->t_tolerance : STEP_RTOL * inst->step_size;
        if (fabs(t - d->t_expected) > allowed) {
            ec_repr_float(t, tt, sizeof tt);
            ec_repr_float(d->t_expected, tf, sizeof tf);
            return ec_fail(inst, EC_ERROR, "StepError: doStep at t=%s but the FMU is at t=%s; restore a saved FMU "
                           "state to go back", tt, tf);
        }
        *nothing = 1;
        return EC_OK;
    }
    if (fix_step_size(inst, h) != EC_OK)
        return EC_ERROR;
    int64_t n;
    if (ec_step_index(inst, t, inst->step_size, &n) != EC_OK)
        return EC_ERROR;
    const int64_t substeps = d->n_sub, done = d->dyn.s.n;
    if (done % substeps != 0 || n != done / substeps) { /* n * substeps != done, without overflow */
        ec_repr_float(t, tt, sizeof tt);
        ec_repr_float(inst->t_start + (double)done * d->dyn.coeffs.dt, tf, sizeof tf);
        return ec_fail(inst, EC_ERROR, "StepError: doStep at t=%s but the FMU is at t=%s (communication point %lld); "
                       "restore a saved FMU state to go back", tt, tf, (long long)(done / substeps));
    }
    double u_new[N_U], u[N_U];
    if (inputs(inst, u_new) != EC_OK)
        return EC_ERROR;
    for (int64_t k = 1; k < substeps; k++) {
        double w = (double)k / (double)substeps;
        for (int i = 0; i < N_U; i++)
            u[i] = d->u_prev[i] + (u_new[i] - d->u_prev[i]) * w;
        if (advance(inst, u) != EC_OK)
            return EC_ERROR;
    }
    if (advance(inst, u_new) != EC_OK) /* the last substep: the new inputs exactly */
        return EC_ERROR;
    memcpy(d->u_prev, u_new, sizeof u_new);
    d->n_comm = n;
    return EC_OK;
}

static ec_status step(ec_instance *inst, double t, double h)
{
    model_data *d = data_of(inst);
    if (h == inst->step_size && d->n_sub == 1 && fabs(t - d->t_expected) <= d->t_tolerance) {
        /* the next grid point with the fixed step and one substep: what checked_step checks */
        double u[N_U];
        if (inputs(inst, u) != EC_OK || advance(inst, u) != EC_OK)
            return EC_ERROR;
    } else {
        int nothing;
        if (checked_step(inst, t, h, &nothing) != EC_OK)
            return EC_ERROR;
        if (nothing)
            return EC_OK;
    }
    d->n_comm += 1;
    publish(inst);
    return EC_OK;
}

/* FMU state --------------------------------------------------------------------------- */

static size_t state_size(const ec_instance *inst)
{
    (void)inst;
    return sizeof(saved_state);
}

static void state_save(const ec_instance *inst, unsigned char *out)
{
    const model_data *d = data_of(inst);
    saved_state s;
    memset(&s, 0, sizeof s); /* padding too: equal states give equal bytes */
    s.dt = d->dyn.coeffs.dt;
    memcpy(s.u_init, d->u_init, sizeof s.u_init);
    memcpy(s.u_prev, d->u_prev, sizeof s.u_prev);
    s.s = d->dyn.s;
    s.tracker = d->dyn.tracker.s;
    memcpy(out, &s, sizeof s);
}

/* a state's fields must be ones a run can reach (the CRC guards the bytes, not their meaning) */
static int plausible(const saved_state *s, int mode)
{
    const ec_dynamics_state *x = &s->s;
    return s->dt > 0.0 && isfinite(s->dt) && x->n >= 0 && x->started == 1 && (x->has_c == 0 || x->has_c == 1)
           && (x->has_k == 0 || x->has_k == 1) && (x->has_aero_last == 0 || x->has_aero_last == 1)
           && (x->has_tracker == 0 || x->has_tracker == 1) && x->sweeps >= 0 && x->sweeps <= EC_MAX_SWEEPS
           && (x->has_tracker == 0 || mode == EC_MODE_QUASI_STATIC) && (x->has_c || x->sweeps == 0)
           && (x->has_k || x->has_tracker || mode == EC_MODE_NONLINEAR);
}

static ec_status state_load(ec_instance *inst, const unsigned char *in, size_t size)
{
    model_data *d = data_of(inst);
    saved_state s;
    if (size != sizeof s)
        return ec_fail(inst, EC_ERROR, "StepError: an ElevatorDynamics model state has %lu bytes, got %lu",
                       (unsigned long)sizeof s, (unsigned long)size);
    memcpy(&s, in, sizeof s);
    if (!plausible(&s, integer(inst, V(stiffness_mode))))
        return ec_fail(inst, EC_ERROR, "StepError: the FMU state's ElevatorDynamics model state is not one a run "
                       "reaches");
    memcpy(d->u_init, s.u_init, sizeof d->u_init);
    double key[1 + N_PARAMETERS];
    model_key(inst, s.dt, key);
    if (!d->dyn.s.started || memcmp(key, d->key, sizeof key) != 0) {
        /* rollback masters restore every step: rebuild only for another configuration */
        if (make_model(inst, s.dt) != EC_OK
            || ec_dynamics_initialize(&d->dyn, d->u_init, d->u_init + EC_N_AERO, inst->t_start, inst->message,
                                      sizeof inst->message) != EC_DYN_OK)
            return EC_ERROR;
    }
    d->dyn.s = s.s;
    d->dyn.tracker.s = s.tracker;
    memcpy(d->u_prev, s.u_prev, sizeof d->u_prev);
    d->n_sub = integer(inst, V(substeps)); /* a fixed parameter, restored with the values */
    if (d->n_sub < 1)
        return ec_fail(inst, EC_ERROR, "StepError: substeps must be >= 1, got %d", d->n_sub);
    d->n_comm = d->dyn.s.n / d->n_sub;
    publish(inst);
    return EC_OK;
}

const ec_model ec_elevator_dynamics_model = {
    "ElevatorDynamics",
    EC_ELEVATOR_DYNAMICS_N_VARIABLES,
    ec_elevator_dynamics_variables,
    sizeof(model_data),
    initialize,
    step,
    NULL, /* no tunable parameters */
    state_size,
    state_save,
    state_load,
    NULL, /* nothing allocated */
};
