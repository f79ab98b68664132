/*
 * Aerodynamic load on the car (Qin & Yang 2021, Eq. 5), following components/aero.py:
 * constant coefficients (AeroCoefficients) or coefficients tabulated against time or speed
 * (CoefficientTable, from a CSV file), and AeroLoad.loads(t, v) -> (F_hx, F_hy, M_pm, M_ym,
 * M_rm) [N, N, N.m, N.m, N.m] with the Python one's arithmetic in its order.
 *
 * Functions returning int give 0, or -1 with str(ValueError) of the Python in message[size].
 */
#ifndef EC_AERO_H
#define EC_AERO_H

#include <stddef.h>

#define EC_AERO_N 5 /* loads / coefficients, in aero.AERO_NAMES / COEFFICIENT_NAMES order */

/* aero.COEFFICIENT_NAMES */
extern const char *const ec_coefficient_names[EC_AERO_N + 1];

/* AeroCoefficients or CoefficientTable (a CoefficientSource) */
typedef struct {
    int tabulated;                /* 0: constant[], 1: the table */
    double constant[EC_AERO_N];   /* [-] */
    int speed;                    /* table: variable "speed" (1) or "time" (0) */
    size_t n;                     /* table rows */
    double *x;                    /* [n] [s] or [m/s], strictly increasing (malloc'ed) */
    double *C;                    /* [EC_AERO_N * n], coefficient i is C + i * n (malloc'ed) */
} ec_coefficients;

/* AeroLoad */
typedef struct {
    double rho, area, ref_length; /* [kg/m3], [m2], [m] */
    double scale[EC_AERO_N];      /* area for the forces, area * ref_length for the moments */
} ec_aero;

/* AeroCoefficients(C_hx, ..., C_rm) */
int ec_aero_coefficients(ec_coefficients *coefficients, const double C[EC_AERO_N], char *message, size_t size);
/* CoefficientTable(x, C, variable): copies x[n] and C (column i at C + i * n) */
int ec_coefficient_table(ec_coefficients *coefficients, const double *x, const double *C, size_t n, int speed,
                         char *message, size_t size);
/* CoefficientTable.from_csv(path) */
int ec_coefficient_table_from_csv(ec_coefficients *coefficients, const char *path, char *message, size_t size);
/* .at(t, v): the coefficients at time t [s] and speed v [m/s] */
void ec_coefficients_at(const ec_coefficients *coefficients, double t, double v, double out[EC_AERO_N]);
void ec_coefficients_free(ec_coefficients *coefficients);

/* AeroLoad(rho, area, ref_length) (the coefficients are passed to ec_aero_loads) */
int ec_aero_init(ec_aero *load, double rho, double area, double ref_length, char *message, size_t size);
/* AeroLoad.loads(t, v) with the coefficients of source */
int ec_aero_loads(const ec_aero *load, const ec_coefficients *source, double t, double v,
                  double out[EC_AERO_N], char *message, size_t size);

#endif
