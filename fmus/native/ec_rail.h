/*
 * The guide-rail excitation of components/rail.py, bit for bit: the Savitzky-Golay
 * smoothing coefficients (_smoothing_coeffs), the filtered noise in blocks (FilteredNoise:
 * raw blocks from ec_random, the FIR sum tap by tap, the snapped linear interpolation),
 * the time and position modes, and the measured table (MeasuredRailExcitation, np.interp).
 * Function by function as the Python; messages as its ValueErrors.
 */
#ifndef EC_RAIL_H
#define EC_RAIL_H

#include <stddef.h>
#include <stdint.h>

#define EC_RAIL_N_LINES 6
#define EC_RAIL_N_OUTPUTS 12
/* FilteredNoise's defaults (the rail modes use them) */
#define EC_RAIL_BLOCK 4096
#define EC_RAIL_CACHE_BLOCKS 4
/* room for one error message of this module */
#define EC_RAIL_MESSAGE 512

/* components.rail._smoothing_coeffs: c[sg_window]; 0, or -1 if out of memory */
int ec_rail_smoothing_coeffs(int sg_window, int sg_polyorder, double *c);

/* the parameter checks of FilteredNoise / the rail modes: 0, or 1 with the ValueError's text in msg */
int ec_rail_check_sg(int sg_window, int sg_polyorder, char *msg);
int ec_rail_check_positive(const char *name, double value, char *msg);
int ec_rail_check_finite(const char *name, double value, char *msg);

/* one LRU cache of blocks (n_lines x block doubles each) */
typedef struct {
    int64_t *index;   /* [capacity] block numbers */
    unsigned long *used; /* [capacity] last use (0: empty) */
    double *data;     /* [capacity][n_lines * block] */
    int capacity;
    unsigned long clock;
} ec_block_cache;

/* components.rail.FilteredNoise */
typedef struct {
    double sigma;
    uint64_t seed;
    int sg_window, sg_polyorder, n_lines, block, half;
    double *coeffs; /* [sg_window] */
    double *ext;    /* [n_lines][block + 2 half] filtering workspace */
    ec_block_cache raw, filtered;
} ec_filtered_noise;

/* FilteredNoise(sigma, seed, sg_window, sg_polyorder, n_lines, block, cache_blocks): 0; 1 with the
   ValueError's text in msg (bad parameter); -1 out of memory. ec_filtered_noise_free in every case. */
int ec_filtered_noise_init(ec_filtered_noise *noise, double sigma, int64_t seed, int sg_window, int sg_polyorder,
                           int n_lines, int block, int cache_blocks, char *msg);
void ec_filtered_noise_free(ec_filtered_noise *noise);
/* raw_block(b) / filtered_block(b): (n_lines, block) row-major, valid until the next call; NULL with
   a message (out of memory, block number out of the seed's range) */
const double *ec_filtered_noise_raw_block(ec_filtered_noise *noise, int64_t b, char *msg);
const double *ec_filtered_noise_filtered_block(ec_filtered_noise *noise, int64_t b, char *msg);
/* values(n) / raw_values(n) at one sample: out[n_lines]; 0, or nonzero with a message */
int ec_filtered_noise_values(ec_filtered_noise *noise, int64_t n, double *out, char *msg);
int ec_filtered_noise_raw_values(ec_filtered_noise *noise, int64_t n, double *out, char *msg);
/* interp(s, spacing) at one coordinate: out[n_lines]; 0, or nonzero with a message */
int ec_filtered_noise_interp(ec_filtered_noise *noise, double s, double spacing, double *out, char *msg);

/* MeasuredRailExcitation: x[n] strictly increasing, E[n][n_cols] (n_cols 6 or 12), copied */
typedef struct {
    size_t n;
    int n_cols;
    int position;   /* variable == "position" */
    double top_offset, shoe_spacing;
    double *x, *E;  /* [n], [n_cols][n] (column-major: one np.interp per column) */
} ec_measured_rail;

/* MeasuredRailExcitation(x, E, variable, top_offset, shoe_spacing): 0; 1 with the ValueError's text;
   -1 out of memory. ec_measured_rail_free in every case. */
int ec_measured_rail_init(ec_measured_rail *rail, const double *x, const double *E_rows, size_t n, int n_cols,
                          int position, double top_offset, double shoe_spacing, char *msg);
void ec_measured_rail_free(ec_measured_rail *rail);
/* excitation_many at one instant: e[12] */
void ec_measured_rail_excitation(const ec_measured_rail *rail, double t, double z, double *e);

/* TimeRailExcitation.excitation_many at one instant: e[12] from the noise sampled every sample_interval */
int ec_rail_time_excitation(ec_filtered_noise *noise, double sample_interval, double t, double *e, char *msg);
/* PositionRailExcitation.excitation_many at one instant */
int ec_rail_position_excitation(ec_filtered_noise *noise, double sample_spacing, double shoe_spacing,
                                double top_offset, double z, double *e, char *msg);

#endif
