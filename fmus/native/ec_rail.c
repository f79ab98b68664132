/* components/rail.py in C, bit for bit (see ec_rail.h) */
#include "ec_rail.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ec_random.h"
#include "ec_repr.h"
#include "ec_table.h"

/* seed-sequence offset so that negative block indices stay non-negative entropy (_BLOCK_OFFSET) */
#define BLOCK_OFFSET ((int64_t)1 << 31)
/* grid coordinates this close to an integer are that sample (_SNAP_TOL) */
#define SNAP_TOL 1e-9
/* 2**63: a sample coordinate at or beyond it has no int64 index (numpy's cast gives INT64_MIN on
   x86, a block whose seed entropy is negative) */
#define INT64_LIMIT 9223372036854775808.0

/* ------------------------------------------------------------------ messages */

/* "<name>: must be <what>, got <repr(value)>" */
static void bad_number(const char *name, const char *what, double value, char *msg)
{
    ec_text text = ec_text_start(msg, EC_RAIL_MESSAGE);
    ec_text_add(&text, name);
    ec_text_add(&text, ": must be ");
    ec_text_add(&text, what);
    ec_text_add(&text, ", got ");
    ec_text_double(&text, value);
}

int ec_rail_check_sg(int sg_window, int sg_polyorder, char *msg)
{
    if (sg_polyorder < 0) {
        snprintf(msg, EC_RAIL_MESSAGE, "sg_polyorder: must be an integer >= 0, got %d", sg_polyorder);
        return 1;
    }
    if (sg_window % 2 != 1 || sg_window <= sg_polyorder) {
        snprintf(msg, EC_RAIL_MESSAGE, "sg_window: must be an odd integer > sg_polyorder=%d, got %d", sg_polyorder,
                 sg_window);
        return 1;
    }
    return 0;
}

int ec_rail_check_positive(const char *name, double value, char *msg)
{
    if (isfinite(value) && value > 0) {
        return 0;
    }
    bad_number(name, "a finite number > 0", value, msg);
    return 1;
}

int ec_rail_check_finite(const char *name, double value, char *msg)
{
    if (isfinite(value)) {
        return 0;
    }
    bad_number(name, "a finite number", value, msg);
    return 1;
}

/* ------------------------------------------------------------------ smoothing coefficients */

/* _dot: sum(a * b) added left to right (numpy's cumsum order) */
static double dot(const double *a, const double *b, int n)
{
    double s = a[0] * b[0];
    int k;
    for (k = 1; k < n; k++) {
        s += a[k] * b[k];
    }
    return s;
}

int ec_rail_smoothing_coeffs(int sg_window, int sg_polyorder, double *c)
{
    int n = sg_window, h = (sg_window - 1) / 2, j, i, k;
    double *basis = (double *)malloc((size_t)(sg_polyorder + 1) * (size_t)n * sizeof(double));
    double *x = (double *)malloc((size_t)n * sizeof(double));
    double q0;
    if (basis == NULL || x == NULL) {
        free(basis);
        free(x);
        return -1;
    }
    for (k = 0; k < n; k++) {
        x[k] = (double)(k - h);
    }
    q0 = 1.0 / sqrt((double)n);
    for (k = 0; k < n; k++) {
        basis[k] = q0;
    }
    for (k = 0; k < n; k++) {
        c[k] = basis[h] * basis[k];
    }
    for (j = 0; j < sg_polyorder; j++) {
        double *v = basis + (size_t)(j + 1) * (size_t)n;
        const double *qj = basis + (size_t)j * (size_t)n;
        double norm, vh;
        for (k = 0; k < n; k++) {
            v[k] = x[k] * qj[k];
        }
        /* modified Gram-Schmidt against the q_i of v's parity among q_0 ... q_j (the others are
           orthogonal to it exactly) */
        for (i = (j + 1) % 2; i <= j; i += 2) {
            const double *q = basis + (size_t)i * (size_t)n;
            double d = dot(q, v, n);
            for (k = 0; k < n; k++) {
                v[k] = v[k] - d * q[k];
            }
        }
        norm = sqrt(dot(v, v, n));
        for (k = 0; k < n; k++) {
            v[k] = v[k] / norm;
        }
        vh = v[h];
        for (k = 0; k < n; k++) {
            c[k] = c[k] + vh * v[k];
        }
    }
    free(basis);
    free(x);
    return 0;
}

/* ------------------------------------------------------------------ block caches */

static int cache_init(ec_block_cache *cache, int capacity, size_t block_doubles)
{
    cache->capacity = capacity;
    cache->clock = 0;
    cache->index = (int64_t *)calloc((size_t)capacity, sizeof(int64_t));
    cache->used = (unsigned long *)calloc((size_t)capacity, sizeof(unsigned long));
    cache->data = (double *)malloc((size_t)capacity * block_doubles * sizeof(double));
    return cache->index && cache->used && cache->data ? 0 : -1;
}

static void cache_free(ec_block_cache *cache)
{
    free(cache->index);
    free(cache->used);
    free(cache->data);
    cache->index = NULL;
    cache->used = NULL;
    cache->data = NULL;
}

/* the slot of block b, or -1 */
static int cache_find(ec_block_cache *cache, int64_t b)
{
    int i;
    for (i = 0; i < cache->capacity; i++) {
        if (cache->used[i] && cache->index[i] == b) {
            cache->used[i] = ++cache->clock;
            return i;
        }
    }
    return -1;
}

/* the least recently used slot, taken for block b */
static int cache_take(ec_block_cache *cache, int64_t b)
{
    int i, oldest = 0;
    for (i = 1; i < cache->capacity; i++) {
        if (cache->used[i] < cache->used[oldest]) {
            oldest = i;
        }
    }
    cache->index[oldest] = b;
    cache->used[oldest] = ++cache->clock;
    return oldest;
}

/* ------------------------------------------------------------------ FilteredNoise */

void ec_filtered_noise_free(ec_filtered_noise *noise)
{
    free(noise->coeffs);
    free(noise->ext);
    noise->coeffs = NULL;
    noise->ext = NULL;
    cache_free(&noise->raw);
    cache_free(&noise->filtered);
}

int ec_filtered_noise_init(ec_filtered_noise *noise, double sigma, int64_t seed, int sg_window, int sg_polyorder,
                           int n_lines, int block, int cache_blocks, char *msg)
{
    size_t block_doubles;
    memset(noise, 0, sizeof *noise);
    if (!(isfinite(sigma) && sigma >= 0)) {
        bad_number("sigma", "a finite number >= 0", sigma, msg);
        return 1;
    }
    if (seed < 0) {
        /* seed < 0 here: its digits through ec_text (printf's %lld is not in every C runtime) */
        ec_text text = ec_text_start(msg, EC_RAIL_MESSAGE);
        ec_text_add(&text, "seed: must be an integer >= 0, got -");
        ec_text_size(&text, (size_t)(-(seed + 1)) + 1u);
        return 1;
    }
    if (n_lines < 1 || block < 1 || cache_blocks < 1) {
        const char *name = n_lines < 1 ? "n_lines" : block < 1 ? "block" : "cache_blocks";
        int value = n_lines < 1 ? n_lines : block < 1 ? block : cache_blocks;
        snprintf(msg, EC_RAIL_MESSAGE, "%s: must be an integer >= 1, got %d", name, value);
        return 1;
    }
    if (ec_rail_check_sg(sg_window, sg_polyorder, msg)) {
        return 1;
    }
    if ((int64_t)sg_window > 2 * (int64_t)block + 1) {
        snprintf(msg, EC_RAIL_MESSAGE, "sg_window: must be <= 2*block+1 = %.0f, got %d", 2.0 * block + 1.0, sg_window);
        return 1;
    }
    noise->sigma = sigma;
    noise->seed = (uint64_t)seed;
    noise->sg_window = sg_window;
    noise->sg_polyorder = sg_polyorder;
    noise->n_lines = n_lines;
    noise->block = block;
    noise->half = (sg_window - 1) / 2;
    block_doubles = (size_t)n_lines * (size_t)block;
    noise->coeffs = (double *)malloc((size_t)sg_window * sizeof(double));
    noise->ext = (double *)malloc((size_t)n_lines * ((size_t)block + 2 * (size_t)noise->half) * sizeof(double));
    /* filtering block b reads raw b - 1, b, b + 1: three raw blocks kept at least */
    if (noise->coeffs == NULL || noise->ext == NULL || cache_init(&noise->raw, cache_blocks < 3 ? 3 : cache_blocks,
                                                                  block_doubles)
        || cache_init(&noise->filtered, cache_blocks, block_doubles)
        || ec_rail_smoothing_coeffs(sg_window, sg_polyorder, noise->coeffs)) {
        snprintf(msg, EC_RAIL_MESSAGE, "out of memory for the rail noise (sg_window=%d, block=%d)", sg_window, block);
        return -1;
    }
    return 0;
}

/* _make_raw: line j of block b from default_rng(SeedSequence([seed, j, b + 2**31])), times sigma */
static void make_raw(const ec_filtered_noise *noise, int64_t b, double *out)
{
    int j, k;
    for (j = 0; j < noise->n_lines; j++) {
        uint64_t entropy[3];
        ec_pcg64 rng;
        double *line = out + (size_t)j * (size_t)noise->block;
        entropy[0] = noise->seed;
        entropy[1] = (uint64_t)j;
        entropy[2] = (uint64_t)(b + BLOCK_OFFSET);
        ec_pcg64_from_entropy(&rng, entropy, 3);
        ec_standard_normal_fill(&rng, (size_t)noise->block, line);
        for (k = 0; k < noise->block; k++) {
            line[k] *= noise->sigma;
        }
    }
}

const double *ec_filtered_noise_raw_block(ec_filtered_noise *noise, int64_t b, char *msg)
{
    size_t block_doubles = (size_t)noise->n_lines * (size_t)noise->block;
    int slot = cache_find(&noise->raw, b);
    if (slot < 0) {
        if (b < -BLOCK_OFFSET || b > INT64_MAX - BLOCK_OFFSET) {
            snprintf(msg, EC_RAIL_MESSAGE, "expected non-negative integer");
            return NULL;
        }
        slot = cache_take(&noise->raw, b);
        make_raw(noise, b, noise->raw.data + (size_t)slot * block_doubles);
    }
    return noise->raw.data + (size_t)slot * block_doubles;
}

/* _make_filtered: y_j[n] = sum_k c_k x_j[n - h + k], tap by tap, with the neighbours' margins */
static int make_filtered(ec_filtered_noise *noise, int64_t b, double *out, char *msg)
{
    int h = noise->half, n = noise->block, width = n + 2 * h, j, k, i;
    const double *raw;
    /* the extended rows [b-1 tail | b | b+1 head]; each raw block copied before the next is fetched
       (the raw cache may reuse its slot) */
    if (h > 0) {
        if ((raw = ec_filtered_noise_raw_block(noise, b - 1, msg)) == NULL) {
            return 1;
        }
        for (j = 0; j < noise->n_lines; j++) {
            memcpy(noise->ext + (size_t)j * width, raw + (size_t)j * n + (n - h), (size_t)h * sizeof(double));
        }
        if ((raw = ec_filtered_noise_raw_block(noise, b + 1, msg)) == NULL) {
            return 1;
        }
        for (j = 0; j < noise->n_lines; j++) {
            memcpy(noise->ext + (size_t)j * width + h + n, raw + (size_t)j * n, (size_t)h * sizeof(double));
        }
    }
    if ((raw = ec_filtered_noise_raw_block(noise, b, msg)) == NULL) {
        return 1;
    }
    for (j = 0; j < noise->n_lines; j++) {
        memcpy(noise->ext + (size_t)j * width + h, raw + (size_t)j * n, (size_t)n * sizeof(double));
    }
    for (j = 0; j < noise->n_lines; j++) {
        const double *ext = noise->ext + (size_t)j * width;
        double *y = out + (size_t)j * n;
        for (i = 0; i < n; i++) {
            y[i] = ext[i] * noise->coeffs[0];
        }
        for (k = 1; k < noise->sg_window; k++) {
            const double c = noise->coeffs[k];
            const double *xk = ext + k;
            for (i = 0; i < n; i++) {
                y[i] += xk[i] * c;
            }
        }
    }
    return 0;
}

const double *ec_filtered_noise_filtered_block(ec_filtered_noise *noise, int64_t b, char *msg)
{
    size_t block_doubles = (size_t)noise->n_lines * (size_t)noise->block;
    int slot = cache_find(&noise->filtered, b);
    if (slot < 0) {
        double *out;
        slot = cache_take(&noise->filtered, b);
        out = noise->filtered.data + (size_t)slot * block_doubles;
        if (make_filtered(noise, b, out, msg)) {
            noise->filtered.used[slot] = 0; /* not filled: free again */
            return NULL;
        }
    }
    return noise->filtered.data + (size_t)slot * block_doubles;
}

/* floor division of a sample index into block and offset (_gather's floor_divide) */
static int64_t block_of(int64_t n, int block, int *offset)
{
    int64_t b = n / block;
    if (n % block < 0) {
        b -= 1;
    }
    *offset = (int)(n - b * block);
    return b;
}

static int gather(ec_filtered_noise *noise, int64_t n, double *out, int filtered, char *msg)
{
    int offset, j;
    int64_t b = block_of(n, noise->block, &offset);
    const double *data = filtered ? ec_filtered_noise_filtered_block(noise, b, msg)
                                  : ec_filtered_noise_raw_block(noise, b, msg);
    if (data == NULL) {
        return 1;
    }
    for (j = 0; j < noise->n_lines; j++) {
        out[j] = data[(size_t)j * noise->block + offset];
    }
    return 0;
}

int ec_filtered_noise_values(ec_filtered_noise *noise, int64_t n, double *out, char *msg)
{
    return gather(noise, n, out, 1, msg);
}

int ec_filtered_noise_raw_values(ec_filtered_noise *noise, int64_t n, double *out, char *msg)
{
    return gather(noise, n, out, 0, msg);
}

int ec_filtered_noise_interp(ec_filtered_noise *noise, double s, double spacing, double *out, char *msg)
{
    double u, r, frac, v0[64], v1[64];
    double *lo = noise->n_lines <= 64 ? v0 : NULL, *hi = noise->n_lines <= 64 ? v1 : NULL;
    int64_t n0;
    int j;
    if (ec_rail_check_positive("spacing", spacing, msg)) {
        return 1;
    }
    if (!isfinite(s)) {
        snprintf(msg, EC_RAIL_MESSAGE, "s: query coordinates must be finite");
        return 1;
    }
    if (lo == NULL) {
        snprintf(msg, EC_RAIL_MESSAGE, "n_lines: at most 64 lines are interpolated, got %d", noise->n_lines);
        return 1;
    }
    u = s / spacing;
    r = rint(u);
    if (fabs(u - r) <= SNAP_TOL * fmax(1.0, fabs(r))) {
        u = r;
    }
    if (!(fabs(u) < INT64_LIMIT)) {
        snprintf(msg, EC_RAIL_MESSAGE, "expected non-negative integer"); /* SeedSequence's refusal */
        return 1;
    }
    n0 = (int64_t)floor(u);
    frac = u - (double)n0;
    if (gather(noise, n0, lo, 1, msg) || gather(noise, n0 + 1, hi, 1, msg)) {
        return 1;
    }
    for (j = 0; j < noise->n_lines; j++) {
        out[j] = lo[j] + frac * (hi[j] - lo[j]);
    }
    return 0;
}

/* ------------------------------------------------------------------ the rail modes */

int ec_rail_time_excitation(ec_filtered_noise *noise, double sample_interval, double t, double *e, char *msg)
{
    int j;
    if (!isfinite(t)) {
        snprintf(msg, EC_RAIL_MESSAGE, "t, z: must be finite");
        return 1;
    }
    if (ec_filtered_noise_interp(noise, t, sample_interval, e, msg)) {
        return 1;
    }
    for (j = 0; j < EC_RAIL_N_LINES; j++) { /* rollers 7-12 read the lines of rollers 1-6 (paper Eq. 1) */
        e[EC_RAIL_N_LINES + j] = e[j];
    }
    return 0;
}

int ec_rail_position_excitation(ec_filtered_noise *noise, double sample_spacing, double shoe_spacing,
                                double top_offset, double z, double *e, char *msg)
{
    if (!isfinite(z)) {
        snprintf(msg, EC_RAIL_MESSAGE, "t, z: must be finite");
        return 1;
    }
    /* the bottom rollers at z read what the top ones read at z - shoe_spacing (same operation order) */
    if (ec_filtered_noise_interp(noise, z + top_offset, sample_spacing, e, msg)
        || ec_filtered_noise_interp(noise, (z - shoe_spacing) + top_offset, sample_spacing, e + EC_RAIL_N_LINES, msg)) {
        return 1;
    }
    return 0;
}

/* ------------------------------------------------------------------ measured tables */

void ec_measured_rail_free(ec_measured_rail *rail)
{
    free(rail->x);
    free(rail->E);
    rail->x = NULL;
    rail->E = NULL;
}

int ec_measured_rail_init(ec_measured_rail *rail, const double *x, const double *E_rows, size_t n, int n_cols,
                          int position, double top_offset, double shoe_spacing, char *msg)
{
    size_t i;
    int k;
    memset(rail, 0, sizeof *rail);
    if (n < 1) {
        snprintf(msg, EC_RAIL_MESSAGE, "x: expected a non-empty 1-D array");
        return 1;
    }
    if (n_cols != 6 && n_cols != 12) {
        snprintf(msg, EC_RAIL_MESSAGE, "E: expected shape (%lu, 6) or (%lu, 12), got (%lu, %d)", (unsigned long)n,
                 (unsigned long)n, (unsigned long)n, n_cols);
        return 1;
    }
    for (i = 0; i < n; i++) {
        int finite = isfinite(x[i]);
        for (k = 0; k < n_cols; k++) {
            finite = finite && isfinite(E_rows[i * (size_t)n_cols + (size_t)k]);
        }
        if (!finite) {
            snprintf(msg, EC_RAIL_MESSAGE, "x, E: values must be finite");
            return 1;
        }
    }
    for (i = 1; i < n; i++) {
        if (x[i] - x[i - 1] <= 0.0) {
            snprintf(msg, EC_RAIL_MESSAGE, "x: must be strictly increasing");
            return 1;
        }
    }
    if (ec_rail_check_finite("top_offset", top_offset, msg)
        || ec_rail_check_positive("shoe_spacing", shoe_spacing, msg)) {
        return 1;
    }
    rail->x = (double *)malloc(n * sizeof(double));
    rail->E = (double *)malloc(n * (size_t)n_cols * sizeof(double));
    if (rail->x == NULL || rail->E == NULL) {
        snprintf(msg, EC_RAIL_MESSAGE, "out of memory for a measured rail of %lu rows", (unsigned long)n);
        return -1;
    }
    memcpy(rail->x, x, n * sizeof(double));
    for (k = 0; k < n_cols; k++) {
        for (i = 0; i < n; i++) {
            rail->E[(size_t)k * n + i] = E_rows[i * (size_t)n_cols + (size_t)k];
        }
    }
    rail->n = n;
    rail->n_cols = n_cols;
    rail->position = position;
    rail->top_offset = top_offset;
    rail->shoe_spacing = shoe_spacing;
    return 0;
}

/* _lookup: the table's columns at q */
static void lookup(const ec_measured_rail *rail, double q, double *out)
{
    int k;
    for (k = 0; k < rail->n_cols; k++) {
        out[k] = ec_interp(q, rail->x, rail->E + (size_t)k * rail->n, rail->n); /* np.interp */
    }
}

void ec_measured_rail_excitation(const ec_measured_rail *rail, double t, double z, double *e)
{
    int j;
    if (rail->n_cols == 12) {
        lookup(rail, rail->position ? z : t, e);
    } else if (!rail->position) {
        lookup(rail, t, e);
        for (j = 0; j < EC_RAIL_N_LINES; j++) {
            e[EC_RAIL_N_LINES + j] = e[j];
        }
    } else {
        lookup(rail, z + rail->top_offset, e);
        lookup(rail, (z - rail->shoe_spacing) + rail->top_offset, e + EC_RAIL_N_LINES);
    }
}
