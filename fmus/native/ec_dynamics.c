/* The 17-DOF dynamics' linear modes on the FMU's path (ec_dynamics.h), as components/dynamics.py. */
#include "ec_dynamics.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "ec_linalg.h"
#include "ec_repr.h"

#define NC EC_N_CAR
#define NR EC_N_ROLLER
#define NQ EC_N_DOF
#define NS EC_N_STATE

static ec_dyn_code fail(char *message, size_t size, ec_dyn_code code, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    if (message != NULL && size > 0)
        vsnprintf(message, size, format, args);
    va_end(args);
    return code;
}

/* _LinearConstants: rho, sigma, L_k, the step's product map_y (transposed), -rho H_off, cc_one_sweep */
static void linear_constants(ec_dynamics *dyn)
{
    const ec_transition *tr = &dyn->tr;
    double A = ec_hertz_A(&dyn->law), L = dyn->st.log_c + 1.0;
    dyn->A = A;
    dyn->rho_max2 = 0.0;
    for (int i = 0; i < NR; i++) {
        double k_ref = tr->k_ref[i], h = tr->h[i];
        double a_n = k_ref, b_n = A - k_ref * L;
        double a_d = h * k_ref - 1.0, b_d = h * b_n + L;
        dyn->rho[i] = a_n / a_d;
        double r2 = dyn->rho[i] * dyn->rho[i];
        if (i == 0 || r2 > dyn->rho_max2)
            dyn->rho_max2 = r2;
        dyn->sigma_n[i] = exp(b_n / a_n);
        dyn->sigma_d[i] = exp(b_d / a_d);
        dyn->L_k[i] = L + log(dyn->sigma_n[i]);
    }
    /* T0's q and a rows on [X, u], and Y, stored by columns */
    memset(dyn->map_t, 0, sizeof dyn->map_t);
    for (int r = 0; r < 2 * NQ; r++) {
        const double *row = tr->T0 + (r < NQ ? r : NQ + r) * EC_N_XU;
        for (int j = 0; j < EC_N_XU; j++)
            dyn->map_t[j * EC_MAP_ROWS + r] = row[j];
    }
    memset(dyn->Y_t, 0, sizeof dyn->Y_t);
    for (int j = 0; j < NR; j++)
        for (int r = 0; r < NS; r++)
            dyn->Y_t[j * EC_Y_ROWS + r] = tr->Y[r * NR + j];
    for (int i = 0; i < NR; i++)
        for (int j = 0; j < NR; j++)
            dyn->Gm_t[j * NR + i] = -dyn->rho[i] * tr->H_off[i * NR + j];
    dyn->cc_one_sweep = ec_transition_norm2_for_sweeps(tr, 1) / dyn->rho_max2;
}

ec_dyn_code ec_dynamics_init(ec_dynamics *dyn, const ec_params *params, double dt, int stiffness_mode, double beta,
                             double gamma, ec_variant variant, char *message, size_t size)
{
    char why[EC_MESSAGE_MAX], text[40];
    memset(dyn, 0, sizeof *dyn);
    /* ElevatorDynamics.__init__'s order: the model, the contacts, the mode, the coefficients */
    ec_matrices_init(&dyn->model, params, variant);
    if (ec_contact_set_init(&dyn->contacts, params->E_r, params->nu_r, params->l_g, params->R_g, params->F_pre,
                            dyn->model.facing, why) != EC_OK)
        return fail(message, size, EC_DYN_BAD_PARAMETER, "ValueError: %s", why);
    if (stiffness_mode < 0 || stiffness_mode > 2)
        return fail(message, size, EC_DYN_BAD_PARAMETER,
                    "ValueError: stiffness_mode must be one of ('fixed', 'quasi_static', 'nonlinear') or 0..2, got %d",
                    stiffness_mode);
    dyn->mode = (ec_stiffness_mode)stiffness_mode;
    switch (ec_newmark_init(&dyn->coeffs, dt, beta, gamma)) {
    case -1:
        ec_repr_float(dt, text, sizeof text);
        return fail(message, size, EC_DYN_BAD_PARAMETER, "ValueError: dt must be > 0, got %s", text);
    case -2:
        ec_repr_float(beta, text, sizeof text);
        return fail(message, size, EC_DYN_BAD_PARAMETER, "ValueError: beta must be > 0 (implicit Newmark), got %s",
                    text);
    case -3:
        ec_repr_float(gamma, text, sizeof text);
        return fail(message, size, EC_DYN_BAD_PARAMETER, "ValueError: gamma must be >= 0, got %s", text);
    default:
        break;
    }
    if (dyn->mode == EC_MODE_NONLINEAR) { /* NewmarkStepper on M, C, K_s (no transition: built on first use) */
        double M[NQ * NQ] = {0};
        for (int i = 0; i < NQ; i++)
            M[i * (NQ + 1)] = dyn->model.M[i];
        if (ec_nonlinear_init(&dyn->nl, M, dyn->model.C, dyn->model.K_s, dt, beta, gamma, &dyn->contacts,
                              variant.excitation_signs == 1 ? dyn->model.excitation_signs : NULL, why) != EC_OK)
            return fail(message, size, EC_DYN_BAD_PARAMETER, "%s", why);
        return EC_DYN_OK;
    }
    dyn->law = dyn->contacts.law;
    dyn->F_pre = dyn->contacts.F_pre;
    dyn->delta0 = dyn->contacts.delta0;
    dyn->k_pre = dyn->contacts.k_pre;
    double k_ref[NR];
    for (int i = 0; i < NR; i++)
        k_ref[i] = dyn->k_pre;
    if (ec_transition_init(&dyn->tr, &dyn->model, &dyn->coeffs, k_ref) != 0)
        return fail(message, size, EC_DYN_BAD_PARAMETER, "LinAlgError: Singular matrix");
    switch (ec_statics_init(&dyn->st, &dyn->model, &dyn->law, dyn->F_pre)) {
    case 0:
        break;
    case -1:
        return fail(message, size, EC_DYN_BAD_PARAMETER,
                    "ValueError: CondensedStatics needs a diagonal roller block of K_s");
    default:
        return fail(message, size, EC_DYN_BAD_PARAMETER, "LinAlgError: Singular matrix");
    }
    linear_constants(dyn);
    ec_tracker_init(&dyn->tracker, &dyn->st, dyn->sigma_n, dyn->sigma_d,
                    pow(dyn->cc_one_sweep, 0.5) / EC_TRACKER_ACCEPT);
    return EC_DYN_OK;
}

void ec_repr_float(double x, char *out, size_t size)
{
    ec_text text = ec_text_start(out, size);
    ec_text_double(&text, x);
}

/* sweeps_for_norm2's ValueError for c.c = cc */
static ec_dyn_code too_large(const ec_dynamics *dyn, double cc, char *message, size_t size)
{
    return fail(message, size, EC_DYN_FAILED,
                "ValueError: contact stiffness change too large for the transition form (rho=%.3g)",
                sqrt(cc * (dyn->tr.H_off_norm * dyn->tr.H_off_norm)));
}

/* _set_stiffness(k) */
static ec_dyn_code set_stiffness(ec_dynamics *dyn, const double *k, char *message, size_t size)
{
    ec_dynamics_state *s = &dyn->s;
    if (s->has_c) /* the correction is in X0 already (the Python's X0 = X_map [y, d, X0]) */
        memset(s->y, 0, sizeof s->y);
    memcpy(s->k, k, sizeof s->k);
    s->has_k = 1;
    int equal = 1;
    for (int i = 0; i < NR; i++)
        equal &= s->k[i] == dyn->tr.k_ref[i];
    if (equal) {
        s->has_c = 0;
        s->sweeps = 0;
        return EC_DYN_OK;
    }
    double c[NR];
    ec_transition_stiffness_factor(&dyn->tr, s->k, c);
    s->sweeps = ec_transition_sweeps(&dyn->tr, c);
    if (s->sweeps < 0)
        return too_large(dyn, ec_dot(NR, c, c), message, size);
    for (int i = 0; i < NR; i++)
        s->c[i] = c[i] / dyn->rho[i];
    s->has_c = 1;
    return EC_DYN_OK;
}

/* _factor_from_tracker(): c / rho from the tracker's first iterate */
static ec_statics_code factor_from_tracker(ec_dynamics *dyn)
{
    ec_tracker *tracker = &dyn->tracker;
    ec_dynamics_state *s = &dyn->s;
    const double *logs = tracker->s.log_f + NR;
    for (int i = 0; i < NR; i++)
        tracker->s.spare[i] = logs[i] / logs[NR + i];
    s->has_k = 0;
    s->has_c = 1;
    if (ec_tracker_check2(tracker) <= dyn->cc_one_sweep) {
        s->sweeps = 1;
        memcpy(s->c, tracker->s.spare, sizeof s->c);
        return EC_STATICS_OK;
    }
    if (!ec_tracker_converged(tracker)) {
        ec_statics_code code = ec_tracker_refine(tracker, s->u);
        if (code != EC_STATICS_OK)
            return code;
        for (int i = 0; i < NR; i++)
            tracker->s.spare[i] = logs[i] / logs[NR + i];
    }
    memcpy(s->c, tracker->s.spare, sizeof s->c);
    double cc = ec_dot(NR, s->c, s->c);
    if (cc <= dyn->cc_one_sweep) {
        s->sweeps = 1;
    } else {
        s->sweeps = ec_transition_sweeps_for_norm2(&dyn->tr, cc * dyn->rho_max2);
        if (s->sweeps < 0)
            return EC_STATICS_NO_CONVERGENCE; /* the Python's ValueError: too large a change */
    }
    return EC_STATICS_OK;
}

/* _static_full(aero): the static equilibrium on the full model with the lift-off law (f = 0) */
static ec_dyn_code static_full(ec_dynamics *dyn, const double *aero, double *f, char *message, size_t size)
{
    ec_dynamics_state *s = &dyn->s;
    const double *K_s = dyn->model.K_s;
    double F[NQ], q[NQ], comp[NR], g[NR], k_t[NR], r[NQ], Kq[NQ], J[NQ * NQ], dq[NQ], zero[NR] = {0};
    char why[EC_MESSAGE_MAX];
    ec_matrices_load(&dyn->model, aero, zero, zero, F);
    for (int i = 0; i < NQ; i++)
        q[i] = 2.0 * s->q_static[i] - s->q_static_prev[i];
    for (int it = 0; it < 50; it++) {
        ec_matrices_compression(&dyn->model, q, zero, comp);
        if (ec_contact_set_restoring(&dyn->contacts, comp, g, k_t, f, why) != EC_OK)
            return fail(message, size, EC_DYN_FAILED, "ValueError: %s", why);
        ec_matvec(NQ, NQ, K_s, q, Kq);
        double big = 0.0;
        for (int i = 0; i < NQ; i++) {
            r[i] = F[i] - Kq[i];
            if (i >= NC)
                r[i] -= g[i - NC];
            if (!(fabs(r[i]) <= big))
                big = fabs(r[i]);
        }
        if (big <= 1e-9) {
            memcpy(s->q_static_prev, s->q_static, sizeof s->q_static);
            memcpy(s->q_static, q, sizeof q);
            return EC_DYN_OK;
        }
        memcpy(J, K_s, sizeof J);
        for (int i = 0; i < NR; i++)
            J[(NC + i) * (NQ + 1)] += k_t[i];
        if (ec_block_solve(NQ, NC, J, r, dq) != 0)
            return fail(message, size, EC_DYN_FAILED, "ZeroDivisionError: float division by zero");
        for (int i = 0; i < NQ; i++)
            q[i] = q[i] + dq[i];
    }
    char a[5][40];
    for (int j = 0; j < EC_N_AERO; j++)
        ec_repr_float(aero[j], a[j], sizeof a[j]);
    return fail(message, size, EC_DYN_FAILED, "RuntimeError: static contact equilibrium under aero loads "
                "[%s %s %s %s %s] did not converge", a[0], a[1], a[2], a[3], a[4]);
}

/* _restart_static(aero): solve from scratch; track from this solution while every contact holds
   (else k_c fixed here, the secant of the full model's forces) */
static ec_dyn_code restart_static(ec_dynamics *dyn, const double *aero, char *message, size_t size)
{
    double q[NC], f[NR], k[NR];
    char why[EC_MESSAGE_MAX];
    ec_statics_code code = ec_statics_solve(&dyn->st, aero, q, f, 50);
    if (code == EC_STATICS_OK) {
        code = ec_tracker_reset(&dyn->tracker, f);
        if (code == EC_STATICS_OK)
            code = factor_from_tracker(dyn);
        if (code == EC_STATICS_NO_CONVERGENCE) /* factor_from_tracker's too large a change */
            return too_large(dyn, ec_dot(NR, dyn->s.c, dyn->s.c) * dyn->rho_max2, message, size);
        if (code != EC_STATICS_OK)
            return fail(message, size, EC_DYN_FAILED, "%s", code == EC_STATICS_CONTACT_LOST
                        ? "ValueError: quasi-static contact lost" : "LinAlgError: Singular matrix");
        dyn->s.has_tracker = 1;
        return EC_DYN_OK;
    }
    if (code == EC_STATICS_NO_CONVERGENCE)
        return fail(message, size, EC_DYN_FAILED,
                    "RuntimeError: quasi-static contact equilibrium did not converge in 50 iterations");
    ec_dyn_code failed = static_full(dyn, aero, f, message, size); /* a contact is lost (or singular) */
    if (failed != EC_DYN_OK)
        return failed;
    dyn->s.has_tracker = 0;
    if (ec_contact_set_secant(&dyn->contacts, NR, f, k, why) != EC_OK)
        return fail(message, size, EC_DYN_FAILED, "ValueError: %s", why);
    return set_stiffness(dyn, k, message, size);
}

/* _quasi_static_factor(): k_c and the transition factor under the aero load in u */
static ec_dyn_code quasi_static_factor(ec_dynamics *dyn, char *message, size_t size)
{
    ec_dynamics_state *s = &dyn->s;
    if (s->has_tracker) {
        ec_tracker *tracker = &dyn->tracker;
        ec_statics_code code = ec_tracker_advance(tracker, s->u);
        if (code == EC_STATICS_OK) {
            const double *logs = tracker->s.log_f + NR;
            for (int i = 0; i < NR; i++)
                tracker->s.spare[i] = logs[i] / logs[NR + i];
            if (ec_tracker_check2(tracker) <= dyn->cc_one_sweep) {
                memcpy(s->c, tracker->s.spare, sizeof s->c);
                s->has_c = 1;
                s->has_k = 0;
                s->sweeps = 1;
                return EC_DYN_OK;
            }
            if (factor_from_tracker(dyn) == EC_STATICS_OK)
                return EC_DYN_OK;
        }
    }
    int same = s->has_aero_last;
    for (int j = 0; j < EC_N_AERO && same; j++)
        same = s->aero_last[j] == s->u[j];
    if (!same || s->has_tracker) {
        memcpy(s->aero_last, s->u, sizeof s->aero_last);
        s->has_aero_last = 1;
        double aero[EC_N_AERO];
        memcpy(aero, s->u, sizeof aero);
        return restart_static(dyn, aero, message, size);
    }
    return EC_DYN_OK;
}

size_t ec_dynamics_size(void) { return sizeof(ec_dynamics); }

void ec_dynamics_k_c(const ec_dynamics *dyn, double *k)
{
    if (dyn->mode == EC_MODE_NONLINEAR) {
        memcpy(k, dyn->s.nl_k, sizeof dyn->s.nl_k);
        return;
    }
    if (dyn->s.has_k) {
        memcpy(k, dyn->s.k, sizeof dyn->s.k);
        return;
    }
    const double *log_n = dyn->tracker.s.log_f + NR;
    for (int i = 0; i < NR; i++)
        k[i] = dyn->A / (dyn->L_k[i] - log_n[i]);
}

ec_dyn_code ec_dynamics_initialize(ec_dynamics *dyn, const double *loads, const double *e, double t0, char *message,
                                   size_t size)
{
    ec_dynamics_state *s = &dyn->s;
    double k_pre[NR], k[NR];
    memset(s, 0, sizeof *s);
    s->t0 = t0;
    s->started = 1;
    if (dyn->mode == EC_MODE_NONLINEAR) { /* at rest: q = v = 0, a from the loads at t0 */
        double F[NQ], zero[NR] = {0};
        char why[EC_MESSAGE_MAX];
        memcpy(s->u, loads, EC_N_AERO * sizeof *loads);
        memcpy(s->u + EC_N_AERO, e, NR * sizeof *e);
        ec_matrices_load(&dyn->model, loads, zero, e, F);
        if (ec_nonlinear_initial_acceleration(&dyn->nl, s->nl_q, s->nl_v, F, e, s->nl_a, why) != EC_OK
            || ec_nonlinear_contact(&dyn->nl, s->nl_q, e, s->nl_f, s->nl_k, why) != EC_OK)
            return fail(message, size, EC_DYN_FAILED, "%s", why);
        return EC_DYN_OK;
    }
    for (int i = 0; i < NR; i++)
        k_pre[i] = dyn->k_pre;
    ec_dyn_code code = set_stiffness(dyn, k_pre, message, size);
    if (code != EC_DYN_OK)
        return code;
    memcpy(s->u, loads, EC_N_AERO * sizeof *loads);
    memcpy(s->u + EC_N_AERO, e, NR * sizeof *e);
    if (dyn->mode == EC_MODE_QUASI_STATIC) {
        double aero[EC_N_AERO];
        memcpy(aero, loads, sizeof aero);
        if ((code = restart_static(dyn, aero, message, size)) != EC_DYN_OK)
            return code;
    }
    ec_dynamics_k_c(dyn, k);
    ec_transition_initial_state(&dyn->tr, &dyn->model, loads, e, k, s->X0);
    return EC_DYN_OK;
}

/* the step's X0 (before the correction) and d from [X, u] */
static void step_product(ec_dynamics *dyn)
{
    ec_dynamics_state *s = &dyn->s;
    const ec_newmark *nm = &dyn->coeffs;
    double qa[EC_MAP_ROWS], col[EC_N_XU];
    memcpy(col, s->X0, sizeof s->X0);
    memcpy(col + NS, s->u, sizeof s->u);
    ec_matvec_columns(EC_MAP_ROWS, EC_N_XU, dyn->map_t, col, 0, qa);
    double cv = nm->dt * (1.0 - nm->gamma), ca = nm->dt * nm->gamma;
    for (int i = 0; i < NQ; i++) {
        s->X0[i] = qa[i];
        s->X0[NQ + i] = col[NQ + i] + cv * col[2 * NQ + i] + ca * qa[NQ + i];
        s->X0[2 * NQ + i] = qa[NQ + i];
    }
    const double *e = s->u + EC_N_AERO;
    for (int i = 0; i < NR; i++)
        s->d[i] = dyn->rho[i] * (dyn->tr.gain[i] * e[i] - qa[NC + i]);
}

ec_dyn_code ec_dynamics_advance(ec_dynamics *dyn, const double *u, char *message, size_t size)
{
    ec_dynamics_state *s = &dyn->s;
    memcpy(s->u, u, sizeof s->u);
    if (dyn->mode == EC_MODE_NONLINEAR) {
        double F[NQ], zero[NR] = {0};
        const double *e = s->u + EC_N_AERO;
        char why[EC_MESSAGE_MAX];
        int iterations;
        ec_matrices_load(&dyn->model, s->u, zero, e, F);
        if (ec_nonlinear_step(&dyn->nl, s->n, s->nl_q, s->nl_v, s->nl_a, F, e, s->nl_q, s->nl_v, s->nl_a,
                              &iterations, why) != EC_OK
            || ec_nonlinear_contact(&dyn->nl, s->nl_q, e, s->nl_f, s->nl_k, why) != EC_OK)
            return fail(message, size, EC_DYN_FAILED, "%s", why);
        s->n++;
        return EC_DYN_OK;
    }
    if (dyn->mode == EC_MODE_QUASI_STATIC) {
        ec_dyn_code code = quasi_static_factor(dyn, message, size);
        if (code != EC_DYN_OK)
            return code;
    }
    step_product(dyn);
    if (s->has_c) { /* the roller correction y, applied: X = X0 + Y y */
        double hy[NR], corr[EC_Y_ROWS];
        for (int i = 0; i < NR; i++)
            s->y[i] = s->c[i] * s->d[i];
        for (int k = 0; k < s->sweeps; k++) { /* y <- c (d - rho H_off y) */
            ec_matvec_columns(NR, NR, dyn->Gm_t, s->y, 0, hy);
            for (int i = 0; i < NR; i++)
                hy[i] += s->d[i];
            for (int i = 0; i < NR; i++)
                s->y[i] = s->c[i] * hy[i];
        }
        ec_matvec_columns(EC_Y_ROWS, NR, dyn->Y_t, s->y, 0, corr);
        for (int i = 0; i < NS; i++)
            s->X0[i] += corr[i];
    }
    s->n++;
    return EC_DYN_OK;
}

void ec_dynamics_outputs(const ec_dynamics *dyn, double *out)
{
    const ec_dynamics_state *s = &dyn->s;
    double k[NR], se[NR];
    const double *X = s->X0;
    if (dyn->mode == EC_MODE_NONLINEAR) {
        memcpy(out, s->nl_a, NC * sizeof *out);
        memcpy(out + NC, s->nl_q, NC * sizeof *out);
        memcpy(out + 2 * NC, s->nl_f, NR * sizeof *out);
        memcpy(out + 2 * NC + NR, s->nl_k, NR * sizeof *out);
        return;
    }
    memcpy(out, X + 2 * NQ, NC * sizeof *out);
    memcpy(out + NC, X, NC * sizeof *out);
    ec_dynamics_k_c(dyn, k);
    ec_matrices_signed(&dyn->model, s->u + EC_N_AERO, se);
    for (int i = 0; i < NR; i++) {
        out[2 * NC + i] = dyn->F_pre + k[i] * (dyn->model.facing[i] * (X[NC + i] - se[i]));
        out[2 * NC + NR + i] = k[i];
    }
}
