/* The transition-matrix form of the linear Newmark step (ec_transition.h), as components/transition.py. */
#include "ec_transition.h"

#include <math.h>
#include <string.h>

#include "ec_linalg.h"

#define NQ EC_N_DOF
#define NX EC_N_XU
#define NRHS (2 * EC_N_XU + EC_N_ROLLER) /* [W, eye(17)[:, 5:], Wa] */

static const double SWEEP_TOL = 1e-12;

double ec_sweep_rho2(int s) { return pow(SWEEP_TOL, 2.0 / (s + 1)); }

double ec_numpy_sum(size_t n, const double *x)
{
    /* numpy's pairwise_sum for n <= PW_BLOCKSIZE: eight accumulators, then the rest in order */
    if (n < 8) {
        double res = 0.0;
        for (size_t i = 0; i < n; i++)
            res += x[i];
        return res;
    }
    double r[8];
    size_t i;
    for (int k = 0; k < 8; k++)
        r[k] = x[k];
    for (i = 8; i < n - (n % 8); i += 8)
        for (int k = 0; k < 8; k++)
            r[k] += x[i + k];
    double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; i++)
        res += x[i];
    return res;
}

/* load_maps: B_aero (17, 5), B_e (17, 12) at k, gain (12), probing ElevatorModel.load */
static void load_maps(const ec_matrices *model, const double *k, double *B_aero, double *B_e, double *gain)
{
    double z5[EC_N_AERO] = {0}, z12[EC_N_ROLLER] = {0}, ones[EC_N_ROLLER], unit[EC_N_ROLLER], F[NQ];
    for (int j = 0; j < EC_N_AERO; j++) {
        double a[EC_N_AERO] = {0};
        a[j] = 1.0;
        ec_matrices_load(model, a, z12, z12, F);
        for (int i = 0; i < NQ; i++)
            B_aero[i * EC_N_AERO + j] = F[i];
    }
    for (int j = 0; j < EC_N_ROLLER; j++) {
        memset(unit, 0, sizeof unit);
        unit[j] = 1.0;
        ec_matrices_load(model, z5, k, unit, F);
        for (int i = 0; i < NQ; i++)
            B_e[i * EC_N_ROLLER + j] = F[i];
    }
    for (int j = 0; j < EC_N_ROLLER; j++)
        ones[j] = 1.0;
    ec_matrices_load(model, z5, ones, ones, F);
    memcpy(gain, F + EC_N_CAR, EC_N_ROLLER * sizeof *gain);
}

static double sel(int i, int j) { return i == j ? 1.0 : 0.0; } /* np.eye(51, 68) */

int ec_transition_init(ec_transition *tr, const ec_matrices *model, const ec_newmark *coeffs, const double *k_ref)
{
    double K_eff[NQ * NQ], K[NQ * NQ], rhs[NQ * NRHS], B_e[NQ * EC_N_ROLLER];
    const double *M = model->M, *C = model->C;
    double b = coeffs->beta, g = coeffs->gamma, dt = coeffs->dt, a0 = coeffs->a0, a1 = coeffs->a1;
    size_t piv[NQ];
    memcpy(tr->k_ref, k_ref, sizeof tr->k_ref);
    ec_matrices_K(model, tr->k_ref, K);
    ec_newmark_effective(coeffs, NQ, M, C, K, K_eff);
    load_maps(model, tr->k_ref, tr->B_aero, B_e, tr->gain);
    /* rhs = [a0 M + a1 C, M/(b dt) + (g/b - 1) C, (0.5/b - 1) M + dt (0.5 g/b - 1) C, B_aero, B_e, P^T] */
    for (int i = 0; i < NQ; i++) {
        double *row = rhs + i * NRHS;
        for (int j = 0; j < NQ; j++) {
            double m = i == j ? M[i] : 0.0, c = C[i * NQ + j];
            row[j] = a0 * m + a1 * c;
            row[NQ + j] = m / (b * dt) + (g / b - 1.0) * c;
            row[2 * NQ + j] = (0.5 / b - 1.0) * m + dt * (0.5 * g / b - 1.0) * c;
            /* Wa: the accelerations' right-hand sides (no cancellation against the identities) */
            double k = K[i * NQ + j], *wa = row + NX + EC_N_ROLLER;
            wa[j] = -a0 * k;
            wa[NQ + j] = -a0 * c - k / (b * dt);
            wa[2 * NQ + j] = (g - 1.0) / (b * dt) * c - (0.5 / b - 1.0) * k;
        }
        for (int j = 0; j < EC_N_AERO; j++)
            row[EC_N_STATE + j] = tr->B_aero[i * EC_N_AERO + j];
        for (int j = 0; j < EC_N_ROLLER; j++) {
            row[EC_N_STATE + EC_N_AERO + j] = B_e[i * EC_N_ROLLER + j];
            row[NX + j] = i == EC_N_CAR + j ? 1.0 : 0.0;
        }
        for (int j = 0; j < EC_N_AERO; j++)
            row[NX + EC_N_ROLLER + EC_N_STATE + j] = a0 * tr->B_aero[i * EC_N_AERO + j];
        for (int j = 0; j < EC_N_ROLLER; j++)
            row[NX + EC_N_ROLLER + EC_N_STATE + EC_N_AERO + j] = a0 * B_e[i * EC_N_ROLLER + j];
    }
    int info = ec_solve(NQ, K_eff, rhs, NRHS, piv);
    if (info != 0)
        return info;
    /* T0 = [Tq; Tv; Ta], Y = [Yq; dt g a0 Yq; a0 Yq] */
    for (int i = 0; i < NQ; i++) {
        for (int j = 0; j < NX; j++) {
            double tq = rhs[i * NRHS + j];
            double ta = rhs[i * NRHS + NX + EC_N_ROLLER + j];
            double tv = sel(NQ + i, j) + dt * (1.0 - g) * sel(2 * NQ + i, j) + dt * g * ta;
            tr->T0[i * NX + j] = tq;
            tr->T0[(NQ + i) * NX + j] = tv;
            tr->T0[(2 * NQ + i) * NX + j] = ta;
        }
        for (int j = 0; j < EC_N_ROLLER; j++) {
            double yq = rhs[i * NRHS + NX + j];
            tr->Y[i * EC_N_ROLLER + j] = yq;
            tr->Y[(NQ + i) * EC_N_ROLLER + j] = dt * g * a0 * yq;
            tr->Y[(2 * NQ + i) * EC_N_ROLLER + j] = a0 * yq;
        }
    }
    double norm = 0.0;
    for (int i = 0; i < EC_N_ROLLER; i++) {
        double absrow[EC_N_ROLLER];
        for (int j = 0; j < EC_N_ROLLER; j++) {
            double v = tr->Y[(EC_N_CAR + i) * EC_N_ROLLER + j];
            tr->H_off[i * EC_N_ROLLER + j] = i == j ? v - v : v;
            absrow[j] = fabs(tr->H_off[i * EC_N_ROLLER + j]);
        }
        tr->h[i] = tr->Y[(EC_N_CAR + i) * EC_N_ROLLER + i];
        double s = ec_numpy_sum(EC_N_ROLLER, absrow);
        if (s > norm || i == 0)
            norm = s;
    }
    tr->H_off_norm = norm;
    /* T0d = [T0; D - T0_qr] with D = diag(gain) on the excitation columns */
    memcpy(tr->T0d, tr->T0, sizeof tr->T0);
    for (int i = 0; i < EC_N_ROLLER; i++)
        for (int j = 0; j < NX; j++) {
            double d = j == EC_N_STATE + EC_N_AERO + i ? tr->gain[i] : 0.0;
            tr->T0d[(EC_N_STATE + i) * NX + j] = d - tr->T0[(EC_N_CAR + i) * NX + j];
        }
    return 0;
}

void ec_transition_stiffness_factor(const ec_transition *tr, const double *k, double *c)
{
    for (int i = 0; i < EC_N_ROLLER; i++) {
        double D = k[i] - tr->k_ref[i];
        c[i] = D / (D * tr->h[i] + 1.0);
    }
}

int ec_transition_sweeps_for_norm2(const ec_transition *tr, double cc)
{
    double rho2 = cc * (tr->H_off_norm * tr->H_off_norm);
    if (rho2 == 0.0)
        return 0;
    if (rho2 >= 0.25)
        return -1;
    for (int s = 1; s < EC_MAX_SWEEPS; s++)
        if (rho2 <= ec_sweep_rho2(s))
            return s;
    return EC_MAX_SWEEPS;
}

int ec_transition_sweeps(const ec_transition *tr, const double *c)
{
    return ec_transition_sweeps_for_norm2(tr, ec_dot(EC_N_ROLLER, c, c));
}

double ec_transition_norm2_for_sweeps(const ec_transition *tr, int sweeps)
{
    return ec_sweep_rho2(sweeps) / (tr->H_off_norm * tr->H_off_norm);
}

void ec_transition_initial_state(const ec_transition *tr, const ec_matrices *model, const double *aero,
                                 const double *e, const double *k, double *X)
{
    double F[NQ];
    memset(X, 0, EC_N_STATE * sizeof *X);
    for (int i = 0; i < NQ; i++) {
        double s = 0.0;
        for (int j = 0; j < EC_N_AERO; j++)
            s += aero[j] * tr->B_aero[i * EC_N_AERO + j];
        F[i] = s;
    }
    for (int i = 0; i < EC_N_ROLLER; i++)
        F[EC_N_CAR + i] += tr->gain[i] * k[i] * e[i];
    for (int i = 0; i < NQ; i++)
        X[2 * NQ + i] = F[i] / model->M[i];
}
