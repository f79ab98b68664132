/*
 * The AeroLoad model (ec_aero_load_model): fmus/aero_load.py with what fmus/_source.py's
 * GridSourceSlave does for it. No inputs: after doStep(t, h) the outputs are the car
 * kinematics (v, z, a_z) and the loads (F_hx ... M_rm) at the step's end time (the grid
 * point t_start + (n + 1) h for a step of the grid, as ec_step_end_time gives it), after
 * initialization those at t_start. A function of time alone: the Python evaluates it a
 * block of grid points at a time, here each point is evaluated when stepped to (the same
 * arithmetic, so the same bits).
 *
 * Every rebuild (initialization, a retuned tunable parameter, a restored FMU state) builds
 * the profile and the loads from the parameters anew, reading the table files again, as
 * GridSourceSlave._rebuild does; the refusals are the Python's, with its messages.
 */
#include "aero_load_variables.h"
#include "ec_aero.h"
#include "ec_profile.h"
#include "ec_repr.h"
#include "ec_table.h"

#include <string.h>

/* components.profile.PROFILE_KINDS */
static const char *const profile_kinds[] = {"paper", "jerk_limited", "table", NULL};

typedef struct {
    int built;
    ec_profile profile;
    ec_coefficients coefficients;
    ec_aero aero;
} aero_data;

static const char *string_value(const ec_instance *inst, int vr)
{
    const char *s = inst->values[vr].s;
    return s != NULL ? s : "";
}

static double real_value(const ec_instance *inst, int vr)
{
    return inst->values[vr].r;
}

static void release(ec_instance *inst)
{
    aero_data *d = inst->data;
    ec_profile_free(&d->profile);
    ec_coefficients_free(&d->coefficients);
    d->built = 0;
}

/* StepError "profile must be one of ('paper', 'jerk_limited', 'table'), got <kind>" */
static ec_status bad_kind(ec_instance *inst, const char *kind)
{
    char text_buf[EC_MESSAGE_MAX];
    ec_text text = ec_text_start(text_buf, sizeof text_buf);
    size_t i;
    ec_text_add(&text, "profile must be one of (");
    for (i = 0; profile_kinds[i] != NULL; i++) {
        if (i > 0)
            ec_text_add(&text, ", ");
        ec_text_repr(&text, profile_kinds[i], strlen(profile_kinds[i]));
    }
    ec_text_add(&text, "), got ");
    ec_text_repr(&text, kind, strlen(kind));
    return ec_fail(inst, EC_ERROR, "StepError: %s", text_buf);
}

/* the profile of AeroLoad._build */
static ec_status build_profile(ec_instance *inst, ec_profile *profile)
{
    const char *kind = string_value(inst, EC_AERO_LOAD_profile);
    const char *file = string_value(inst, EC_AERO_LOAD_profile_file);
    char why[EC_MESSAGE_MAX];
    int status;
    if (strcmp(kind, "jerk_limited") == 0) {
        status = ec_profile_jerk_limited(profile, real_value(inst, EC_AERO_LOAD_v_max),
                                         real_value(inst, EC_AERO_LOAD_a_max), real_value(inst, EC_AERO_LOAD_j_max),
                                         real_value(inst, EC_AERO_LOAD_distance), 0.0, why, sizeof why);
    } else if (strcmp(kind, "table") == 0) {
        if (file[0] == '\0')
            return ec_fail(inst, EC_ERROR, "StepError: profile='table' needs profile_file");
        if (ec_check_table_file(file, "profile_file", why, sizeof why) != 0)
            return ec_fail(inst, EC_ERROR, "StepError: %s", why);
        status = ec_profile_from_csv(profile, file, 0.0, why, sizeof why);
    } else if (strcmp(kind, "paper") == 0) {
        status = ec_profile_paper(profile, 0.0, why, sizeof why);
    } else {
        return bad_kind(inst, kind);
    }
    return status == 0 ? EC_OK : ec_fail(inst, EC_ERROR, "ValueError: %s", why);
}

/* the coefficients and the load of AeroLoad._build */
static ec_status build_loads(ec_instance *inst, ec_coefficients *coefficients, ec_aero *aero)
{
    const char *file = string_value(inst, EC_AERO_LOAD_coefficient_file);
    char why[EC_MESSAGE_MAX];
    int status, i;
    if (file[0] != '\0') {
        if (ec_check_table_file(file, "coefficient_file", why, sizeof why) != 0)
            return ec_fail(inst, EC_ERROR, "StepError: %s", why);
        status = ec_coefficient_table_from_csv(coefficients, file, why, sizeof why);
    } else {
        double C[EC_AERO_N];
        for (i = 0; i < EC_AERO_N; i++)
            C[i] = real_value(inst, EC_AERO_LOAD_C_hx + i);
        status = ec_aero_coefficients(coefficients, C, why, sizeof why);
    }
    if (status == 0)
        status = ec_aero_init(aero, real_value(inst, EC_AERO_LOAD_rho), real_value(inst, EC_AERO_LOAD_area),
                              real_value(inst, EC_AERO_LOAD_ref_length), why, sizeof why);
    return status == 0 ? EC_OK : ec_fail(inst, EC_ERROR, "ValueError: %s", why);
}

/* GridSourceSlave._rebuild: the models from the parameters (the old ones kept on failure) */
static ec_status rebuild(ec_instance *inst)
{
    aero_data *d = inst->data, fresh;
    ec_status status;
    memset(&fresh, 0, sizeof fresh);
    status = build_profile(inst, &fresh.profile);
    if (status == EC_OK)
        status = build_loads(inst, &fresh.coefficients, &fresh.aero);
    if (status != EC_OK) {
        ec_profile_free(&fresh.profile);
        ec_coefficients_free(&fresh.coefficients);
        return status;
    }
    release(inst);
    *d = fresh;
    d->built = 1;
    return EC_OK;
}

/* GridSourceSlave._evaluate / AeroLoad._outputs_at: the outputs at time t [s] */
static ec_status evaluate(ec_instance *inst, double t)
{
    const aero_data *d = inst->data;
    double z, v, a, loads[EC_AERO_N];
    char why[EC_MESSAGE_MAX];
    int i;
    if (ec_profile_evaluate(&d->profile, t, &z, &v, &a, why, sizeof why) != 0
        || ec_aero_loads(&d->aero, &d->coefficients, t, v, loads, why, sizeof why) != 0)
        return ec_fail(inst, EC_ERROR, "ValueError: %s", why);
    inst->values[EC_AERO_LOAD_v].r = v;
    inst->values[EC_AERO_LOAD_z].r = z;
    inst->values[EC_AERO_LOAD_a_z].r = a;
    for (i = 0; i < EC_AERO_N; i++)
        inst->values[EC_AERO_LOAD_F_hx + i].r = loads[i];
    return EC_OK;
}

static ec_status initialize(ec_instance *inst)
{
    return ec_source_initialize(inst, rebuild, evaluate);
}

static ec_status step(ec_instance *inst, double t, double h)
{
    return ec_source_step(inst, t, h, evaluate);
}

/* tunable parameters change the function: the next step evaluates the new one */
static ec_status retune(ec_instance *inst)
{
    return rebuild(inst);
}

/* the outputs are a pure function of the parameters and t: no bytes of its own (no state_size,
   state_save), rebuilt */
static ec_status state_load(ec_instance *inst, const unsigned char *in, size_t size)
{
    (void)in;
    if (size != 0)
        return ec_fail(inst, EC_ERROR, "StepError: an AeroLoad FMU state has no model bytes, got %lu",
                       (unsigned long)size);
    return rebuild(inst);
}

const ec_model ec_aero_load_model = {
    "AeroLoad",
    EC_AERO_LOAD_N_VARIABLES,
    ec_aero_load_variables,
    sizeof(aero_data),
    initialize,
    step,
    retune,
    NULL, /* state_size: no model bytes */
    NULL, /* state_save */
    state_load,
    release,
};
