/*
 * The 17-DOF car--roller model's matrices (components/model.py, ElevatorModel), both
 * printed variants: DOFs q = [x_cf, y_cf, theta_x, theta_y, theta_z, x1, y2, ..., x12].
 * Matrices are row-major 17 x 17 (a[i * EC_N_DOF + j]).
 */
#ifndef EC_MATRICES_H
#define EC_MATRICES_H

#define EC_N_CAR 5
#define EC_N_ROLLER 12
#define EC_N_DOF (EC_N_CAR + EC_N_ROLLER)
#define EC_N_AERO 5

/* components.params.ElevatorParams, fields in declaration order (SI units) */
typedef struct {
    double m_cf, J_x, J_y, J_z, m_g, k_s, c_gf, h_1, h_2, w_g, R_g, l_g, E_r, nu_r, F_pre;
} ec_params;

#define EC_N_PARAMS 15

/* ModelVariant as the FMU's Integer codes (0: potential / lagrangian, 1: printed) */
typedef struct {
    int excitation_signs;
    int matrices;
} ec_variant;

/* ElevatorModel: what the dynamics reads of it */
typedef struct {
    ec_params params;
    ec_variant variant;
    double excitation_signs[EC_N_ROLLER]; /* s_e: +1, or PRINTED_EXCITATION_SIGNS */
    double facing[EC_N_ROLLER];           /* s */
    double G[EC_N_ROLLER * EC_N_CAR];     /* attachment kinematics (12 x 5) */
    double M[EC_N_DOF];                   /* diagonal of the mass matrix */
    double C[EC_N_DOF * EC_N_DOF];        /* c_gf A^T A (printed entries for that variant) */
    double K_s[EC_N_DOF * EC_N_DOF];      /* k_s A^T A (printed entries for that variant) */
} ec_matrices;

/* AERO_DOF: the car DOF of each aero load F_hx, F_hy, M_pm, M_ym, M_rm */
extern const int ec_aero_dof[EC_N_AERO];

/* ElevatorModel(params, variant): the matrices */
void ec_matrices_init(ec_matrices *m, const ec_params *params, ec_variant variant);
/* ElevatorModel.K(k_c): K_s with k_c added to the roller diagonal (17 x 17) */
void ec_matrices_K(const ec_matrices *m, const double *k_c, double *K);
/* ElevatorModel.load(aero, k_c, e): F = B aero + P^T (k_c s_e e) (17) */
void ec_matrices_load(const ec_matrices *m, const double *aero, const double *k_c, const double *e, double *F);
/* ElevatorModel.compression(q, e): s (q_r - s_e e) (12) */
void ec_matrices_compression(const ec_matrices *m, const double *q, const double *e, double *out);
/* ElevatorModel._signed(e): s_e e (12; e itself for the potential signs) */
void ec_matrices_signed(const ec_matrices *m, const double *e, double *out);

#endif
