/* Small dense linear algebra (ec_linalg.h): the solves and products of the dynamics. */
#include "ec_linalg.h"

#include <math.h>

void ec_matvec(size_t m, size_t n, const double *A, const double *x, double *y)
{
    for (size_t i = 0; i < m; i++) {
        const double *row = A + i * n;
        double s = 0.0;
        for (size_t j = 0; j < n; j++)
            s += row[j] * x[j];
        y[i] = s;
    }
}

void ec_matvec_columns(size_t m, size_t n, const double *restrict At, const double *restrict x, size_t j0,
                       double *restrict y)
{
    for (size_t b = 0; b + EC_COLUMN_BLOCK <= m; b += EC_COLUMN_BLOCK) {
        /* twelve named sums: compilers keep them in registers (an array they spill) */
        double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0, a4 = 0.0, a5 = 0.0;
        double a6 = 0.0, a7 = 0.0, a8 = 0.0, a9 = 0.0, a10 = 0.0, a11 = 0.0;
        for (size_t j = j0; j < n; j++) {
            const double *a = At + j * m + b;
            double v = x[j];
            a0 += a[0] * v;
            a1 += a[1] * v;
            a2 += a[2] * v;
            a3 += a[3] * v;
            a4 += a[4] * v;
            a5 += a[5] * v;
            a6 += a[6] * v;
            a7 += a[7] * v;
            a8 += a[8] * v;
            a9 += a[9] * v;
            a10 += a[10] * v;
            a11 += a[11] * v;
        }
        double *o = y + b;
        o[0] = a0, o[1] = a1, o[2] = a2, o[3] = a3, o[4] = a4, o[5] = a5;
        o[6] = a6, o[7] = a7, o[8] = a8, o[9] = a9, o[10] = a10, o[11] = a11;
    }
}

double ec_dot(size_t n, const double *x, const double *y)
{
    double s = 0.0;
    for (size_t j = 0; j < n; j++)
        s += x[j] * y[j];
    return s;
}

int ec_lu_factor(size_t n, double *A, size_t *piv)
{
    int info = 0;
    for (size_t k = 0; k < n; k++) {
        /* the pivot: the largest |A_ik| at or below the diagonal (the first of equals, as idamax) */
        size_t p = k;
        double big = fabs(A[k * n + k]);
        for (size_t i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > big) {
                big = fabs(A[i * n + k]);
                p = i;
            }
        piv[k] = p;
        if (A[p * n + k] == 0.0) {
            if (info == 0)
                info = (int)k + 1;
            continue;
        }
        if (p != k)
            for (size_t j = 0; j < n; j++) {
                double t = A[k * n + j];
                A[k * n + j] = A[p * n + j];
                A[p * n + j] = t;
            }
        for (size_t i = k + 1; i < n; i++) {
            double l = A[i * n + k] / A[k * n + k];
            A[i * n + k] = l;
            for (size_t j = k + 1; j < n; j++)
                A[i * n + j] -= l * A[k * n + j];
        }
    }
    return info;
}

void ec_lu_solve(size_t n, const double *LU, const size_t *piv, double *B, size_t nrhs)
{
    for (size_t k = 0; k < n; k++)
        if (piv[k] != k)
            for (size_t c = 0; c < nrhs; c++) {
                double t = B[k * nrhs + c];
                B[k * nrhs + c] = B[piv[k] * nrhs + c];
                B[piv[k] * nrhs + c] = t;
            }
    for (size_t c = 0; c < nrhs; c++) {
        for (size_t i = 1; i < n; i++) {
            double s = B[i * nrhs + c];
            for (size_t k = 0; k < i; k++)
                s -= LU[i * n + k] * B[k * nrhs + c];
            B[i * nrhs + c] = s;
        }
        for (size_t i = n; i-- > 0;) {
            double s = B[i * nrhs + c];
            for (size_t k = n - 1; k > i; k--)
                s -= LU[i * n + k] * B[k * nrhs + c];
            B[i * nrhs + c] = s / LU[i * n + i];
        }
    }
}

int ec_solve(size_t n, double *A, double *B, size_t nrhs, size_t *piv)
{
    int info = ec_lu_factor(n, A, piv);
    if (info == 0)
        ec_lu_solve(n, A, piv, B, nrhs);
    return info;
}

int ec_inverse(size_t n, double *A, double *Ainv, size_t *piv)
{
    for (size_t i = 0; i < n; i++)
        for (size_t j = 0; j < n; j++)
            Ainv[i * n + j] = i == j ? 1.0 : 0.0;
    return ec_solve(n, A, Ainv, n, piv);
}

int ec_cholesky_solve(size_t n, double *A, double *b)
{
    for (size_t j = 0; j < n; j++) {
        double d = A[j * n + j];
        for (size_t k = 0; k < j; k++)
            d -= A[j * n + k] * A[j * n + k];
        if (!(d > 0.0))
            return (int)j + 1;
        d = sqrt(d);
        A[j * n + j] = d;
        for (size_t i = j + 1; i < n; i++) {
            double s = A[i * n + j];
            for (size_t k = 0; k < j; k++)
                s -= A[i * n + k] * A[j * n + k];
            A[i * n + j] = s / d;
        }
    }
    for (size_t i = 0; i < n; i++) {
        double s = b[i];
        for (size_t k = 0; k < i; k++)
            s -= A[i * n + k] * b[k];
        b[i] = s / A[i * n + i];
    }
    for (size_t i = n; i-- > 0;) {
        double s = b[i];
        for (size_t k = i + 1; k < n; k++)
            s -= A[k * n + i] * b[k];
        b[i] = s / A[i * n + i];
    }
    return 0;
}
