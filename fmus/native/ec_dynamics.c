/* The 17-DOF dynamics' linear modes on the FMU's path (ec_dynamics.h), as components/dynamics.py. */
#include "ec_dynamics.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ec_linalg.h"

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
    double map[(NS + NR) * EC_N_XU];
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
    /* map = [rho T0d_d; T0]: [d, X0] of the next step from [X, u] */
    for (int i = 0; i < NR; i++)
        for (int j = 0; j < EC_N_XU; j++)
            map[i * EC_N_XU + j] = dyn->rho[i] * tr->T0d[(NS + i) * EC_N_XU + j];
    memcpy(map + NR * EC_N_XU, tr->T0, sizeof tr->T0);
    /* map_y = [map[:, :51] @ Y, (0), map], stored by columns */
    memset(dyn->map_t, 0, sizeof dyn->map_t);
    for (int i = 0; i < NS + NR; i++) {
        for (int j = 0; j < NR; j++) {
            double s = 0.0;
            for (int k = 0; k < NS; k++)
                s += map[i * EC_N_XU + k] * tr->Y[k * NR + j];
            dyn->map_t[j * EC_MAP_ROWS + i] = s;
        }
        for (int j = 0; j < EC_N_XU; j++)
            dyn->map_t[(NR + j) * EC_MAP_ROWS + i] = map[i * EC_N_XU + j];
    }
    for (int i = 0; i < NR; i++)
        for (int j = 0; j < NR; j++)
            dyn->Gm[i * NR + j] = -dyn->rho[i] * tr->H_off[i * NR + j];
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
    if (stiffness_mode == EC_MODE_NONLINEAR)
        return fail(message, size, EC_DYN_BAD_PARAMETER,
                    "StepError: stiffness_mode 2 (nonlinear) is not in this build of the native FMU yet");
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

/* Python's repr() of a float: the shortest %.Ng that reads back, in repr's notation */
void ec_repr_float(double x, char *out, size_t size)
{
    char g[40], mant[40];
    if (x != x) {
        snprintf(out, size, "nan");
        return;
    }
    if (x == HUGE_VAL || x == -HUGE_VAL) {
        snprintf(out, size, x > 0 ? "inf" : "-inf");
        return;
    }
    int p = 1;
    for (; p < 17; p++) {
        snprintf(g, sizeof g, "%.*e", p - 1, x);
        if (strtod(g, NULL) == x)
            break;
    }
    snprintf(g, sizeof g, "%.*e", p - 1, x); /* [-]d.ddde[+-]XX */
    char *e = strchr(g, 'e');
    int exponent = atoi(e + 1), n = 0, negative = g[0] == '-';
    for (const char *c = g + negative; c < e; c++)
        if (*c != '.')
            mant[n++] = *c;
    while (n > 1 && mant[n - 1] == '0')
        n--;
    mant[n] = '\0';
    const char *sign = negative ? "-" : "";
    if (exponent < -4 || exponent >= 16)
        snprintf(out, size, "%s%c%s%s%se%c%02d", sign, mant[0], n > 1 ? "." : "", mant + 1, "",
                 exponent < 0 ? '-' : '+', exponent < 0 ? -exponent : exponent);
    else if (exponent < 0)
        snprintf(out, size, "%s0.%.*s%s", sign, -exponent - 1, "0000", mant);
    else if (n <= exponent + 1)
        snprintf(out, size, "%s%s%.*s.0", sign, mant, exponent + 1 - n, "0000000000000000");
    else
        snprintf(out, size, "%s%.*s.%s", sign, exponent + 1, mant, mant + exponent + 1);
}

/* X = X0 + Y y (X_map @ [y, d, X0]), row i */
static double state_entry(const ec_dynamics *dyn, int i)
{
    const double *Yi = dyn->tr.Y + i * NR;
    double s = 0.0;
    for (int j = 0; j < NR; j++)
        s += Yi[j] * dyn->s.y[j];
    return s + dyn->s.X0[i];
}

/* _set_stiffness(k) */
static ec_dyn_code set_stiffness(ec_dynamics *dyn, const double *k, char *message, size_t size)
{
    ec_dynamics_state *s = &dyn->s;
    if (s->has_c) { /* apply the pending correction: X0 = X, y = 0 */
        double X[NS];
        for (int i = 0; i < NS; i++)
            X[i] = state_entry(dyn, i);
        memcpy(s->X0, X, sizeof X);
        memset(s->y, 0, sizeof s->y);
    }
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
        return fail(message, size, EC_DYN_FAILED, "contact stiffness change too large for the transition form");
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

/* _restart_static(aero): solve from scratch and track from there */
static ec_dyn_code restart_static(ec_dynamics *dyn, const double *aero, char *message, size_t size)
{
    double q[NC], f[NR];
    ec_statics_code code = ec_statics_solve(&dyn->st, aero, q, f, 50);
    if (code == EC_STATICS_OK) {
        code = ec_tracker_reset(&dyn->tracker, f);
        if (code == EC_STATICS_OK)
            code = factor_from_tracker(dyn);
        if (code == EC_STATICS_OK) {
            dyn->s.has_tracker = 1;
            return EC_DYN_OK;
        }
    }
    dyn->s.has_tracker = 0;
    return fail(message, size, EC_DYN_FAILED,
                "quasi-static contact lost (a contact force left (0, force_limit)) or no convergence (code %d): "
                "the full-model fallback is not in this build yet", (int)code);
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

/* [d, X0] = map_y @ [y, X0, u] in column order (each row summed over its columns in ascending order) */
static void step_product(ec_dynamics *dyn, int with_y)
{
    ec_dynamics_state *s = &dyn->s;
    double acc[EC_MAP_ROWS] = {0}, col[EC_MAP_COLS];
    int j0 = with_y ? 0 : NR;
    memcpy(col, s->y, sizeof s->y);
    memcpy(col + NR, s->X0, sizeof s->X0);
    memcpy(col + NR + NS, s->u, sizeof s->u);
    for (int j = j0; j < EC_MAP_COLS; j++) {
        const double *a = dyn->map_t + j * EC_MAP_ROWS;
        double x = col[j];
        for (int i = 0; i < EC_MAP_ROWS; i++)
            acc[i] += a[i] * x;
    }
    memcpy(s->d, acc, sizeof s->d);
    memcpy(s->X0, acc + NR, sizeof s->X0);
}

ec_dyn_code ec_dynamics_advance(ec_dynamics *dyn, const double *u, char *message, size_t size)
{
    ec_dynamics_state *s = &dyn->s;
    memcpy(s->u, u, sizeof s->u);
    if (dyn->mode == EC_MODE_QUASI_STATIC) {
        ec_dyn_code code = quasi_static_factor(dyn, message, size);
        if (code != EC_DYN_OK)
            return code;
    }
    if (!s->has_c) {
        step_product(dyn, 0);
    } else { /* the roller correction y */
        double hy[NR];
        step_product(dyn, 1);
        for (int i = 0; i < NR; i++)
            s->y[i] = s->c[i] * s->d[i];
        for (int k = 0; k < s->sweeps; k++) {
            for (int i = 0; i < NR; i++) {
                double acc = 0.0;
                for (int j = 0; j < NR; j++)
                    acc += dyn->Gm[i * NR + j] * s->y[j];
                hy[i] = acc + s->d[i];
            }
            for (int i = 0; i < NR; i++)
                s->y[i] = s->c[i] * hy[i];
        }
    }
    s->n++;
    return EC_DYN_OK;
}

void ec_dynamics_outputs(const ec_dynamics *dyn, double *out)
{
    const ec_dynamics_state *s = &dyn->s;
    double k[NR], se[NR];
    for (int i = 0; i < NC; i++) {
        out[i] = s->has_c ? state_entry(dyn, 2 * NQ + i) : s->X0[2 * NQ + i];
        out[NC + i] = s->has_c ? state_entry(dyn, i) : s->X0[i];
    }
    ec_dynamics_k_c(dyn, k);
    ec_matrices_signed(&dyn->model, s->u + EC_N_AERO, se);
    for (int i = 0; i < NR; i++) {
        double q_r = s->has_c ? state_entry(dyn, NC + i) : s->X0[NC + i];
        out[2 * NC + i] = dyn->F_pre + k[i] * (dyn->model.facing[i] * (q_r - se[i]));
        out[2 * NC + NR + i] = k[i];
    }
}
