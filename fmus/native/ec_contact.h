/*
 * Hertz line contact between a rubber-tyred guide roller and a rigid rail: the C port of
 * components/contact.py (effective_modulus, HertzLineContact) and of the contact part of
 * components/dynamics.py (ContactSet). Same function split, names with an ec_ prefix, same
 * argument order, same formulas in the same order of operations, same error cases: where
 * the Python raises ValueError a function here returns EC_ERROR and writes the Python's
 * message to `message` (EC_MESSAGE_MAX bytes, may be NULL).
 *
 *     E*      = E / (1 - nu^2)
 *     delta   = F / (pi E* l) * (1 + ln(pi E* l^3 / (F R)))
 *     k_c(F)  = pi E* l / (ln(pi E* l^3 / (F R)) + 1)      (secant)
 *     k_t(F)  = pi E* l / ln(pi E* l^3 / (F R))            (tangent)
 *     F(delta) = c exp(1 + W_{-1}(-y / e)) = c (-y / W_{-1}(-y / e))   (y = delta A / c,
 *                                                    A = pi E* l, c = pi E* l^3 / R)
 *
 * W_{-1} is ec_lambertw_m1: scipy.special.lambertw(z, k=-1) for real z, the same Halley
 * iteration from the same start, so equal to scipy's to round-off (bit for bit with glibc).
 *
 * Array functions take n values (the Python's arrays; n = 1 for a scalar) and check all of
 * them before writing any output, as the Python checks the whole array first.
 */
#ifndef EC_CONTACT_H
#define EC_CONTACT_H

#include <stddef.h>

#include "ec_model.h"

/* rollers of the 17-DOF model (components.model.N_ROLLER) */
#ifndef EC_N_ROLLER
#define EC_N_ROLLER 12
#endif

/* scipy.special.lambertw's default tolerance */
#define EC_LAMBERTW_TOL 1e-8

/* HertzLineContact: plane-strain modulus E_star [Pa], tyre width length [m], radius [m] */
typedef struct {
    double E_star;
    double length;
    double radius;
} ec_hertz;

/* effective_modulus: *E_star = E / (1 - nu^2) [Pa]; EC_ERROR unless E > 0 and 0 <= nu < 1 */
ec_status ec_effective_modulus(double E, double nu, double *E_star, char *message);

/* HertzLineContact(E_star, length, radius) with __post_init__'s checks (each > 0) */
ec_status ec_hertz_init(ec_hertz *law, double E_star, double length, double radius, char *message);
/* HertzLineContact.from_material(E, nu, length, radius) */
ec_status ec_hertz_from_material(ec_hertz *law, double E, double nu, double length, double radius,
                                 char *message);

/* HertzLineContact._A = pi E* l [N/m] */
double ec_hertz_A(const ec_hertz *law);
/* HertzLineContact.force_limit = c = pi E* l^3 / R [N] */
double ec_hertz_force_limit(const ec_hertz *law);

/* deflection: delta[i] = delta(F[i]) [m]; EC_ERROR unless 0 < F[i] < force_limit for all i */
ec_status ec_hertz_deflection(const ec_hertz *law, size_t n, const double *F, double *delta, char *message);
/* secant_stiffness: k[i] = k_c(F[i]) [N/m]; errors as ec_hertz_deflection */
ec_status ec_hertz_secant_stiffness(const ec_hertz *law, size_t n, const double *F, double *k, char *message);
/* tangent_stiffness: k[i] = k_t(F[i]) [N/m]; errors as ec_hertz_deflection */
ec_status ec_hertz_tangent_stiffness(const ec_hertz *law, size_t n, const double *F, double *k, char *message);
/* force_from_deflection: F[i] = F(delta[i]) [N], 0 where delta <= 0 (lift-off);
   EC_ERROR when some delta[i] A / c > 1 (beyond the law) */
ec_status ec_hertz_force_from_deflection(const ec_hertz *law, size_t n, const double *delta, double *F,
                                         char *message);
/* force_and_tangent: F(delta[i]) [N] and dF/d delta [N/m], both 0 on lift-off; errors as above */
ec_status ec_hertz_force_and_tangent(const ec_hertz *law, size_t n, const double *delta, double *F,
                                     double *k_t, char *message);

/* scipy.special.lambertw(z, k=-1, tol).real for real z (-1/e <= z <= 0): -inf at z = 0,
   NaN at the branch point's division by zero and where Halley's 100 iterations fail */
double ec_lambertw_m1(double z, double tol);

/* ContactSet (components/dynamics.py): the 12 roller contacts, their preload and facing */
typedef struct {
    ec_hertz law;
    double F_pre;                 /* preload [N] */
    double facing[EC_N_ROLLER];   /* s_i = +-1 (ElevatorModel.facing) */
    double delta0;                /* law.deflection(F_pre) [m] */
    double k_pre;                 /* law.secant_stiffness(F_pre) [N/m] */
} ec_contact_set;

/* ContactSet(model): the law from_material(E_r, nu_r, l_g, R_g), preload F_pre [N], facing (12,) */
ec_status ec_contact_set_init(ec_contact_set *set, double E_r, double nu_r, double l_g, double R_g,
                              double F_pre, const double *facing, char *message);
/* ContactSet.forces: f (12,) [N] for compression changes (12,) [m] from the preload; 0 on lift-off */
ec_status ec_contact_set_forces(const ec_contact_set *set, const double *compression, double *f, char *message);
/* ContactSet.secant: k (n,) [N/m], 0 where f <= 0 (no contact); EC_ERROR when some f >= force_limit */
ec_status ec_contact_set_secant(const ec_contact_set *set, size_t n, const double *f, double *k, char *message);
/* ContactSet.restoring: g = s (f - F_pre) (12,) [N], k_t (12,) [N/m] and f (12,) [N] */
ec_status ec_contact_set_restoring(const ec_contact_set *set, const double *compression, double *g, double *k_t,
                                   double *f, char *message);

#endif
