/*
 * The RailExcitation model (fmus/rail_excitation.py over fmus/_source.py GridSourceSlave):
 * guide-rail irregularity e_1 ... e_12 of the 12 rollers from components/rail.py (ec_rail.c).
 * The outputs after doStep(t, h) are the excitation at the step's end (ec_step_end_time), for
 * the car position z set before the step (position mode, position-based measured tables).
 * They are a pure function of the parameters and (t, z): the FMU state holds no model bytes,
 * a restored state rebuilds the model (as _set_internal_state does) and continues bit for bit.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "ec_model.h"
#include "ec_rail.h"
#include "ec_repr.h"
#include "ec_table.h"
#include "rail_excitation_variables.h"

enum { MODE_TIME = 0, MODE_POSITION = 1, MODE_MEASURED = 2 };

typedef struct {
    int built;
    int mode;
    double sample_interval, sample_spacing, shoe_spacing, top_offset;
    ec_filtered_noise noise; /* time and position modes */
    ec_measured_rail measured;
} rail_data;

#define V(name) (inst->values[EC_RAIL_EXCITATION_##name])

static const char *const RAIL_MODES[] = {"time", "position", "measured"};
static const char *const FIRST[] = {"t", "z", NULL};
static const char *const EXCITATION_NAMES[] = {"e_1", "e_2", "e_3", "e_4", "e_5", "e_6", "e_7", "e_8",
                                               "e_9", "e_10", "e_11", "e_12", NULL};

static void release(ec_instance *inst)
{
    rail_data *d = (rail_data *)inst->data;
    if (d->built) {
        if (d->mode == MODE_MEASURED) {
            ec_measured_rail_free(&d->measured);
        } else {
            ec_filtered_noise_free(&d->noise);
        }
    }
    memset(d, 0, sizeof *d);
}

/* a ValueError of components.rail (status 1) or out of memory (-1) as the hook's failure */
static ec_status rail_error(ec_instance *inst, int status, const char *prefix, const char *msg)
{
    return ec_fail(inst, EC_ERROR, "%s%s%s", status < 0 ? "MemoryError: " : "ValueError: ", prefix, msg);
}

/* MeasuredRailExcitation.from_csv(path, top_offset, shoe_spacing) */
static ec_status build_measured(ec_instance *inst, rail_data *d, const char *path)
{
    char msg[EC_MESSAGE_MAX], prefix[EC_MESSAGE_MAX];
    ec_table table;
    ec_text text;
    double *rows;
    int n_cols = 6, k, status, index[12];
    size_t i;
    if (ec_check_table_file(path, "profile_file", msg, sizeof msg)) {
        return ec_fail(inst, EC_ERROR, "StepError: %s", msg);
    }
    if (ec_table_read(path, FIRST, EXCITATION_NAMES, NULL, &table, msg, sizeof msg)) {
        return ec_fail(inst, EC_ERROR, "ValueError: %s", msg);
    }
    for (k = 6; k < 12; k++) {
        if (ec_table_index(&table, EXCITATION_NAMES[k]) > 0) {
            n_cols = 12;
        }
    }
    for (k = 0; k < n_cols; k++) {
        index[k] = ec_table_index(&table, EXCITATION_NAMES[k]);
        if (index[k] <= 0) {
            text = ec_text_start(msg, sizeof msg);
            ec_text_add(&text, path);
            ec_text_add(&text, ": missing column ");
            ec_text_repr(&text, EXCITATION_NAMES[k], strlen(EXCITATION_NAMES[k]));
            ec_table_free(&table);
            return ec_fail(inst, EC_ERROR, "ValueError: %s", msg);
        }
    }
    rows = (double *)malloc((table.n_rows ? table.n_rows : 1) * (size_t)n_cols * sizeof(double));
    if (rows == NULL) {
        ec_table_free(&table);
        return ec_fail(inst, EC_ERROR, "MemoryError: a measured rail of %lu rows", (unsigned long)table.n_rows);
    }
    for (i = 0; i < table.n_rows; i++) { /* np.column_stack of e_1 ... e_n */
        for (k = 0; k < n_cols; k++) {
            rows[i * (size_t)n_cols + (size_t)k] = table.values[(size_t)index[k] * table.n_rows + i];
        }
    }
    status = ec_measured_rail_init(&d->measured, table.values, rows, table.n_rows, n_cols,
                                   strcmp(table.names[0], "z") == 0, V(top_offset).r, V(shoe_spacing).r, msg);
    ec_table_free(&table);
    free(rows);
    d->mode = MODE_MEASURED;
    d->built = 1; /* freed by release whatever the status */
    if (status) {
        text = ec_text_start(prefix, sizeof prefix);
        ec_text_add(&text, path);
        ec_text_add(&text, ": ");
        return rail_error(inst, status, prefix, msg);
    }
    return EC_OK;
}

/* GridSourceSlave._build: the model from the parameters (RailExcitation._build, make_rail) */
static ec_status build(ec_instance *inst)
{
    rail_data *d = (rail_data *)inst->data;
    const char *mode = V(mode).s ? V(mode).s : "";
    char msg[EC_RAIL_MESSAGE];
    int status;
    release(inst);
    d->sample_interval = V(sample_interval).r;
    d->sample_spacing = V(sample_spacing).r;
    d->shoe_spacing = V(shoe_spacing).r;
    d->top_offset = V(top_offset).r;
    if (strcmp(mode, "time") == 0) {
        if (ec_rail_check_positive("sample_interval", d->sample_interval, msg)) {
            return rail_error(inst, 1, "", msg);
        }
        d->mode = MODE_TIME;
    } else if (strcmp(mode, "position") == 0) {
        if (ec_rail_check_positive("sample_spacing", d->sample_spacing, msg)
            || ec_rail_check_positive("shoe_spacing", d->shoe_spacing, msg)
            || ec_rail_check_finite("top_offset", d->top_offset, msg)) {
            return rail_error(inst, 1, "", msg);
        }
        d->mode = MODE_POSITION;
    } else if (strcmp(mode, "measured") == 0) {
        const char *path = V(profile_file).s ? V(profile_file).s : "";
        if (path[0] == '\0') {
            return ec_fail(inst, EC_ERROR, "StepError: mode='measured' needs profile_file");
        }
        return build_measured(inst, d, path);
    } else {
        char text_buf[EC_MESSAGE_MAX];
        ec_text text = ec_text_start(text_buf, sizeof text_buf);
        size_t i;
        ec_text_add(&text, "StepError: mode must be one of (");
        for (i = 0; i < 3; i++) {
            ec_text_add(&text, i ? ", " : "");
            ec_text_repr(&text, RAIL_MODES[i], strlen(RAIL_MODES[i]));
        }
        ec_text_add(&text, "), got ");
        ec_text_repr(&text, mode, strlen(mode));
        return ec_fail(inst, EC_ERROR, "%s", text_buf);
    }
    status = ec_filtered_noise_init(&d->noise, V(sigma).r, (int64_t)V(seed).i, V(sg_window).i, V(sg_polyorder).i,
                                    EC_RAIL_N_LINES, EC_RAIL_BLOCK, EC_RAIL_CACHE_BLOCKS, msg);
    d->built = 1;
    if (status) {
        return rail_error(inst, status, "", msg);
    }
    return EC_OK;
}

/* whether the outputs at t depend on the input z (RailExcitation.rail_model.depends_on_z) */
static int depends_on_z(const rail_data *d)
{
    return d->mode == MODE_POSITION || (d->mode == MODE_MEASURED && d->measured.position);
}

/* whether GridSourceSlave reads the outputs at t from its GridBlockCache of the time grid
   (z not even looked at there) rather than evaluating _point(t) with the input z */
static int from_grid_cache(const ec_instance *inst, const rail_data *d, double t)
{
    double n;
    if (depends_on_z(d) || inst->step_size == 0.0) {
        return 0;
    }
    n = rint((t - inst->t_start) / inst->step_size); /* Python's round: half to even */
    return n >= 0 && inst->t_start + n * inst->step_size == t;
}

/* GridSourceSlave._evaluate: the outputs at t */
static ec_status evaluate(ec_instance *inst, double t)
{
    rail_data *d = (rail_data *)inst->data;
    double z = V(z).r, e[EC_RAIL_N_OUTPUTS];
    char msg[EC_RAIL_MESSAGE];
    int k, status = 0;
    if (!from_grid_cache(inst, d, t) && !(isfinite(t) && isfinite(z))) {
        return ec_fail(inst, EC_ERROR, "ValueError: t, z: must be finite"); /* RailExcitation._tz */
    }
    if (d->mode == MODE_TIME) {
        status = ec_rail_time_excitation(&d->noise, d->sample_interval, t, e, msg);
    } else if (d->mode == MODE_POSITION) {
        status = ec_rail_position_excitation(&d->noise, d->sample_spacing, d->shoe_spacing, d->top_offset, z, e, msg);
    } else {
        ec_measured_rail_excitation(&d->measured, t, z, e);
    }
    if (status) {
        return rail_error(inst, status, "", msg);
    }
    for (k = 0; k < EC_RAIL_N_OUTPUTS; k++) {
        inst->values[EC_RAIL_EXCITATION_e_1 + k].r = e[k];
    }
    return EC_OK;
}

static ec_status initialize(ec_instance *inst)
{
    return ec_source_initialize(inst, build, evaluate);
}

static ec_status step(ec_instance *inst, double t, double h)
{
    return ec_source_step(inst, t, h, evaluate);
}

/* GridSourceSlave._set_internal_state: the outputs are a pure function of the parameters and
   (t, z): no model bytes (no state_size, state_save), rebuild */
static ec_status state_load(ec_instance *inst, const unsigned char *in, size_t size)
{
    (void)in;
    if (size != 0) {
        return ec_fail(inst, EC_ERROR, "StepError: a RailExcitation state holds no model bytes, got %lu",
                       (unsigned long)size);
    }
    return build(inst);
}

const ec_model ec_rail_excitation_model = {
    "RailExcitation",
    EC_RAIL_EXCITATION_N_VARIABLES,
    ec_rail_excitation_variables,
    sizeof(rail_data),
    initialize,
    step,
    NULL, /* no tunable parameters */
    NULL, /* state_size: no model bytes */
    NULL, /* state_save */
    state_load,
    release,
};
