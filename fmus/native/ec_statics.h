/*
 * Quasi-static contact equilibrium condensed to the car's 5 DOFs (components/statics.py):
 * CondensedStatics (Newton from the linearized solution: the restarts) and StaticTracker
 * (one chord iterate from a cubic extrapolation per step: the FMU's path).
 */
#ifndef EC_STATICS_H
#define EC_STATICS_H

#include "ec_contact.h"
#include "ec_matrices.h"

#define EC_N_CHORD (2 * EC_N_ROLLER + EC_N_AERO + 1) /* [f, f ln f, aero, 1] */
#define EC_TRACKER_SCALES 2

/* what a statics call reports (the Python's exceptions) */
typedef enum {
    EC_STATICS_OK = 0,
    EC_STATICS_CONTACT_LOST = 1,  /* ValueError: a force left (0, force_limit) */
    EC_STATICS_NO_CONVERGENCE = 2, /* RuntimeError */
    EC_STATICS_SINGULAR = 3        /* LinAlgError */
} ec_statics_code;

/* CondensedStatics */
typedef struct {
    double s[EC_N_ROLLER], K_rr_inv[EC_N_ROLLER];
    double Gs[EC_N_ROLLER * EC_N_CAR], S0[EC_N_CAR * EC_N_CAR], B_c[EC_N_CAR * EC_N_AERO];
    double F_pre, inv_A, log_c, delta0, force_limit;
    double lin_q[EC_N_CAR * EC_N_AERO], lin_f[EC_N_ROLLER * EC_N_AERO];
    double r2_const[EC_N_ROLLER], r1_const[EC_N_CAR];
} ec_statics;

/* CondensedStatics(model, law, F_pre): 0, -1 if the roller block of K_s is not diagonal,
   EC_STATICS_SINGULAR if the linearized Jacobian is */
int ec_statics_init(ec_statics *st, const ec_matrices *model, const ec_hertz *law, double F_pre);
/* initial_guess(aero): q (5), f (12) */
void ec_statics_initial_guess(const ec_statics *st, const double *aero, double *q, double *f);
/* newton_step(aero, q, f) in place; *size = max |force correction or residual| */
ec_statics_code ec_statics_newton_step(const ec_statics *st, const double *aero, double *q, double *f, double *size);
/* solve(aero): q (5), f (12) */
ec_statics_code ec_statics_solve(const ec_statics *st, const double *aero, double *q, double *f, int max_iter);

/* StaticTracker with the scales (sigma_n, sigma_d) of the dynamics' stiffness factor.
   The Python's buffer slots are named fields here; the one product of advance() is done
   on its blocks (identity, copies and the 12 x 30 chord map), the same sums but for order. */
typedef struct {
    double f3[EC_N_ROLLER], f2[EC_N_ROLLER], f[EC_N_ROLLER], g[EC_N_ROLLER], f_guess[EC_N_ROLLER];
    double scaled[EC_TRACKER_SCALES][EC_N_ROLLER]; /* s_k f */
    double wd[EC_N_ROLLER];                        /* w (f - f_guess) */
    double spare[EC_N_ROLLER];                     /* the caller's (the dynamics: its factor c) */
    double log_f[(1 + EC_TRACKER_SCALES) * EC_N_ROLLER]; /* ln [f_guess, s_1 f, s_2 f] */
    /* the chord map on the Python's [f, f ln f, aero, 1], stored by columns in the order
       [aero, 1, f ln f, f] (as the buffer's: the product sums in that order) */
    double Pt[EC_N_CHORD * EC_N_ROLLER];
} ec_tracker_state;

typedef struct {
    const ec_statics *st;
    double lin[EC_N_DOF * EC_N_DOF];  /* [[-S0, Gs^T], [Gs, diag(inv_A (1 + log_c) + K_rr_inv)]] */
    double b0[EC_N_DOF];
    double scales[EC_TRACKER_SCALES][EC_N_ROLLER];
    double weight, accept2;
    ec_tracker_state s;
} ec_tracker;

#define EC_TRACKER_ACCEPT 1e-8

void ec_tracker_init(ec_tracker *tr, const ec_statics *st, const double *scale_n, const double *scale_d,
                     double weight);
/* reset(f) */
ec_statics_code ec_tracker_reset(ec_tracker *tr, const double *f);
/* advance(aero): the step's first chord iterate, its logarithms and the next g */
ec_statics_code ec_tracker_advance(ec_tracker *tr, const double *aero);
/* converged(): w^2 d.d <= (w ACCEPT)^2 */
int ec_tracker_converged(const ec_tracker *tr);
/* refine(aero) after advance */
ec_statics_code ec_tracker_refine(ec_tracker *tr, const double *aero);
/* check.check for check = [w d, spare] */
double ec_tracker_check2(const ec_tracker *tr);

#endif
