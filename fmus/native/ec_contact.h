/*
 * PROVISIONAL (native-dyn): the few scalar functions of components/contact.py the linear modes
 * need, until native-nl's ec_contact.c/.h (the whole law, with the Lambert-W inverse) is merged;
 * at the merge theirs replaces this file and the callers follow its names.
 */
#ifndef EC_CONTACT_H
#define EC_CONTACT_H

/* HertzLineContact */
typedef struct {
    double E_star, length, radius;
} ec_hertz_line_contact;

/* effective_modulus / HertzLineContact.from_material: 0, or -1 for parameters out of range */
int ec_hertz_from_material(double E, double nu, double length, double radius, ec_hertz_line_contact *law);
/* HertzLineContact._A = pi E* l [N/m] */
double ec_hertz_A(const ec_hertz_line_contact *law);
/* HertzLineContact.force_limit = pi E* l^3 / R [N] */
double ec_hertz_force_limit(const ec_hertz_line_contact *law);
/* deflection, secant_stiffness, tangent_stiffness of one force 0 < F < force_limit */
double ec_hertz_deflection(const ec_hertz_line_contact *law, double F);
double ec_hertz_secant_stiffness(const ec_hertz_line_contact *law, double F);
double ec_hertz_tangent_stiffness(const ec_hertz_line_contact *law, double F);

#endif
