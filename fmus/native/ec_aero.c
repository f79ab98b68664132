/* Aerodynamic load on the car (ec_aero.h), following components/aero.py. */
#include "ec_aero.h"

#include "ec_repr.h"
#include "ec_table.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

const char *const ec_coefficient_names[EC_AERO_N + 1] = {"C_hx", "C_hy", "C_pm", "C_ym", "C_rm", NULL};

/* forces scale with A, moments with A * l (aero._IS_MOMENT) */
static const int is_moment[EC_AERO_N] = {0, 0, 1, 1, 1};

static int fail(char *message, size_t size, const char *what)
{
    ec_text text = ec_text_start(message, size);
    ec_text_add(&text, what);
    return -1;
}

int ec_aero_coefficients(ec_coefficients *c, const double C[EC_AERO_N], char *message, size_t size)
{
    int i;
    memset(c, 0, sizeof *c);
    for (i = 0; i < EC_AERO_N; i++) {
        if (!isfinite(C[i])) { /* AeroCoefficients.__post_init__ */
            ec_text text = ec_text_start(message, size);
            ec_text_add(&text, ec_coefficient_names[i]);
            ec_text_add(&text, ": must be finite, got ");
            ec_text_double(&text, C[i]);
            return -1;
        }
        c->constant[i] = C[i];
    }
    return 0;
}

int ec_coefficient_table(ec_coefficients *c, const double *x, const double *C, size_t n, int speed,
                         char *message, size_t size)
{
    size_t k;
    memset(c, 0, sizeof *c);
    if (n < 1)
        return fail(message, size, "x: expected a non-empty 1-D array");
    for (k = 0; k < n; k++)
        if (!isfinite(x[k]))
            return fail(message, size, "x, C: values must be finite");
    for (k = 0; k < EC_AERO_N * n; k++)
        if (!isfinite(C[k]))
            return fail(message, size, "x, C: values must be finite");
    for (k = 1; k < n; k++)
        if (x[k] - x[k - 1] <= 0.0)
            return fail(message, size, "x: must be strictly increasing");
    c->x = malloc(n * sizeof *c->x);
    c->C = malloc(EC_AERO_N * n * sizeof *c->C);
    if (c->x == NULL || c->C == NULL) {
        ec_coefficients_free(c);
        return fail(message, size, "x: out of memory");
    }
    memcpy(c->x, x, n * sizeof *x);
    memcpy(c->C, C, EC_AERO_N * n * sizeof *C);
    c->tabulated = 1;
    c->speed = speed;
    c->n = n;
    return 0;
}

int ec_coefficient_table_from_csv(ec_coefficients *c, const char *path, char *message, size_t size)
{
    static const char *const first[] = {"t", "v", NULL};
    ec_table table;
    double *C;
    int i, status;
    memset(c, 0, sizeof *c);
    if (ec_table_read(path, first, ec_coefficient_names, NULL, &table, message, size) != 0)
        return -1;
    C = calloc(EC_AERO_N * table.n_rows + 1, sizeof *C); /* missing coefficients are 0 */
    if (C == NULL) {
        ec_table_free(&table);
        return fail(message, size, "C: out of memory");
    }
    for (i = 0; i < EC_AERO_N; i++) {
        const double *column = ec_table_column(&table, ec_coefficient_names[i]);
        if (column != NULL)
            memcpy(C + (size_t)i * table.n_rows, column, table.n_rows * sizeof *C);
    }
    status = ec_coefficient_table(c, table.values, C, table.n_rows, strcmp(table.names[0], "v") == 0,
                                  message, size);
    if (status != 0) { /* from_csv: f"{path}: {exc}" */
        char why[512];
        ec_text text;
        strncpy(why, message, sizeof why - 1);
        why[sizeof why - 1] = '\0';
        text = ec_text_start(message, size);
        ec_text_add(&text, path);
        ec_text_add(&text, ": ");
        ec_text_add(&text, why);
    }
    free(C);
    ec_table_free(&table);
    return status;
}

void ec_coefficients_at(const ec_coefficients *c, double t, double v, double out[EC_AERO_N])
{
    int i;
    if (!c->tabulated) {
        memcpy(out, c->constant, sizeof c->constant);
        return;
    }
    for (i = 0; i < EC_AERO_N; i++)
        out[i] = ec_interp(c->speed ? v : t, c->x, c->C + (size_t)i * c->n, c->n);
}

void ec_coefficients_free(ec_coefficients *c)
{
    free(c->x);
    free(c->C);
    c->x = c->C = NULL;
    c->n = 0;
    c->tabulated = 0;
}

int ec_aero_init(ec_aero *load, double rho, double area, double ref_length, char *message, size_t size)
{
    const char *names[3] = {"rho", "area", "ref_length"};
    double values[3];
    int i;
    values[0] = rho;
    values[1] = area;
    values[2] = ref_length;
    for (i = 0; i < 3; i++) {
        if (!(isfinite(values[i]) && values[i] > 0.0)) {
            ec_text text = ec_text_start(message, size);
            ec_text_add(&text, names[i]);
            ec_text_add(&text, ": must be a finite number > 0, got ");
            ec_text_double(&text, values[i]);
            return -1;
        }
    }
    load->rho = rho;
    load->area = area;
    load->ref_length = ref_length;
    for (i = 0; i < EC_AERO_N; i++)
        load->scale[i] = is_moment[i] ? area * ref_length : area;
    return 0;
}

int ec_aero_loads(const ec_aero *load, const ec_coefficients *source, double t, double v,
                  double out[EC_AERO_N], char *message, size_t size)
{
    double q, C[EC_AERO_N];
    int i;
    if (!(isfinite(t) && isfinite(v)))
        return fail(message, size, "t, v: must be finite");
    q = 0.5 * load->rho * (v * v); /* dynamic pressure [Pa] (numpy's square); sign fixed by geometry */
    ec_coefficients_at(source, t, v, C);
    for (i = 0; i < EC_AERO_N; i++)
        out[i] = C[i] * (q * load->scale[i]);
    return 0;
}
