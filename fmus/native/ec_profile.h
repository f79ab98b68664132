/*
 * Vertical speed profiles of the car, following components/profile.py function by function:
 * PiecewiseJerkProfile (and its paper and jerk_limited S-curve trips) and TabulatedProfile
 * (piecewise-linear v(t), from a CSV file). evaluate(t) -> (z [m], v [m/s], a [m/s2]) is the
 * Python one's arithmetic in its order: equal bits on the same libm.
 *
 * Functions returning int give 0, or -1 with str(ValueError) of the Python in message[size].
 */
#ifndef EC_PROFILE_H
#define EC_PROFILE_H

#include <stddef.h>

/* most segments of a PiecewiseJerkProfile here (the trips have 7) */
#define EC_PROFILE_MAX_SEGMENTS 32

typedef enum { EC_PROFILE_PIECEWISE_JERK = 0, EC_PROFILE_TABULATED = 1 } ec_profile_kind;

typedef struct {
    ec_profile_kind kind;
    double z0; /* [m] */
    /* PiecewiseJerkProfile: m segments, their start times [m + 1] and states (z, v, a) [m + 1] */
    size_t m;
    double durations[EC_PROFILE_MAX_SEGMENTS], jerks[EC_PROFILE_MAX_SEGMENTS];
    double starts[EC_PROFILE_MAX_SEGMENTS + 1], states[EC_PROFILE_MAX_SEGMENTS + 1][3];
    /* TabulatedProfile: n knots t, v [n], slopes [n - 1] and positions z [n] (malloc'ed) */
    size_t n;
    double *t, *v, *slope, *z;
} ec_profile;

/* s_curve_segments: the (duration [s], jerk [m/s3]) of a speed change 0 -> v_peak */
int ec_s_curve_segments(double v_peak, double a_max, double j_max, double durations[3], double jerks[3],
                        char *message, size_t size);

/* PiecewiseJerkProfile(segments, z0) */
int ec_profile_piecewise_jerk(ec_profile *profile, const double *durations, const double *jerks, size_t m,
                              double z0, char *message, size_t size);
/* JerkLimitedProfile(v_max, a_max, j_max, distance, z0) */
int ec_profile_jerk_limited(ec_profile *profile, double v_max, double a_max, double j_max, double distance,
                            double z0, char *message, size_t size);
/* paper_profile(z0) */
int ec_profile_paper(ec_profile *profile, double z0, char *message, size_t size);
/* TabulatedProfile(t, v, z0): copies t[n], v[n] */
int ec_profile_tabulated(ec_profile *profile, const double *t, const double *v, size_t n, double z0,
                         char *message, size_t size);
/* TabulatedProfile.from_csv(path, z0) */
int ec_profile_from_csv(ec_profile *profile, const char *path, double z0, char *message, size_t size);

/* evaluate at one time t [s] (must be finite: -1 with "t: times must be finite") */
int ec_profile_evaluate(const ec_profile *profile, double t, double *z, double *v, double *a, char *message,
                        size_t size);
/* duration [s] */
double ec_profile_duration(const ec_profile *profile);
/* free what a TabulatedProfile holds (any profile, also one never built: zero it first) */
void ec_profile_free(ec_profile *profile);

#endif
