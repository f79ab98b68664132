/* Newmark-beta's coefficients and updates (ec_newmark.h), in components/newmark.py's order. */
#include "ec_newmark.h"

int ec_newmark_init(ec_newmark *c, double dt, double beta, double gamma)
{
    if (!(dt > 0.0))
        return -1;
    if (!(beta > 0.0))
        return -2;
    if (!(gamma >= 0.0))
        return -3;
    c->dt = dt;
    c->beta = beta;
    c->gamma = gamma;
    c->a0 = 1.0 / (beta * (dt * dt));
    c->a1 = gamma / (beta * dt);
    return 0;
}

void ec_newmark_effective(const ec_newmark *c, size_t n, const double *M, const double *C, const double *K,
                          double *out)
{
    for (size_t i = 0; i < n; i++)
        for (size_t j = 0; j < n; j++)
            out[i * n + j] = (K[i * n + j] + (i == j ? c->a0 * M[i] : 0.0)) + c->a1 * C[i * n + j];
}

void ec_newmark_history(const ec_newmark *c, size_t n, const double *q, const double *v, const double *a,
                        double *hm, double *hc)
{
    double b = c->beta, g = c->gamma, dt = c->dt;
    for (size_t i = 0; i < n; i++) {
        hm[i] = c->a0 * q[i] + v[i] / (b * dt) + (0.5 / b - 1.0) * a[i];
        hc[i] = c->a1 * q[i] + (g / b - 1.0) * v[i] + dt * (0.5 * g / b - 1.0) * a[i];
    }
}

void ec_newmark_update(const ec_newmark *c, size_t n, const double *q, const double *v, const double *a,
                       const double *q_new, double *v_new, double *a_new)
{
    double b = c->beta, g = c->gamma, dt = c->dt;
    for (size_t i = 0; i < n; i++) {
        double an = c->a0 * (q_new[i] - q[i]) - v[i] / (b * dt) - (0.5 / b - 1.0) * a[i];
        v_new[i] = v[i] + dt * ((1.0 - g) * a[i] + g * an);
        a_new[i] = an;
    }
}

#define BLOCK_MAX 8
#define DOF_MAX 32

int ec_block_solve(size_t n, size_t nb, const double *K, const double *b, double *x)
{
    double dinv[DOF_MAX], S[BLOCK_MAX * BLOCK_MAX];
    if (nb == 0 || nb > BLOCK_MAX || n > DOF_MAX || nb >= n)
        return -1;
    for (size_t k = nb; k < n; k++)
        dinv[k] = 1.0 / K[k * n + k];
    /* the Schur complement S_ij = A_ij - sum_k (B_ik / D_k) B_jk, summed in order */
    for (size_t i = 0; i < nb; i++)
        for (size_t j = 0; j < nb; j++) {
            double s = 0.0;
            for (size_t k = nb; k < n; k++)
                s += (K[i * n + k] * dinv[k]) * K[j * n + k];
            S[i * nb + j] = K[i * n + j] - s;
        }
    /* lu_factor_ordered: elimination without pivoting, in index order */
    for (size_t k = 0; k < nb; k++) {
        if (S[k * nb + k] == 0.0)
            return -1; /* the Python's ZeroDivisionError */
        for (size_t i = k + 1; i < nb; i++) {
            double factor = S[i * nb + k] = S[i * nb + k] / S[k * nb + k];
            for (size_t j = k + 1; j < nb; j++)
                S[i * nb + j] = S[i * nb + j] - factor * S[k * nb + j];
        }
    }
    for (size_t i = 0; i < nb; i++) { /* b1 - B D^-1 b2 */
        double s = 0.0;
        for (size_t k = nb; k < n; k++)
            s += (K[i * n + k] * dinv[k]) * b[k];
        x[i] = b[i] - s;
    }
    /* lu_solve_ordered: forward (k ascending), back substitution (k descending) */
    for (size_t i = 1; i < nb; i++)
        for (size_t k = 0; k < i; k++)
            x[i] = x[i] - S[i * nb + k] * x[k];
    for (size_t i = nb; i-- > 0;) {
        for (size_t k = nb - 1; k > i; k--)
            x[i] = x[i] - S[i * nb + k] * x[k];
        x[i] = x[i] / S[i * nb + i];
    }
    for (size_t k = nb; k < n; k++) { /* x2 = D^-1 (b2 - B^T x1) */
        double s = 0.0;
        for (size_t i = 0; i < nb; i++)
            s += K[i * n + k] * x[i];
        x[k] = dinv[k] * (b[k] - s);
    }
    return 0;
}
