/*
 * The 17-DOF car--roller dynamics (components/dynamics.py, ElevatorDynamics): the linear
 * modes (fixed, quasi-static) in transition-matrix form on the FMU's path, the stiffness
 * factor from the StaticTracker's logarithms (_LinearConstants), the roller correction.
 *
 * The products sum in column order (each entry over its columns in ascending order, all
 * rows at once): NumPy's BLAS dgemv sums in an order of its own, so the states equal the
 * Python's to round-off (tests/test_native_linear.py measures how far over the paper ride).
 */
#ifndef EC_DYNAMICS_H
#define EC_DYNAMICS_H

#include <stdint.h>

#include "ec_contact.h"
#include "ec_matrices.h"
#include "ec_newmark.h"
#include "ec_statics.h"
#include "ec_transition.h"

#define EC_N_OUTPUTS (2 * EC_N_CAR + 2 * EC_N_ROLLER)

typedef enum { EC_MODE_FIXED = 0, EC_MODE_QUASI_STATIC = 1, EC_MODE_NONLINEAR = 2 } ec_stiffness_mode;

/* rows of the step's product: [d (12), X0 (51)] padded to a multiple of 4 */
#define EC_MAP_ROWS 64
/* its columns: [y (12), X0 (51), u (17)] (the Python's zero block for d left out) */
#define EC_MAP_COLS (EC_N_ROLLER + EC_N_XU)

/* everything a step changes (an FMU state saves it whole) */
typedef struct {
    int64_t n;
    double t0;
    double y[EC_N_ROLLER];   /* pending roller correction: X = X0 + Y y */
    double d[EC_N_ROLLER];   /* rho (gain e - q_r0) */
    double X0[EC_N_STATE];
    double u[EC_N_INPUT];    /* [aero, e] of the current step */
    int has_c;               /* the stiffness differs from k_ref: c (c / rho) and the correction */
    double c[EC_N_ROLLER];
    int sweeps;
    int has_k;               /* k_c an array (else the tracker's secant, computed when read) */
    double k[EC_N_ROLLER];
    int has_aero_last;
    double aero_last[EC_N_AERO];
    int has_tracker;         /* the tracker's state (in ec_dynamics.tracker.s) is current */
    int started;
} ec_dynamics_state;

typedef struct {
    ec_stiffness_mode mode;
    ec_newmark coeffs;
    ec_matrices model;
    ec_contact_set contacts;
    ec_hertz law;
    double F_pre, delta0, k_pre;
    ec_transition tr;
    ec_statics st;
    ec_tracker tracker;
    /* _LinearConstants */
    double rho[EC_N_ROLLER], rho_max2, sigma_n[EC_N_ROLLER], sigma_d[EC_N_ROLLER], A, L_k[EC_N_ROLLER];
    double cc_one_sweep;
    double map_t[EC_MAP_COLS * EC_MAP_ROWS]; /* map_y transposed: column j at map_t[j * EC_MAP_ROWS] */
    double Gm[EC_N_ROLLER * EC_N_ROLLER];    /* -rho H_off */
    ec_dynamics_state s;
} ec_dynamics;

/* what a call reports */
typedef enum {
    EC_DYN_OK = 0,
    EC_DYN_BAD_PARAMETER = 1, /* ec_dynamics_init: see the message */
    EC_DYN_FAILED = 2         /* a step or initialization failed: see the message */
} ec_dyn_code;

/* ElevatorDynamics(params, dt, stiffness_mode, beta, gamma, variant); message[size] says why on failure,
   as the Python exception's "<Type>: <text>" */
ec_dyn_code ec_dynamics_init(ec_dynamics *dyn, const ec_params *params, double dt, int stiffness_mode, double beta,
                             double gamma, ec_variant variant, char *message, size_t size);
/* initialize(loads, e): at rest with consistent acceleration */
ec_dyn_code ec_dynamics_initialize(ec_dynamics *dyn, const double *loads, const double *e, double t0, char *message,
                                   size_t size);
/* advance_inputs(u = [loads, e]) at t + dt (finite values) */
ec_dyn_code ec_dynamics_advance(ec_dynamics *dyn, const double *u, char *message, size_t size);
/* outputs(): EC_N_OUTPUTS in OUTPUT_NAMES order */
void ec_dynamics_outputs(const ec_dynamics *dyn, double *out);
/* Python's repr() of a float into out[size] (the messages quote values as the Python's do) */
void ec_repr_float(double x, char *out, size_t size);
/* sizeof(ec_dynamics), for hosts that allocate it opaquely (the ctypes tests) */
size_t ec_dynamics_size(void);
/* k_c (12) */
void ec_dynamics_k_c(const ec_dynamics *dyn, double *k);

#endif
