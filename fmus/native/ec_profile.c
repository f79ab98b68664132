/* Vertical speed profiles (ec_profile.h), following components/profile.py function by function. */
#include "ec_profile.h"

#include "ec_repr.h"
#include "ec_table.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* profile._REST_SPEED_TOL: a residual end speed below this is round-off of a trip ending at rest */
#define REST_SPEED_TOL 1e-9 /* [m/s] */

/* the paper's assumed run (profile.PAPER_*) */
#define PAPER_V_PLATEAU 6.3 /* [m/s] */
#define PAPER_ACCEL_A 1.0   /* [m/s2] */
#define PAPER_ACCEL_J (1.0 / 0.7) /* [m/s3] */
#define PAPER_DECEL_A 0.5
#define PAPER_DECEL_J 1.25
#define PAPER_CRUISE 2.0 /* [s] */

static int fail(char *message, size_t size, const char *what)
{
    ec_text text = ec_text_start(message, size);
    ec_text_add(&text, what);
    return -1;
}

/* _check_positive, one value: "name: must be a finite number > 0, got value" */
/* profile._beyond_floats: limits whose S-curve overflows a float (where Python raises) */
static int beyond_floats(double a_max, double j_max, char *message, size_t size)
{
    ec_text text = ec_text_start(message, size);
    ec_text_add(&text, "a_max, j_max: ");
    ec_text_double(&text, a_max);
    ec_text_add(&text, " m/s2 and ");
    ec_text_double(&text, j_max);
    ec_text_add(&text, " m/s3 are beyond the range of floats for an S-curve");
    return -1;
}

static int check_positive(const char *name, double value, char *message, size_t size)
{
    ec_text text;
    if (isfinite(value) && value > 0)
        return 0;
    text = ec_text_start(message, size);
    ec_text_add(&text, name);
    ec_text_add(&text, ": must be a finite number > 0, got ");
    ec_text_double(&text, value);
    return -1;
}

/* ------------------------------------------------------------------ PiecewiseJerkProfile */

/* _advance with numpy scalars (the start states): tau**2 and tau**3 are pow() there */
static void advance_scalar(const double state[3], double jerk, double tau, double out[3])
{
    double z = state[0], v = state[1], a = state[2];
    out[2] = a + jerk * tau;
    out[1] = v + a * tau + 0.5 * jerk * pow(tau, 2.0);
    out[0] = z + v * tau + 0.5 * a * pow(tau, 2.0) + jerk * pow(tau, 3.0) / 6.0;
}

/* _advance with numpy arrays (evaluate): tau**2 is numpy's square (tau * tau), tau**3 pow() */
static void advance_array(const double state[3], double jerk, double tau, double out[3])
{
    double z = state[0], v = state[1], a = state[2];
    out[2] = a + jerk * tau;
    out[1] = v + a * tau + 0.5 * jerk * (tau * tau);
    out[0] = z + v * tau + 0.5 * a * (tau * tau) + jerk * pow(tau, 3.0) / 6.0;
}

/* _integrate_starts: start times and states of the segments */
static void integrate_starts(ec_profile *p)
{
    size_t k, m = p->m;
    p->starts[0] = 0.0;
    for (k = 0; k < m; k++)
        p->starts[k + 1] = p->starts[k] + p->durations[k]; /* np.cumsum: in order */
    p->states[0][0] = p->z0;
    p->states[0][1] = 0.0;
    p->states[0][2] = 0.0;
    for (k = 0; k < m; k++)
        advance_scalar(p->states[k], p->jerks[k], p->durations[k], p->states[k + 1]);
    if (fabs(p->states[m][1]) <= REST_SPEED_TOL)
        p->states[m][1] = 0.0;
    p->states[m][2] = 0.0; /* a = 0 beyond the end by definition */
}

int ec_profile_piecewise_jerk(ec_profile *p, const double *durations, const double *jerks, size_t m,
                              double z0, char *message, size_t size)
{
    size_t k;
    int positive = 0;
    memset(p, 0, sizeof *p);
    if (m == 0)
        return fail(message, size, "segments: expected a non-empty sequence of (duration, jerk) pairs");
    if (m > EC_PROFILE_MAX_SEGMENTS)
        return fail(message, size, "segments: more than EC_PROFILE_MAX_SEGMENTS segments");
    for (k = 0; k < m; k++)
        if (!isfinite(durations[k]) || !isfinite(jerks[k]))
            return fail(message, size, "segments: durations and jerks must be finite");
    for (k = 0; k < m; k++) {
        if (durations[k] < 0.0)
            positive = -1;
        else if (durations[k] > 0.0 && positive == 0)
            positive = 1;
    }
    if (positive != 1) /* a sum of durations >= 0 is > 0 when one of them is */
        return fail(message, size, "segments: durations must be >= 0 with a positive total");
    if (!isfinite(z0))
        return fail(message, size, "z0: must be finite");
    p->kind = EC_PROFILE_PIECEWISE_JERK;
    p->z0 = z0;
    p->m = m;
    memcpy(p->durations, durations, m * sizeof *durations);
    memcpy(p->jerks, jerks, m * sizeof *jerks);
    integrate_starts(p);
    return 0;
}

int ec_s_curve_segments(double v_peak, double a_max, double j_max, double durations[3], double jerks[3],
                        char *message, size_t size)
{
    double t_j, t_a;
    if (check_positive("v_peak", v_peak, message, size) || check_positive("a_max", a_max, message, size)
        || check_positive("j_max", j_max, message, size))
        return -1;
    if (isinf(pow(a_max, 2.0))) /* Python's float ** raises OverflowError there */
        return beyond_floats(a_max, j_max, message, size);
    if (v_peak >= pow(a_max, 2.0) / j_max) { /* Python float ** is pow() */
        t_j = a_max / j_max;
        t_a = v_peak / a_max - t_j;
    } else {
        t_j = sqrt(v_peak / j_max);
        t_a = 0.0;
    }
    durations[0] = t_j;
    jerks[0] = j_max;
    durations[1] = t_a;
    jerks[1] = 0.0;
    durations[2] = t_j;
    jerks[2] = -j_max;
    return 0;
}

/* _phase_distance: distance [m] of an S-curve speed change 0 -> v_peak */
static int phase_distance(double v_peak, double a_max, double j_max, double *distance, char *message,
                          size_t size)
{
    double d[3], j[3];
    if (ec_s_curve_segments(v_peak, a_max, j_max, d, j, message, size) != 0)
        return -1;
    *distance = 0.5 * v_peak * (d[0] + d[1] + d[2]);
    return 0;
}

/* the seven segments of a trip: acc + [(cruise, 0.0)] + [(d, -j) for d, j in dec] */
static int trip(ec_profile *p, const double acc_d[3], const double acc_j[3], double cruise, const double dec_d[3],
                const double dec_j[3], double z0, char *message, size_t size)
{
    double d[7], j[7];
    int k;
    for (k = 0; k < 3; k++) {
        d[k] = acc_d[k];
        j[k] = acc_j[k];
        d[4 + k] = dec_d[k];
        j[4 + k] = -dec_j[k];
    }
    d[3] = cruise;
    j[3] = 0.0;
    return ec_profile_piecewise_jerk(p, d, j, 7, z0, message, size);
}

/* JerkLimitedProfile._reachable_speed: peak speed [m/s] of a trip with no cruise */
static int reachable_speed(double a, double j, double d, double *v, char *message, size_t size)
{
    double b;
    /* Python's float ** raises OverflowError on an infinite power, / ZeroDivisionError on 0 */
    if (isinf(pow(a, 3.0)) || isinf(pow(j, 2.0)) || pow(j, 2.0) == 0.0)
        return beyond_floats(a, j, message, size);
    if (d <= 2.0 * pow(a, 3.0) / pow(j, 2.0)) {
        *v = pow(0.5 * d * sqrt(j), 2.0 / 3.0);
        return 0;
    }
    b = a / j; /* v^2 + a b v - a d = 0, positive root */
    *v = 0.5 * a * (-b + sqrt(b * b + 4.0 * d / a));
    return 0;
}

int ec_profile_jerk_limited(ec_profile *p, double v_max, double a_max, double j_max, double distance,
                            double z0, char *message, size_t size)
{
    double d[3], j[3], reachable, v_peak, phase, cruise;
    memset(p, 0, sizeof *p);
    if (check_positive("v_max", v_max, message, size) || check_positive("a_max", a_max, message, size)
        || check_positive("j_max", j_max, message, size) || check_positive("distance", distance, message, size))
        return -1;
    if (reachable_speed(a_max, j_max, distance, &reachable, message, size) != 0)
        return -1;
    v_peak = reachable < v_max ? reachable : v_max; /* min(v_limit, reachable) */
    if (ec_s_curve_segments(v_peak, a_max, j_max, d, j, message, size) != 0
        || phase_distance(v_peak, a_max, j_max, &phase, message, size) != 0)
        return -1;
    cruise = (distance - 2.0 * phase) / v_peak;
    if (!(cruise > 0.0)) /* max(0.0, cruise) */
        cruise = 0.0;
    return trip(p, d, j, cruise, d, j, z0, message, size);
}

int ec_profile_paper(ec_profile *p, double z0, char *message, size_t size)
{
    double acc_d[3], acc_j[3], dec_d[3], dec_j[3];
    memset(p, 0, sizeof *p);
    if (ec_s_curve_segments(PAPER_V_PLATEAU, PAPER_ACCEL_A, PAPER_ACCEL_J, acc_d, acc_j, message, size) != 0
        || ec_s_curve_segments(PAPER_V_PLATEAU, PAPER_DECEL_A, PAPER_DECEL_J, dec_d, dec_j, message, size) != 0)
        return -1;
    return trip(p, acc_d, acc_j, PAPER_CRUISE, dec_d, dec_j, z0, message, size);
}

/* PiecewiseJerkProfile.evaluate at one time */
static void evaluate_piecewise(const ec_profile *p, double t, double out[3])
{
    size_t m = p->m, idx = 0, k;
    double jerk;
    if (t < 0.0) {
        out[0] = p->z0;
        out[1] = 0.0;
        out[2] = 0.0;
        return;
    }
    /* searchsorted(starts, t, side="right") - 1, clipped to [0, m]: a zero-length segment is
       skipped in favour of the next */
    for (k = 1; k <= m; k++)
        if (p->starts[k] <= t)
            idx = k;
    jerk = idx < m ? p->jerks[idx] : 0.0;
    advance_array(p->states[idx], jerk, t - p->starts[idx], out);
}

/* ------------------------------------------------------------------ TabulatedProfile */

int ec_profile_tabulated(ec_profile *p, const double *t, const double *v, size_t n, double z0, char *message,
                         size_t size)
{
    size_t k;
    double sum = 0.0;
    memset(p, 0, sizeof *p);
    if (n < 2)
        return fail(message, size, "t: expected a 1-D array with at least 2 points");
    for (k = 0; k < n; k++)
        if (!isfinite(t[k]) || !isfinite(v[k]))
            return fail(message, size, "t, v: values must be finite");
    for (k = 1; k < n; k++)
        if (t[k] - t[k - 1] <= 0.0)
            return fail(message, size, "t: must be strictly increasing");
    if (!isfinite(z0))
        return fail(message, size, "z0: must be finite");
    p->t = malloc(n * sizeof *p->t);
    p->v = malloc(n * sizeof *p->v);
    p->slope = malloc((n - 1) * sizeof *p->slope);
    p->z = malloc(n * sizeof *p->z);
    if (p->t == NULL || p->v == NULL || p->slope == NULL || p->z == NULL) {
        ec_profile_free(p);
        return fail(message, size, "t: out of memory");
    }
    p->kind = EC_PROFILE_TABULATED;
    p->n = n;
    p->z0 = z0;
    memcpy(p->t, t, n * sizeof *t);
    memcpy(p->v, v, n * sizeof *v);
    p->z[0] = z0 + 0.0;
    for (k = 0; k + 1 < n; k++) {
        double dt = t[k + 1] - t[k];
        p->slope[k] = (v[k + 1] - v[k]) / dt;
        double area = 0.5 * (v[k + 1] + v[k]) * dt;
        sum = k == 0 ? area : sum + area; /* np.cumsum: in order */
        p->z[k + 1] = z0 + sum;
    }
    return 0;
}

int ec_profile_from_csv(ec_profile *p, const char *path, double z0, char *message, size_t size)
{
    static const char *const first[] = {"t", NULL};
    static const char *const columns[] = {"v", NULL};
    ec_table table;
    int status;
    memset(p, 0, sizeof *p);
    if (ec_table_read(path, first, columns, columns, &table, message, size) != 0)
        return -1;
    status = ec_profile_tabulated(p, table.values, ec_table_column(&table, "v"), table.n_rows, z0, message, size);
    ec_table_free(&table);
    return status;
}

/* TabulatedProfile.evaluate at one time */
static void evaluate_tabulated(const ec_profile *p, double t, double out[3])
{
    size_t n = p->n, k = ec_search_right(p->t, n, t);
    double tc, tau, s, v, z;
    /* clip(searchsorted(self.t, t, side="right") - 1, 0, n - 2) */
    k = k == 0 ? 0 : k - 1;
    if (k > n - 2)
        k = n - 2;
    tc = t < p->t[0] ? p->t[0] : (t > p->t[n - 1] ? p->t[n - 1] : t);
    tau = tc - p->t[k];
    s = p->slope[k];
    v = p->v[k] + s * tau;
    z = p->z[k] + p->v[k] * tau + 0.5 * s * (tau * tau);
    z = z + v * (t - tc); /* constant-speed hold outside the table */
    out[0] = z;
    out[1] = v;
    out[2] = (t >= p->t[0] && t < p->t[n - 1]) ? s : 0.0;
}

/* ------------------------------------------------------------------ any profile */

int ec_profile_evaluate(const ec_profile *p, double t, double *z, double *v, double *a, char *message,
                        size_t size)
{
    double out[3];
    if (!isfinite(t))
        return fail(message, size, "t: times must be finite");
    if (p->kind == EC_PROFILE_TABULATED)
        evaluate_tabulated(p, t, out);
    else
        evaluate_piecewise(p, t, out);
    *z = out[0];
    *v = out[1];
    *a = out[2];
    return 0;
}

double ec_profile_duration(const ec_profile *p)
{
    return p->kind == EC_PROFILE_TABULATED ? p->t[p->n - 1] : p->starts[p->m];
}

void ec_profile_free(ec_profile *p)
{
    free(p->t);
    free(p->v);
    free(p->slope);
    free(p->z);
    p->t = p->v = p->slope = p->z = NULL;
    p->n = 0;
}
