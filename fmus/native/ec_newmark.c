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
