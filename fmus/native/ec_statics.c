/* Condensed quasi-static contact equilibrium and its tracker (ec_statics.h), as components/statics.py. */
#include "ec_statics.h"

#include <math.h>
#include <string.h>

#include "ec_linalg.h"

#define NC EC_N_CAR
#define NR EC_N_ROLLER
#define NQ EC_N_DOF

static const double SMALL_CORRECTION = 1e-4;

int ec_statics_init(ec_statics *st, const ec_matrices *model, const ec_hertz *law, double F_pre)
{
    const double *K = model->K_s;
    double T[NR * NC], J0[NC * NC], w1[NR];
    size_t piv[NC];
    for (int i = 0; i < NR; i++)
        for (int j = 0; j < NR; j++)
            if (i != j && K[(NC + i) * NQ + NC + j] != 0.0)
                return -1;
    for (int i = 0; i < NR; i++) {
        st->s[i] = model->facing[i];
        st->K_rr_inv[i] = 1.0 / K[(NC + i) * NQ + NC + i];
    }
    for (int i = 0; i < NR; i++)
        for (int j = 0; j < NC; j++) {
            st->Gs[i * NC + j] = (st->s[i] * st->K_rr_inv[i]) * K[(NC + i) * NQ + j];
            T[i * NC + j] = st->K_rr_inv[i] * K[(NC + i) * NQ + j];
        }
    for (int i = 0; i < NC; i++)
        for (int j = 0; j < NC; j++) {
            double s = 0.0;
            for (int r = 0; r < NR; r++)
                s += K[i * NQ + NC + r] * T[r * NC + j];
            st->S0[i * NC + j] = K[i * NQ + j] - s;
        }
    memset(st->B_c, 0, sizeof st->B_c);
    for (int j = 0; j < EC_N_AERO; j++)
        st->B_c[ec_aero_dof[j] * EC_N_AERO + j] = 1.0;
    st->F_pre = F_pre;
    st->inv_A = 1.0 / ec_hertz_A(law);
    st->force_limit = ec_hertz_force_limit(law);
    st->log_c = log(st->force_limit);
    double k_t;
    if (ec_hertz_deflection(law, 1, &F_pre, &st->delta0, NULL) != EC_OK
        || ec_hertz_tangent_stiffness(law, 1, &F_pre, &k_t, NULL) != EC_OK)
        return -2;
    for (int i = 0; i < NR; i++)
        w1[i] = 1.0 / k_t + st->K_rr_inv[i];
    for (int i = 0; i < NC; i++)
        for (int j = 0; j < NC; j++) {
            double s = 0.0;
            for (int r = 0; r < NR; r++)
                s += st->Gs[r * NC + i] * (st->Gs[r * NC + j] / w1[r]);
            J0[i * NC + j] = st->S0[i * NC + j] + s;
        }
    memcpy(st->lin_q, st->B_c, sizeof st->lin_q);
    if (ec_solve(NC, J0, st->lin_q, EC_N_AERO, piv) != 0)
        return EC_STATICS_SINGULAR;
    for (int r = 0; r < NR; r++)
        for (int j = 0; j < EC_N_AERO; j++) {
            double s = 0.0;
            for (int i = 0; i < NC; i++)
                s += st->Gs[r * NC + i] * st->lin_q[i * EC_N_AERO + j];
            st->lin_f[r * EC_N_AERO + j] = -s / w1[r];
        }
    for (int i = 0; i < NR; i++)
        st->r2_const[i] = st->delta0 + st->F_pre * st->K_rr_inv[i];
    for (int j = 0; j < NC; j++) {
        double s = 0.0; /* Gs.sum(axis=0): the rows added in order */
        for (int r = 0; r < NR; r++)
            s += st->Gs[r * NC + j];
        st->r1_const[j] = st->F_pre * s;
    }
    return 0;
}

void ec_statics_initial_guess(const ec_statics *st, const double *aero, double *q, double *f)
{
    for (int i = 0; i < NC; i++)
        q[i] = ec_dot(EC_N_AERO, st->lin_q + i * EC_N_AERO, aero);
    for (int r = 0; r < NR; r++)
        f[r] = st->F_pre + ec_dot(EC_N_AERO, st->lin_f + r * EC_N_AERO, aero);
}

ec_statics_code ec_statics_newton_step(const ec_statics *st, const double *aero, double *q, double *f, double *size)
{
    double r2[NR], winv[NR], r1[NC], J[NC * NC], rhs[NC], L;
    for (int r = 0; r < NR; r++) {
        L = st->log_c - log(f[r]);
        double qg = ec_dot(NC, q, st->Gs + r * NC);
        r2[r] = f[r] * st->inv_A * (1.0 + L) - st->delta0 + (f[r] - st->F_pre) * st->K_rr_inv[r] + qg;
        winv[r] = 1.0 / (L * st->inv_A + st->K_rr_inv[r]);
    }
    for (int i = 0; i < NC; i++) {
        double ab = ec_dot(EC_N_AERO, aero, st->B_c + i * EC_N_AERO), qs = ec_dot(NC, q, st->S0 + i * NC), fg = 0.0;
        for (int r = 0; r < NR; r++)
            fg += (f[r] - st->F_pre) * st->Gs[r * NC + i];
        r1[i] = ab - qs + fg;
    }
    for (int i = 0; i < NC; i++)
        for (int j = 0; j < NC; j++) {
            double s = 0.0;
            for (int r = 0; r < NR; r++)
                s += winv[r] * (st->Gs[r * NC + i] * st->Gs[r * NC + j]);
            J[i * NC + j] = st->S0[i * NC + j] + s;
        }
    for (int i = 0; i < NC; i++) {
        double s = 0.0;
        for (int r = 0; r < NR; r++)
            s += (r2[r] * winv[r]) * st->Gs[r * NC + i];
        rhs[i] = r1[i] - s;
    }
    if (ec_cholesky_solve(NC, J, rhs) != 0)
        return EC_STATICS_SINGULAR;
    double big = 0.0;
    for (int r = 0; r < NR; r++) {
        double df = -(r2[r] + ec_dot(NC, rhs, st->Gs + r * NC)) * winv[r];
        if (fabs(df) > big || big != big)
            big = fabs(df);
        f[r] += df;
    }
    for (int i = 0; i < NC; i++) {
        if (fabs(r1[i]) > big || big != big)
            big = fabs(r1[i]);
        q[i] += rhs[i];
    }
    *size = big;
    return EC_STATICS_OK;
}

static int outside(const ec_statics *st, const double *f)
{
    for (int r = 0; r < NR; r++)
        if (!(f[r] > 0.0) || !(f[r] < st->force_limit))
            return 1;
    return 0;
}

ec_statics_code ec_statics_solve(const ec_statics *st, const double *aero, double *q, double *f, int max_iter)
{
    double size;
    ec_statics_initial_guess(st, aero, q, f);
    for (int it = 0; it < max_iter; it++) {
        if (outside(st, f))
            return EC_STATICS_CONTACT_LOST;
        ec_statics_code code = ec_statics_newton_step(st, aero, q, f, &size);
        if (code != EC_STATICS_OK)
            return code;
        if (size <= SMALL_CORRECTION) {
            code = ec_statics_newton_step(st, aero, q, f, &size);
            if (code != EC_STATICS_OK)
                return code;
            for (int r = 0; r < NR; r++)
                if (!(f[r] > 0.0))
                    return EC_STATICS_CONTACT_LOST;
            return EC_STATICS_OK;
        }
    }
    return EC_STATICS_NO_CONVERGENCE;
}

/* ---------------------------------------------------------------------------- StaticTracker */

void ec_tracker_init(ec_tracker *tr, const ec_statics *st, const double *scale_n, const double *scale_d,
                     double weight)
{
    memset(tr, 0, sizeof *tr);
    tr->st = st;
    for (int i = 0; i < NC; i++)
        for (int j = 0; j < NC; j++)
            tr->lin[i * NQ + j] = -st->S0[i * NC + j];
    for (int r = 0; r < NR; r++) {
        for (int j = 0; j < NC; j++) {
            tr->lin[j * NQ + NC + r] = st->Gs[r * NC + j];
            tr->lin[(NC + r) * NQ + j] = st->Gs[r * NC + j];
        }
        tr->lin[(NC + r) * NQ + NC + r] = st->inv_A * (1.0 + st->log_c) + st->K_rr_inv[r];
    }
    for (int i = 0; i < NC; i++)
        tr->b0[i] = -st->r1_const[i];
    for (int r = 0; r < NR; r++)
        tr->b0[NC + r] = -st->r2_const[r];
    memcpy(tr->scales[0], scale_n, sizeof tr->scales[0]);
    memcpy(tr->scales[1], scale_d, sizeof tr->scales[1]);
    tr->weight = weight;
    tr->accept2 = pow(weight * EC_TRACKER_ACCEPT, 2.0);
}

/* _refresh(f): the chord map with the Jacobian at f */
static ec_statics_code refresh(ec_tracker *tr, const double *f)
{
    const ec_statics *st = tr->st;
    double J[NQ * NQ], Jinv[NQ * NQ];
    size_t piv[NQ];
    memcpy(J, tr->lin, sizeof J);
    for (int r = 0; r < NR; r++)
        J[(NC + r) * NQ + NC + r] -= st->inv_A * (1.0 + log(f[r]));
    if (ec_inverse(NQ, J, Jinv, piv) != 0)
        return EC_STATICS_SINGULAR;
    double *Pt = tr->s.Pt; /* column c of [aero, 1, f ln f, f] at Pt[c * 12] */
    const int aero = 0, one = EC_N_AERO, flnf = EC_N_AERO + 1, fcol = EC_N_AERO + 1 + NR;
    for (int r = 0; r < NR; r++) {
        const double *Ji = Jinv + (NC + r) * NQ;
        for (int j = 0; j < NR; j++) { /* eye - Jinv @ lin, and Jinv @ N */
            double s = 0.0;
            for (int k = 0; k < NQ; k++)
                s += Ji[k] * tr->lin[k * NQ + NC + j];
            Pt[(fcol + j) * NR + r] = (r == j ? 1.0 : 0.0) - s;
            Pt[(flnf + j) * NR + r] = Ji[NC + j] * st->inv_A;
        }
        for (int j = 0; j < EC_N_AERO; j++) /* -Jinv @ b_aero: b_aero picks the aero DOFs */
            Pt[(aero + j) * NR + r] = -Ji[ec_aero_dof[j]];
        Pt[one * NR + r] = -ec_dot(NQ, Ji, tr->b0);
    }
    return EC_STATICS_OK;
}

static double min12(const double *x)
{
    double m = x[0];
    for (int i = 1; i < NR; i++)
        if (x[i] < m || x[i] != x[i])
            m = x[i];
    return m;
}

/* ln [f_guess, s_1 f, s_2 f] and the next g = f_guess ln f_guess */
static void logarithms(ec_tracker_state *s)
{
    for (int r = 0; r < NR; r++) {
        s->log_f[r] = log(s->f_guess[r]);
        for (int k = 0; k < EC_TRACKER_SCALES; k++)
            s->log_f[(1 + k) * NR + r] = log(s->scaled[k][r]);
        s->g[r] = s->f_guess[r] * s->log_f[r];
    }
}

/* _finish(): the logarithms and the next g */
static ec_statics_code finish(ec_tracker *tr)
{
    ec_tracker_state *s = &tr->s;
    double lo = min12(s->f_guess);
    for (int k = 0; k < EC_TRACKER_SCALES; k++)
        if (min12(s->scaled[k]) < lo)
            lo = min12(s->scaled[k]);
    if (!(lo > 0.0) || !(min12(s->f) > 0.0)) {
        if (!(min12(s->f) > 0.0))
            return EC_STATICS_CONTACT_LOST;
        memcpy(s->f_guess, s->f, sizeof s->f); /* near lift-off: no extrapolation across f = 0 */
    }
    logarithms(s);
    return EC_STATICS_OK;
}

ec_statics_code ec_tracker_reset(ec_tracker *tr, const double *f)
{
    ec_tracker_state *s = &tr->s;
    memcpy(s->f3, f, sizeof s->f3);
    memcpy(s->f2, f, sizeof s->f2);
    memcpy(s->f, f, sizeof s->f);
    memcpy(s->f_guess, f, sizeof s->f_guess);
    for (int k = 0; k < EC_TRACKER_SCALES; k++)
        for (int r = 0; r < NR; r++)
            s->scaled[k][r] = tr->scales[k][r] * f[r];
    memset(s->wd, 0, sizeof s->wd);
    ec_statics_code code = refresh(tr, f);
    return code != EC_STATICS_OK ? code : finish(tr);
}

/* new = P @ [f, g, aero, 1] (the chord iterate), summed as the buffer's columns: aero, 1, g, f */
static void chord(const double *Pt, const double *f, const double *g, const double *aero, double *out)
{
    double x[EC_N_CHORD];
    memcpy(x, aero, EC_N_AERO * sizeof *x);
    x[EC_N_AERO] = 1.0;
    memcpy(x + EC_N_AERO + 1, g, NR * sizeof *x);
    memcpy(x + EC_N_AERO + 1 + NR, f, NR * sizeof *x);
    ec_matvec_columns(NR, EC_N_CHORD, Pt, x, 0, out);
}

ec_statics_code ec_tracker_advance(ec_tracker *tr, const double *aero)
{
    ec_tracker_state *s = &tr->s;
    double fn[NR];
    chord(s->Pt, s->f_guess, s->g, aero, fn);
    for (int r = 0; r < NR; r++) {
        double f3 = s->f2[r], f2 = s->f[r];
        double guess = 4.0 * fn[r] - 6.0 * f2 + 4.0 * f3 - s->f3[r];
        s->wd[r] = tr->weight * fn[r] - tr->weight * s->f_guess[r];
        s->f3[r] = f3;
        s->f2[r] = f2;
        s->f[r] = fn[r];
        s->f_guess[r] = guess;
        s->g[r] = 0.0;
        for (int k = 0; k < EC_TRACKER_SCALES; k++)
            s->scaled[k][r] = tr->scales[k][r] * fn[r];
    }
    if (!(min12(s->f_guess) > 0.0) || !(min12(s->scaled[0]) > 0.0))
        return finish(tr); /* raises or drops the extrapolation */
    logarithms(s);
    return EC_STATICS_OK;
}

int ec_tracker_converged(const ec_tracker *tr) { return ec_dot(NR, tr->s.wd, tr->s.wd) <= tr->accept2; }

double ec_tracker_check2(const ec_tracker *tr)
{
    return ec_dot(NR, tr->s.wd, tr->s.wd) + ec_dot(NR, tr->s.spare, tr->s.spare);
}

/* _iterate(): more chord iterations with the Jacobian at the step's first iterate */
static ec_statics_code iterate(ec_tracker *tr, const double *aero, int max_iter)
{
    ec_tracker_state *s = &tr->s;
    double f[NR], fl[NR], fn[NR];
    ec_statics_code code;
    int it;
    memcpy(f, s->f, sizeof f);
    if (min12(f) > 0.0 && (code = refresh(tr, f)) != EC_STATICS_OK)
        return code;
    for (it = 1; it < max_iter; it++) {
        if (!(min12(f) > 0.0))
            return EC_STATICS_CONTACT_LOST;
        for (int r = 0; r < NR; r++)
            fl[r] = f[r] * log(f[r]);
        chord(s->Pt, f, fl, aero, fn);
        double dd = 0.0;
        for (int r = 0; r < NR; r++) {
            double d = fn[r] - f[r];
            dd += d * d;
            f[r] = fn[r];
        }
        if (dd <= EC_TRACKER_ACCEPT * EC_TRACKER_ACCEPT)
            break;
        if ((code = refresh(tr, f)) != EC_STATICS_OK)
            return code;
    }
    if (it == max_iter)
        return EC_STATICS_NO_CONVERGENCE;
    for (int r = 0; r < NR; r++) {
        s->f_guess[r] += 4.0 * (f[r] - s->f[r]);
        s->f[r] = f[r];
        for (int k = 0; k < EC_TRACKER_SCALES; k++)
            s->scaled[k][r] = tr->scales[k][r] * f[r];
    }
    return EC_STATICS_OK;
}

ec_statics_code ec_tracker_refine(ec_tracker *tr, const double *aero)
{
    ec_statics_code code = iterate(tr, aero, 30);
    return code != EC_STATICS_OK ? code : finish(tr);
}
