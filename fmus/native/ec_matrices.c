/* The 17-DOF model's matrices (ec_matrices.h), as components/model.py builds them. */
#include "ec_matrices.h"

#include <string.h>

const int ec_aero_dof[EC_N_AERO] = {0, 1, 3, 4, 2};

/* ROLLERS: direction (1 = x), level (1 = top), rail side, facing */
static const int roller_x[EC_N_ROLLER] = {1, 0, 1, 1, 0, 1, 1, 0, 1, 1, 0, 1};
static const int roller_top[EC_N_ROLLER] = {1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0};
static const int roller_side[EC_N_ROLLER] = {+1, +1, +1, -1, -1, -1, +1, +1, +1, -1, -1, -1};
static const int roller_facing[EC_N_ROLLER] = {-1, +1, +1, -1, -1, +1, +1, +1, -1, +1, -1, -1};
static const double printed_signs[EC_N_ROLLER] = {-1, +1, -1, +1, -1, -1, +1, +1, -1, +1, -1, -1};

/* attachment_row: G_i (5) */
static void attachment_row(int i, const ec_params *p, double *row)
{
    double h = roller_top[i] ? p->h_1 : -p->h_2;
    memset(row, 0, EC_N_CAR * sizeof *row);
    if (roller_x[i]) {
        row[0] = 1.0;
        row[3] = h;
        row[4] = roller_side[i] * p->w_g;
    } else {
        row[1] = 1.0;
        row[2] = h;
    }
}

/* _AtA: A^T A summed over the rollers in order (symmetric by construction) */
static void ata(const ec_matrices *m, double *out)
{
    double A[EC_N_ROLLER * EC_N_DOF] = {0};
    for (int r = 0; r < EC_N_ROLLER; r++) {
        memcpy(A + r * EC_N_DOF, m->G + r * EC_N_CAR, EC_N_CAR * sizeof(double));
        A[r * EC_N_DOF + EC_N_CAR + r] = -1.0;
    }
    for (int i = 0; i < EC_N_DOF; i++)
        for (int j = 0; j < EC_N_DOF; j++) {
            double s = 0.0;
            for (int r = 0; r < EC_N_ROLLER; r++)
                s += A[r * EC_N_DOF + i] * A[r * EC_N_DOF + j];
            out[i * EC_N_DOF + j] = s;
        }
}

void ec_matrices_init(ec_matrices *m, const ec_params *params, ec_variant variant)
{
    const ec_params *p = &m->params;
    double AtA[EC_N_DOF * EC_N_DOF];
    memset(m, 0, sizeof *m);
    m->params = *params;
    m->variant = variant;
    for (int i = 0; i < EC_N_ROLLER; i++) {
        m->excitation_signs[i] = variant.excitation_signs == 1 ? printed_signs[i] : 1.0;
        m->facing[i] = roller_facing[i];
        attachment_row(i, p, m->G + i * EC_N_CAR);
    }
    m->M[0] = p->m_cf;
    m->M[1] = p->m_cf;
    m->M[2] = p->J_x;
    m->M[3] = p->J_y;
    m->M[4] = p->J_z;
    for (int i = EC_N_CAR; i < EC_N_DOF; i++)
        m->M[i] = p->m_g;
    ata(m, AtA);
    for (int i = 0; i < EC_N_DOF * EC_N_DOF; i++) {
        m->C[i] = p->c_gf * AtA[i];
        m->K_s[i] = p->k_s * AtA[i];
    }
    if (variant.matrices == 1) { /* printed_typos */
        const int theta_z = 4, y_cf = 1, x12 = EC_N_CAR + 11;
        m->K_s[y_cf * EC_N_DOF + theta_z] = -p->k_s;
        m->K_s[theta_z * EC_N_DOF + theta_z] = 8 * p->k_s * p->w_g;
        m->C[theta_z * EC_N_DOF + theta_z] = 8 * p->c_gf * p->w_g;
        m->C[theta_z * EC_N_DOF + x12] = -p->c_gf * p->w_g;
        m->C[x12 * EC_N_DOF + theta_z] = -p->c_gf * p->w_g;
    }
}

void ec_matrices_K(const ec_matrices *m, const double *k_c, double *K)
{
    memcpy(K, m->K_s, sizeof m->K_s);
    for (int i = 0; i < EC_N_ROLLER; i++)
        K[(EC_N_CAR + i) * (EC_N_DOF + 1)] += k_c[i];
}

void ec_matrices_signed(const ec_matrices *m, const double *e, double *out)
{
    for (int i = 0; i < EC_N_ROLLER; i++)
        out[i] = m->variant.excitation_signs == 1 ? m->excitation_signs[i] * e[i] : e[i];
}

void ec_matrices_load(const ec_matrices *m, const double *aero, const double *k_c, const double *e, double *F)
{
    double se[EC_N_ROLLER];
    memset(F, 0, EC_N_DOF * sizeof *F);
    for (int j = 0; j < EC_N_AERO; j++)
        F[ec_aero_dof[j]] = aero[j];
    ec_matrices_signed(m, e, se);
    for (int i = 0; i < EC_N_ROLLER; i++)
        F[EC_N_CAR + i] = k_c[i] * se[i];
}

void ec_matrices_compression(const ec_matrices *m, const double *q, const double *e, double *out)
{
    double se[EC_N_ROLLER];
    ec_matrices_signed(m, e, se);
    for (int i = 0; i < EC_N_ROLLER; i++)
        out[i] = m->facing[i] * (q[EC_N_CAR + i] - se[i]);
}
