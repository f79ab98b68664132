/*
 * A tiny model for testing the native FMI core (fmus/native/ec_core.c) without the physics:
 * tests/test_native_core.py builds it into an FMU with the interface of
 * tests/fmu_sources/native_probe.py (the same variables, so the Python and the native
 * build of it can be compared message for message).
 *
 *   y = gain * u + offset at the end of each step; t_end = the step's end time
 *   (ec_step_end_time); n = the number of steps taken (kept in the FMU state);
 *   mode must be "a" or "b"; fail_at >= 0 makes a step ending after it fail.
 */
#include <string.h>

#include "ec_model.h"

enum { GAIN, OFFSET, SUBSTEPS, MODE, FAIL_AT, U, Y, T_END, N, N_VARIABLES };

static const ec_variable variables[N_VARIABLES] = {
    {"gain", EC_REAL, EC_PARAMETER, 1, 2.0, NULL, 1, 0, 0.0, 0.0},
    {"offset", EC_REAL, EC_PARAMETER, 0, 0.5, NULL, 0, 0, 0.0, 0.0},
    {"substeps", EC_INTEGER, EC_PARAMETER, 0, 1.0, NULL, 1, 1, 1.0, 10.0},
    {"mode", EC_STRING, EC_PARAMETER, 0, 0.0, "a", 0, 0, 0.0, 0.0},
    {"fail_at", EC_REAL, EC_PARAMETER, 0, -1.0, NULL, 0, 0, 0.0, 0.0},
    {"u", EC_REAL, EC_INPUT, 0, 0.0, NULL, 0, 0, 0.0, 0.0},
    {"y", EC_REAL, EC_OUTPUT, 0, 0.0, NULL, 0, 0, 0.0, 0.0},
    {"t_end", EC_REAL, EC_OUTPUT, 0, 0.0, NULL, 0, 0, 0.0, 0.0},
    {"n", EC_REAL, EC_OUTPUT, 0, 0.0, NULL, 0, 0, 0.0, 0.0},
};

typedef struct {
    double steps;
} Data;

static void outputs(ec_instance *inst, double t) {
    ec_value *v = inst->values;
    v[Y].r = v[GAIN].r * v[U].r + v[OFFSET].r;
    v[T_END].r = t;
    v[N].r = ((Data *)inst->data)->steps;
}

static ec_status initialize(ec_instance *inst) {
    const char *mode = inst->values[MODE].s;
    if (strcmp(mode, "a") != 0 && strcmp(mode, "b") != 0)
        return ec_fail(inst, EC_ERROR, "StepError: mode must be one of ('a', 'b'), got '%s'", mode);
    outputs(inst, inst->t_start);
    return EC_OK;
}

static ec_status step(ec_instance *inst, double t, double h) {
    double end;
    if (ec_step_end_time(inst, t, h, &end) != EC_OK) return EC_ERROR;
    if (inst->values[FAIL_AT].r >= 0 && end > inst->values[FAIL_AT].r)
        return ec_fail(inst, EC_ERROR, "StepError: asked to fail after t=%g", inst->values[FAIL_AT].r);
    ((Data *)inst->data)->steps += 1.0;
    outputs(inst, end);
    return EC_OK;
}

static size_t state_size(const ec_instance *inst) { (void)inst; return sizeof(double); }
static void state_save(const ec_instance *inst, unsigned char *out) { memcpy(out, inst->data, sizeof(double)); }
static ec_status state_load(ec_instance *inst, const unsigned char *in, size_t size) {
    if (size != sizeof(double)) return ec_fail(inst, EC_ERROR, "StepError: model state of %u bytes", (unsigned)size);
    memcpy(inst->data, in, sizeof(double));
    return EC_OK;
}

const ec_model ec_test_model = {
    "NativeProbe", N_VARIABLES, variables, sizeof(Data), initialize, step, NULL, state_size, state_save, state_load,
    NULL,
};
