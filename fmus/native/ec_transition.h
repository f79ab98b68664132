/*
 * Newmark-beta of the linear 17-DOF model in transition-matrix form (components/transition.py,
 * NewmarkTransition): X_{n+1} = T0 [X_n; u_{n+1}] with X = [q, v, a] (51) and u = [aero (5), e (12)],
 * and the response Y to an extra roller force for a contact stiffness k != k_ref.
 *
 * T0 is built with the Python's operations in its order; the one step that differs is the
 * solve K_eff^-1 [W, P^T, Wa] (LAPACK's dgesv there, ec_solve here: equal to round-off; the
 * acceleration rows come from their own right-hand sides Wa, so no cancellation amplifies it).
 */
#ifndef EC_TRANSITION_H
#define EC_TRANSITION_H

#include "ec_matrices.h"
#include "ec_newmark.h"

#define EC_N_STATE (3 * EC_N_DOF)
#define EC_N_INPUT (EC_N_AERO + EC_N_ROLLER)
#define EC_N_XU (EC_N_STATE + EC_N_INPUT)
#define EC_MAX_SWEEPS 60

typedef struct {
    double k_ref[EC_N_ROLLER];
    double T0[EC_N_STATE * EC_N_XU];              /* (51, 68) */
    double Y[EC_N_STATE * EC_N_ROLLER];           /* (51, 12) */
    double h[EC_N_ROLLER];                        /* diagonal of H = P Y_q */
    double H_off[EC_N_ROLLER * EC_N_ROLLER];      /* H without its diagonal */
    double H_off_norm;                            /* max row sum of |H_off| */
    double gain[EC_N_ROLLER];                     /* excitation gain of the load */
    double B_aero[EC_N_DOF * EC_N_AERO];          /* load per unit aero input (17, 5) */
    double T0d[(EC_N_STATE + EC_N_ROLLER) * EC_N_XU]; /* [T0; gain E_e - T0_qr] (63, 68) */
} ec_transition;

/* NewmarkTransition(model, coeffs, k_ref): 0, or the solve's code (singular K_eff) */
int ec_transition_init(ec_transition *tr, const ec_matrices *model, const ec_newmark *coeffs, const double *k_ref);
/* stiffness_factor: c = D / (D h + 1), D = k - k_ref (12) */
void ec_transition_stiffness_factor(const ec_transition *tr, const double *k, double *c);
/* sweeps_for_norm2(cc): the sweeps for c.c = cc, or -1 for a change too large (Python's ValueError) */
int ec_transition_sweeps_for_norm2(const ec_transition *tr, double cc);
/* sweeps(c) (c.c summed in index order), -1 as above */
int ec_transition_sweeps(const ec_transition *tr, const double *c);
/* norm2_for_sweeps(sweeps >= 1) */
double ec_transition_norm2_for_sweeps(const ec_transition *tr, int sweeps);
/* initial_state(aero, e, k): X (51) at rest with a = M^-1 F */
void ec_transition_initial_state(const ec_transition *tr, const ec_matrices *model, const double *aero,
                                 const double *e, const double *k, double *X);
/* _SWEEP_RHO2[s - 1] = 1e-12 ** (2 / (s + 1)) */
double ec_sweep_rho2(int s);
/* numpy's pairwise sum of n <= 128 contiguous values (np.sum over a row), as numpy orders it */
double ec_numpy_sum(size_t n, const double *x);

#endif
