/* PROVISIONAL (native-dyn) scalar part of components/contact.py: see ec_contact.h. */
#include "ec_contact.h"

#include <math.h>

static const double PI = 3.141592653589793; /* np.pi */

int ec_hertz_from_material(double E, double nu, double length, double radius, ec_hertz_line_contact *law)
{
    if (!(E > 0.0) || !(nu >= 0.0 && nu < 1.0) || !(length > 0.0) || !(radius > 0.0))
        return -1;
    law->E_star = E / (1.0 - nu * nu);
    law->length = length;
    law->radius = radius;
    return 0;
}

double ec_hertz_A(const ec_hertz_line_contact *law) { return PI * law->E_star * law->length; }

double ec_hertz_force_limit(const ec_hertz_line_contact *law)
{
    return PI * law->E_star * pow(law->length, 3.0) / law->radius;
}

static double log_term(const ec_hertz_line_contact *law, double F) { return log(ec_hertz_force_limit(law) / F); }

double ec_hertz_deflection(const ec_hertz_line_contact *law, double F)
{
    return F / ec_hertz_A(law) * (1.0 + log_term(law, F));
}

double ec_hertz_secant_stiffness(const ec_hertz_line_contact *law, double F)
{
    return ec_hertz_A(law) / (log_term(law, F) + 1.0);
}

double ec_hertz_tangent_stiffness(const ec_hertz_line_contact *law, double F)
{
    return ec_hertz_A(law) / log_term(law, F);
}
