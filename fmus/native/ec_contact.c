/*
 * Hertz line contact: components/contact.py and ContactSet of components/dynamics.py, function by
 * function (see ec_contact.h). Every formula keeps the Python's order of operations.
 */
#include "ec_contact.h"
#include "ec_repr.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* numpy.e, the constant force_and_tangent divides by */
#define EC_E 2.718281828459045
/* exp(-1) as scipy's lambertw compares |z| with it (xsf EXPN1) */
#define EC_EXPN1 0.36787944117144232159553

static ec_status fail(char *message, const char *format, ...)
{
    if (message != NULL) {
        va_list args;
        va_start(args, format);
        vsnprintf(message, EC_MESSAGE_MAX, format, args);
        va_end(args);
    }
    return EC_ERROR;
}

/* Python's repr() of a float into out[size] (ec_repr.h) */
static void repr_float(double x, char *out, size_t size)
{
    ec_text text = ec_text_start(out, size);
    ec_text_double(&text, x);
}

ec_status ec_effective_modulus(double E, double nu, double *E_star, char *message)
{
    char text[32];
    if (E <= 0) {
        repr_float(E, text, sizeof text);
        return fail(message, "E must be > 0, got %s", text);
    }
    if (!(0.0 <= nu && nu < 1.0)) {
        repr_float(nu, text, sizeof text);
        return fail(message, "nu must be in [0, 1), got %s", text);
    }
    *E_star = E / (1.0 - nu * nu);
    return EC_OK;
}

ec_status ec_hertz_init(ec_hertz *law, double E_star, double length, double radius, char *message)
{
    const char *names[3] = {"E_star", "length", "radius"};
    const double values[3] = {E_star, length, radius};
    int i;
    for (i = 0; i < 3; i++) {
        if (values[i] <= 0) {
            char text[32];
            repr_float(values[i], text, sizeof text);
            return fail(message, "HertzLineContact.%s must be > 0, got %s", names[i], text);
        }
    }
    law->E_star = E_star;
    law->length = length;
    law->radius = radius;
    return EC_OK;
}

ec_status ec_hertz_from_material(ec_hertz *law, double E, double nu, double length, double radius,
                                 char *message)
{
    double E_star;
    if (ec_effective_modulus(E, nu, &E_star, message) != EC_OK) return EC_ERROR;
    return ec_hertz_init(law, E_star, length, radius, message);
}

double ec_hertz_A(const ec_hertz *law)
{
    return M_PI * law->E_star * law->length;
}

double ec_hertz_force_limit(const ec_hertz *law)
{
    /* Python's float ** 3 is libm's pow */
    return M_PI * law->E_star * pow(law->length, 3.0) / law->radius;
}

/* numpy's min: NaN propagates */
static double array_min(size_t n, const double *x)
{
    double m = x[0];
    size_t i;
    for (i = 1; i < n; i++) {
        if (isnan(m)) break;
        if (isnan(x[i]) || x[i] < m) m = x[i];
    }
    return m;
}

/* HertzLineContact._log_term: checks every F, then out[i] = ln(c / F[i]) */
static ec_status log_term(const ec_hertz *law, size_t n, const double *F, double *out, const char *what,
                          char *message)
{
    const double limit = ec_hertz_force_limit(law);
    size_t i;
    for (i = 0; i < n; i++) {
        if (F[i] <= 0) {
            char text[32];
            repr_float(array_min(n, F), text, sizeof text);
            return fail(message, "%s: contact force F must be > 0 (F <= 0 is loss of contact), got min %s", what,
                        text);
        }
    }
    for (i = 0; i < n; i++)
        if (F[i] >= limit) return fail(message, "%s: contact force F must be < %.4g N for the Hertz line law", what, limit);
    for (i = 0; i < n; i++) out[i] = log(limit / F[i]);
    return EC_OK;
}

ec_status ec_hertz_deflection(const ec_hertz *law, size_t n, const double *F, double *delta, char *message)
{
    const double A = ec_hertz_A(law);
    size_t i;
    if (log_term(law, n, F, delta, "deflection", message) != EC_OK) return EC_ERROR;
    for (i = 0; i < n; i++) delta[i] = F[i] / A * (1.0 + delta[i]);
    return EC_OK;
}

ec_status ec_hertz_secant_stiffness(const ec_hertz *law, size_t n, const double *F, double *k, char *message)
{
    const double A = ec_hertz_A(law);
    size_t i;
    if (log_term(law, n, F, k, "secant_stiffness", message) != EC_OK) return EC_ERROR;
    for (i = 0; i < n; i++) k[i] = A / (k[i] + 1.0);
    return EC_OK;
}

ec_status ec_hertz_tangent_stiffness(const ec_hertz *law, size_t n, const double *F, double *k, char *message)
{
    const double A = ec_hertz_A(law);
    size_t i;
    if (log_term(law, n, F, k, "tangent_stiffness", message) != EC_OK) return EC_ERROR;
    for (i = 0; i < n; i++) k[i] = A / k[i];
    return EC_OK;
}

/* force_and_tangent's check: y = delta A / c <= 1 everywhere */
static ec_status check_deflection(const ec_hertz *law, size_t n, const double *delta, char *message)
{
    double A = ec_hertz_A(law), limit = ec_hertz_force_limit(law);
    size_t i;
    for (i = 0; i < n; i++)
        if (delta[i] * A / limit > 1.0)
            return fail(message, "force_from_deflection: deflection beyond the validity of the Hertz line law");
    return EC_OK;
}

ec_status ec_hertz_force_from_deflection(const ec_hertz *law, size_t n, const double *delta, double *F,
                                         char *message)
{
    /* force_and_tangent(delta)[0]: checked whole first, then one value at a time */
    size_t i;
    double k_t;
    if (check_deflection(law, n, delta, message) != EC_OK) return EC_ERROR;
    for (i = 0; i < n; i++) ec_hertz_force_and_tangent(law, 1, &delta[i], &F[i], &k_t, NULL);
    return EC_OK;
}

ec_status ec_hertz_force_and_tangent(const ec_hertz *law, size_t n, const double *delta, double *F,
                                     double *k_t, char *message)
{
    size_t i;
    double A = ec_hertz_A(law), limit = ec_hertz_force_limit(law);
    if (check_deflection(law, n, delta, message) != EC_OK) return EC_ERROR;
    for (i = 0; i < n; i++) {
        const double y = delta[i] * A / limit;
        F[i] = 0.0;
        k_t[i] = 0.0;
        if (y > 0) {
            /* F = c exp(1 + w) = c (-y / w) (w e^w = -y / e); ln(c / F) = -(1 + w) */
            const double w = ec_lambertw_m1(-y / EC_E, EC_LAMBERTW_TOL);
            F[i] = limit * (-y / w);
            k_t[i] = A / -(1.0 + w);
        }
    }
    return EC_OK;
}

double ec_lambertw_m1(double z, double tol)
{
    /* scipy (xsf lambertw, complex argument): start at log(-z) on [-1/e, 0), then Halley's
       method 5.9 of Corless et al. (1996). With a real z every imaginary part stays zero and
       each complex operation reduces exactly to the real one written here. */
    double w, ew, wew, wewz, wn;
    int i;
    if (isnan(z)) return z;
    if (z == 0.0) return -INFINITY;
    if (fabs(z) <= EC_EXPN1 && z < 0.0) {
        w = log(-z);
    } else {
        return NAN; /* off the real branch: the Python's callers never pass it (y > 1 is an error) */
    }
    for (i = 0; i < 100; i++) {
        ew = exp(w);
        wew = w * ew;
        wewz = wew - z;
        /* a complex division by zero leaves a NaN imaginary part: scipy ends in NaN */
        if (2.0 * w + 2.0 == 0.0) return NAN;
        wn = w - wewz / (wew + ew - (w + 2.0) * wewz / (2.0 * w + 2.0));
        if (fabs(wn - w) <= tol * fabs(wn)) return wn;
        w = wn;
    }
    return NAN;
}

ec_status ec_contact_set_init(ec_contact_set *set, double E_r, double nu_r, double l_g, double R_g,
                              double F_pre, const double *facing, char *message)
{
    int i;
    if (ec_hertz_from_material(&set->law, E_r, nu_r, l_g, R_g, message) != EC_OK) return EC_ERROR;
    set->F_pre = F_pre;
    for (i = 0; i < EC_N_ROLLER; i++) set->facing[i] = facing[i];
    if (ec_hertz_deflection(&set->law, 1, &F_pre, &set->delta0, message) != EC_OK) return EC_ERROR;
    return ec_hertz_secant_stiffness(&set->law, 1, &F_pre, &set->k_pre, message);
}

ec_status ec_contact_set_forces(const ec_contact_set *set, const double *compression, double *f, char *message)
{
    double delta[EC_N_ROLLER];
    int i;
    for (i = 0; i < EC_N_ROLLER; i++) delta[i] = set->delta0 + compression[i];
    return ec_hertz_force_from_deflection(&set->law, EC_N_ROLLER, delta, f, message);
}

ec_status ec_contact_set_secant(const ec_contact_set *set, size_t n, const double *f, double *k, char *message)
{
    /* the law on the rollers in contact only (f > 0), all checked first as the Python's f[on] */
    size_t i;
    double scratch;
    for (i = 0; i < n; i++)
        if (f[i] > 0 && ec_hertz_secant_stiffness(&set->law, 1, &f[i], &scratch, message) != EC_OK) return EC_ERROR;
    for (i = 0; i < n; i++) {
        if (f[i] > 0)
            ec_hertz_secant_stiffness(&set->law, 1, &f[i], &k[i], NULL);
        else
            k[i] = 0.0;
    }
    return EC_OK;
}

ec_status ec_contact_set_restoring(const ec_contact_set *set, const double *compression, double *g, double *k_t,
                                   double *f, char *message)
{
    double delta[EC_N_ROLLER];
    int i;
    for (i = 0; i < EC_N_ROLLER; i++) delta[i] = set->delta0 + compression[i];
    if (ec_hertz_force_and_tangent(&set->law, EC_N_ROLLER, delta, f, k_t, message) != EC_OK) return EC_ERROR;
    for (i = 0; i < EC_N_ROLLER; i++) g[i] = set->facing[i] * (f[i] - set->F_pre);
    return EC_OK;
}
