/*
 * The nonlinear stiffness mode: components/newmark.py's newmark_step_newton (its BlockSolver:
 * ec_newmark's ec_block_solve) and ElevatorDynamics._internal_force of components/dynamics.py (see
 * ec_nonlinear.h). Every formula keeps the Python's order of operations, in the ordered arithmetic
 * components/newmark.py defines for the Newton path (products summed in index order, elimination
 * without pivoting): bit for bit.
 */
#include "ec_nonlinear.h"
#include "ec_linalg.h"
#include "ec_repr.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define N EC_NL_DOF
#define NB EC_NL_CAR
#define NR (N - NB)

/* a failure whose message is a constant text */
static ec_status error(char *message, const char *text)
{
    if (message != NULL) snprintf(message, EC_MESSAGE_MAX, "%s", text);
    return EC_ERROR;
}

/* a ValueError of ec_contact (its message is the exception's text) as the FMU shows it */
static ec_status value_error(char *message)
{
    if (message != NULL) {
        char text[EC_MESSAGE_MAX];
        snprintf(text, sizeof text, "%s", message);
        snprintf(message, EC_MESSAGE_MAX, "ValueError: %s", text);
    }
    return EC_ERROR;
}

/* -- the ordered arithmetic of components/newmark.py (its products: ec_linalg's ec_matvec) ----- */

/* lu_factor_ordered: Gaussian elimination without pivoting in place (multipliers below the
   diagonal); EC_ERROR on a zero pivot (where the Python divides by zero) */
static ec_status lu_factor_ordered(int n, double *LU)
{
    int i, j, k;
    for (k = 0; k < n; k++) {
        const double pivot = LU[k * n + k];
        if (pivot == 0.0) return EC_ERROR;
        for (i = k + 1; i < n; i++) {
            const double factor = LU[i * n + k] = LU[i * n + k] / pivot;
            for (j = k + 1; j < n; j++) LU[i * n + j] = LU[i * n + j] - factor * LU[k * n + j];
        }
    }
    return EC_OK;
}

/* lu_solve_ordered: b overwritten by x; forward k ascending, backward k descending */
static void lu_solve_ordered(int n, const double *LU, double *y)
{
    int i, k;
    for (i = 1; i < n; i++)
        for (k = 0; k < i; k++) y[i] = y[i] - LU[i * n + k] * y[k];
    for (i = n - 1; i >= 0; i--) {
        for (k = n - 1; k > i; k--) y[i] = y[i] - LU[i * n + k] * y[k];
        y[i] = y[i] / LU[i * n + i];
    }
}

/* numpy's max of |x|: NaN propagates */
static double max_abs(int n, const double *x)
{
    double m = fabs(x[0]);
    int i;
    for (i = 1; i < n && !isnan(m); i++)
        if (isnan(x[i]) || fabs(x[i]) > m) m = fabs(x[i]);
    return m;
}

/* -- the mode -------------------------------------------------------------------------------- */

ec_status ec_nonlinear_init(ec_nonlinear *nl, const double *M, const double *C, const double *K, double dt,
                            double beta, double gamma, const ec_contact_set *contacts,
                            const double *excitation_signs, char *message)
{
    const char *what[3] = {"dt must be > 0", "beta must be > 0 (implicit Newmark)", "gamma must be >= 0"};
    const double value[3] = {dt, beta, gamma};
    int i, code = ec_newmark_init(&nl->coeffs, dt, beta, gamma);
    if (code != 0) { /* NewmarkCoefficients.__post_init__ */
        if (message != NULL) {
            ec_text text = ec_text_start(message, EC_MESSAGE_MAX);
            ec_text_add(&text, "ValueError: ");
            ec_text_add(&text, what[-code - 1]);
            ec_text_add(&text, ", got ");
            ec_text_double(&text, value[-code - 1]);
        }
        return EC_ERROR;
    }
    memcpy(nl->M, M, sizeof nl->M);
    memcpy(nl->C, C, sizeof nl->C);
    memcpy(nl->K, K, sizeof nl->K);
    /* the Python forms K + a0 M + a1 C every step: the same numbers each time */
    for (i = 0; i < N * N; i++) nl->K_eff[i] = K[i] + nl->coeffs.a0 * M[i] + nl->coeffs.a1 * C[i];
    nl->tol = EC_NL_TOL;
    nl->max_iter = EC_NL_MAX_ITER;
    nl->contacts = *contacts;
    nl->printed = excitation_signs != NULL;
    for (i = 0; i < EC_N_ROLLER; i++) nl->excitation_signs[i] = excitation_signs != NULL ? excitation_signs[i] : 1.0;
    return EC_OK;
}

/* ElevatorModel.compression: s_i (q_i - s_e,i e_i) */
static void compression(const ec_nonlinear *nl, const double *q, const double *e, double *out)
{
    int i;
    for (i = 0; i < EC_N_ROLLER; i++) {
        const double e_signed = nl->printed ? nl->excitation_signs[i] * e[i] : e[i];
        out[i] = nl->contacts.facing[i] * (q[NB + i] - e_signed);
    }
}

ec_status ec_nonlinear_internal_force(const ec_nonlinear *nl, const double *q, const double *e, double *g,
                                      double *k_t, char *message)
{
    double c[EC_N_ROLLER], g_r[EC_N_ROLLER], f[EC_N_ROLLER], kt[EC_N_ROLLER];
    int i;
    compression(nl, q, e, c);
    if (ec_contact_set_restoring(&nl->contacts, c, g_r, kt, f, message) != EC_OK) return value_error(message);
    for (i = 0; i < NB; i++) g[i] = 0.0;
    for (i = 0; i < EC_N_ROLLER; i++) {
        g[NB + i] = g_r[i];
        k_t[i] = kt[i];
    }
    return EC_OK;
}

ec_status ec_nonlinear_initial_acceleration(const ec_nonlinear *nl, const double *q, const double *v,
                                            const double *F, const double *e, double *a, char *message)
{
    double g[N], k_t[EC_N_ROLLER], Cv[N], Kq[N], rhs[N], LU[N * N];
    int i;
    if (ec_nonlinear_internal_force(nl, q, e, g, k_t, message) != EC_OK) return EC_ERROR;
    ec_matvec(N, N, nl->C, v, Cv);
    ec_matvec(N, N, nl->K, q, Kq);
    for (i = 0; i < N; i++) rhs[i] = F[i] - Cv[i] - Kq[i] - g[i];
    memcpy(LU, nl->M, sizeof LU);
    if (lu_factor_ordered(N, LU) != EC_OK) return error(message, "ZeroDivisionError: float division by zero");
    lu_solve_ordered(N, LU, rhs);
    memcpy(a, rhs, sizeof rhs);
    return EC_OK;
}

ec_status ec_nonlinear_step(const ec_nonlinear *nl, int64_t n, const double *q, const double *v,
                            const double *a, const double *F_next, const double *e_next, double *q_new,
                            double *v_new, double *a_new, int *iterations, char *message)
{
    double hm[N], hc[N], Mh[N], Ch[N], rhs[N], x[N], Kx[N], g[N], k_t[EC_N_ROLLER], r[N], dq[N];
    double A[N * N], v1[N], a1[N];
    const double dt = nl->coeffs.dt;
    int i, it;
    memset(dq, 0, sizeof dq);
    ec_newmark_history(&nl->coeffs, N, q, v, a, hm, hc);
    ec_matvec(N, N, nl->M, hm, Mh);
    ec_matvec(N, N, nl->C, hc, Ch);
    for (i = 0; i < N; i++) rhs[i] = F_next[i] + Mh[i] + Ch[i];
    for (i = 0; i < N; i++) x[i] = q[i] + dt * v[i] + 0.5 * pow(dt, 2.0) * a[i];
    memcpy(A, nl->K_eff, sizeof A);
    for (it = 1; it <= nl->max_iter; it++) {
        if (ec_nonlinear_internal_force(nl, x, e_next, g, k_t, message) != EC_OK) return EC_ERROR;
        for (i = 0; i < EC_N_ROLLER; i++) A[(NB + i) * N + NB + i] = nl->K_eff[(NB + i) * N + NB + i] + k_t[i];
        ec_matvec(N, N, nl->K_eff, x, Kx);
        for (i = 0; i < N; i++) r[i] = rhs[i] - Kx[i] - g[i];
        if (ec_block_solve(N, NB, A, r, dq) != 0) return error(message, "ZeroDivisionError: float division by zero");
        for (i = 0; i < N; i++) x[i] = x[i] + dq[i];
        if (max_abs(N, dq) <= nl->tol) {
            ec_newmark_update(&nl->coeffs, N, q, v, a, x, v1, a1); /* from q, v, a before any output */
            memcpy(q_new, x, sizeof x);
            memcpy(v_new, v1, sizeof v1);
            memcpy(a_new, a1, sizeof a1);
            if (iterations != NULL) *iterations = it;
            return EC_OK;
        }
    }
    if (message != NULL)
        snprintf(message, EC_MESSAGE_MAX,
                 "RuntimeError: Newmark Newton iteration did not converge in %d iterations at step %lld "
                 "(last correction %.3e)",
                 nl->max_iter, (long long)(n + 1), max_abs(N, dq));
    return EC_ERROR;
}

ec_status ec_nonlinear_contact(const ec_nonlinear *nl, const double *q, const double *e, double *f_c,
                               double *k_c, char *message)
{
    double c[EC_N_ROLLER], f[EC_N_ROLLER], k[EC_N_ROLLER];
    compression(nl, q, e, c);
    if (ec_contact_set_forces(&nl->contacts, c, f, message) != EC_OK) return value_error(message);
    if (ec_contact_set_secant(&nl->contacts, EC_N_ROLLER, f, k, message) != EC_OK) return value_error(message);
    memcpy(f_c, f, sizeof f);
    memcpy(k_c, k, sizeof k);
    return EC_OK;
}
