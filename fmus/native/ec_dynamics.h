/*
 * The 17-DOF car--roller dynamics (components/dynamics.py, ElevatorDynamics): the linear
 * modes (fixed, quasi-static) in transition-matrix form on the FMU's path, the stiffness
 * factor from the StaticTracker's logarithms (_LinearConstants), the roller correction; the
 * nonlinear mode through ec_nonlinear.h (NewmarkStepper with Newton iterations and lift-off).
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
#include "ec_nonlinear.h"
#include "ec_statics.h"
#include "ec_transition.h"

#define EC_N_OUTPUTS (2 * EC_N_CAR + 2 * EC_N_ROLLER)

typedef enum { EC_MODE_FIXED = 0, EC_MODE_QUASI_STATIC = 1, EC_MODE_NONLINEAR = 2 } ec_stiffness_mode;

/* rows of the step's product: the displacements and accelerations of T0 (17 + 17), padded to
   a multiple of its blocks; the velocities follow from Newmark's update (no cancellation there),
   the correction's driver d from the displacements (as T0d's rows: rho (gain e - q_r0)) */
#define EC_MAP_ROWS 36
/* rows of Y (51), padded likewise */
#define EC_Y_ROWS 60

/* everything a step changes (an FMU state saves it whole) */
typedef struct {
    int64_t n;
    double t0;
    double y[EC_N_ROLLER];   /* the last step's roller correction (0 at k_ref) */
    double d[EC_N_ROLLER];   /* rho (gain e - q_r0) */
    double X0[EC_N_STATE];   /* the state X = [q, v, a], the correction Y y applied */
    double u[EC_N_INPUT];    /* [aero, e] of the current step */
    int has_c;               /* the stiffness differs from k_ref: c (c / rho) and the correction */
    double c[EC_N_ROLLER];
    int sweeps;
    int has_k;               /* k_c an array (else the tracker's secant, computed when read) */
    double k[EC_N_ROLLER];
    int has_aero_last;
    double aero_last[EC_N_AERO];
    int has_tracker;         /* the tracker's state (in ec_dynamics.tracker.s) is current */
    double q_static[EC_N_DOF], q_static_prev[EC_N_DOF]; /* the full model's last static solutions */
    double nl_q[EC_N_DOF], nl_v[EC_N_DOF], nl_a[EC_N_DOF]; /* the nonlinear mode's Newmark state */
    double nl_f[EC_N_ROLLER], nl_k[EC_N_ROLLER];            /* its contact forces and secant stiffness */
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
    ec_nonlinear nl; /* the nonlinear mode (native-nl's ec_nonlinear: Newton on the Hertz law) */
    /* _LinearConstants */
    double rho[EC_N_ROLLER], rho_max2, sigma_n[EC_N_ROLLER], sigma_d[EC_N_ROLLER], A, L_k[EC_N_ROLLER];
    double cc_one_sweep;
    double map_t[EC_N_XU * EC_MAP_ROWS];     /* T0's q and a rows by columns: column j at map_t[j * EC_MAP_ROWS] */
    double Y_t[EC_N_ROLLER * EC_Y_ROWS];     /* Y by columns */
    double Gm_t[EC_N_ROLLER * EC_N_ROLLER];  /* -rho H_off by columns */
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
/* Python's repr() of a float into out[size] (ec_repr's, for the messages that quote values) */
void ec_repr_float(double x, char *out, size_t size);
/* sizeof(ec_dynamics), for hosts that allocate it opaquely (the ctypes tests) */
size_t ec_dynamics_size(void);
/* k_c (12) */
void ec_dynamics_k_c(const ec_dynamics *dyn, double *k);

#endif
