/*
 * The nonlinear stiffness mode (stiffness_mode = 2) of ElevatorDynamics: Newmark-beta with
 * Newton iterations on the Hertz contact law, lift-off included. The C port of
 *
 *   components/newmark.py   initial_acceleration, newmark_step_newton (tol 1e-10, 30 iterations)
 *   components/dynamics.py  ElevatorDynamics._internal_force (ContactSet.restoring on
 *                           ElevatorModel.compression), _update_nonlinear_outputs (f_c) and
 *                           the k_c property in this mode (ContactSet.secant of f_c)
 *
 * in the Python's defined arithmetic for this path (components/newmark.py: products summed in
 * index order, elimination without pivoting; no BLAS/LAPACK), so equal to it bit for bit (the
 * whole paper ride, both printed variants: tests/test_native_nonlinear*.py), on the ports of
 * NewmarkCoefficients and BlockSolver in ec_newmark.h (the 5x5 Schur complement of the car
 * DOFs: ec_block_solve) and ec_linalg.h's ec_matvec (sums in index order).
 *
 * How ElevatorDynamics drives it for stiffness_mode = 2 (what ec_dynamics.c calls):
 *
 *   ec_contact_set set;   ec_contact_set_init(&set, E_r, nu_r, l_g, R_g, F_pre, facing, msg)
 *   ec_nonlinear nl;      ec_nonlinear_init(&nl, M, C, K_s, dt, beta, gamma, &set,
 *                                           printed ? excitation_signs : NULL, msg)
 *   initialize(loads, e, t0):   q = v = 0 (17), F0 = model.load(loads, 0, e) (17: aero at
 *       _AERO_IDX, zeros at the rollers), ec_nonlinear_initial_acceleration(&nl, q, v, F0, e, a, msg),
 *       then ec_nonlinear_contact(&nl, q, e, f_c, k_c, msg)        (the outputs at t0)
 *   advance(loads_next, e_next): F = model.load(loads_next, 0, e_next),
 *       ec_nonlinear_step(&nl, n, q, v, a, F, e_next, q, v, a, &iterations, msg); n += 1,
 *       ec_nonlinear_contact(&nl, q, e_next, f_c, k_c, msg)
 *   outputs: a[0..4], q[0..4], f_c (12), k_c (12)                 (ElevatorDynamics.outputs)
 *   FMU state: n, q, v, a, e and f_c, as get_state (k_c follows from f_c)
 *
 * Matrices are 17x17 row-major (M[i * 17 + j]). The outputs may alias the inputs. On
 * EC_ERROR, `message` (EC_MESSAGE_MAX bytes, may be NULL) holds the Python exception's type
 * and text as the FMU's failure message shows it after "failed: ", e.g.
 *   "RuntimeError: Newmark Newton iteration did not converge in 30 iterations at step 12 (last correction 3.142e-04)"
 *   "ValueError: force_from_deflection: deflection beyond the validity of the Hertz line law"
 * and the outputs are unchanged.
 */
#ifndef EC_NONLINEAR_H
#define EC_NONLINEAR_H

#include <stdint.h>

#include "ec_contact.h"
#include "ec_model.h"
#include "ec_newmark.h"

#define EC_NL_DOF 17 /* components.model.N_DOF */
#define EC_NL_CAR 5  /* components.model.N_CAR: the dense block of BlockSolver */

/* newmark_step_newton's defaults */
#define EC_NL_TOL 1e-10
#define EC_NL_MAX_ITER 30

typedef struct {
    double M[EC_NL_DOF * EC_NL_DOF];
    double C[EC_NL_DOF * EC_NL_DOF];
    double K[EC_NL_DOF * EC_NL_DOF];     /* the linear stiffness (ElevatorModel.K_s) */
    double K_eff[EC_NL_DOF * EC_NL_DOF]; /* K + a0 M + a1 C (NewmarkCoefficients.effective) */
    ec_newmark coeffs;                   /* NewmarkCoefficients (ec_newmark.h) */
    double tol;                          /* Newton: max-norm of the correction [m] */
    int max_iter;
    ec_contact_set contacts;
    int printed;                         /* the printed excitation signs act on e (ElevatorModel._signed) */
    double excitation_signs[EC_N_ROLLER];
} ec_nonlinear;

/* Copy the matrices and the contacts; NewmarkCoefficients' checks (dt > 0, beta > 0,
   gamma >= 0: "ValueError: dt must be > 0, got 0.0" ...). excitation_signs (12,) or NULL for
   the potential signs. tol and max_iter get newmark_step_newton's defaults (change them after). */
ec_status ec_nonlinear_init(ec_nonlinear *nl, const double *M, const double *C, const double *K, double dt,
                            double beta, double gamma, const ec_contact_set *contacts,
                            const double *excitation_signs, char *message);

/* ElevatorDynamics._internal_force: g (17,) [N] (0 on the car DOFs) and the diagonal of
   dg/dq on the rollers k_t (12,) [N/m] at q (17,) with the rail e (12,) [m] */
ec_status ec_nonlinear_internal_force(const ec_nonlinear *nl, const double *q, const double *e, double *g,
                                      double *k_t, char *message);

/* initial_acceleration(M, C, K, q, v, F, g(q)) = M^-1 (F - C v - K q - g) (17,), g from e (12,) */
ec_status ec_nonlinear_initial_acceleration(const ec_nonlinear *nl, const double *q, const double *v,
                                            const double *F, const double *e, double *a, char *message);

/* newmark_step_newton from step n (q, v, a (17,)) with the load F_next (17,) and the rail
   e_next (12,) at t_{n+1}: the state at n + 1 and the number of Newton iterations */
ec_status ec_nonlinear_step(const ec_nonlinear *nl, int64_t n, const double *q, const double *v,
                            const double *a, const double *F_next, const double *e_next, double *q_new,
                            double *v_new, double *a_new, int *iterations, char *message);

/* the mode's contact outputs at q (17,) with the rail e (12,): f_c = ContactSet.forces of
   ElevatorModel.compression (0 on lift-off) and k_c = ContactSet.secant(f_c) (0 on lift-off) */
ec_status ec_nonlinear_contact(const ec_nonlinear *nl, const double *q, const double *e, double *f_c,
                               double *k_c, char *message);

#endif
