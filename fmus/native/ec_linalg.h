/*
 * Small dense linear algebra for the dynamics (the numpy/scipy calls of components/ that
 * the 17-DOF model makes): matrices are row-major double arrays, a[i * n + j].
 *
 * Every sum runs over its index in ascending order (j = 0, 1, ...): NumPy's BLAS products
 * (dgemv/dgemm kernels) sum in an order of their own that C cannot copy, so where a product
 * stands in for one of them the result equals it to round-off, not bit for bit; where the
 * Python's arithmetic is elementwise the C repeats it exactly.
 */
#ifndef EC_LINALG_H
#define EC_LINALG_H

#include <stddef.h>

/* y[m] = A[m x n] x[n], each y_i = sum_j A_ij x_j with j ascending (y must not alias x) */
void ec_matvec(size_t m, size_t n, const double *A, const double *x, double *y);
/* the same sums for a matrix stored by columns, At[j * m + i] = A_ij, columns j0 .. n - 1:
   y_i = sum_{j >= j0} A_ij x_j with j ascending, twelve rows at a time (m a multiple of 12):
   the bits of ec_matvec, at the speed of independent sums */
#define EC_COLUMN_BLOCK 12
void ec_matvec_columns(size_t m, size_t n, const double *restrict At, const double *restrict x, size_t j0,
                       double *restrict y);
/* sum_j x_j y_j, j ascending */
double ec_dot(size_t n, const double *x, const double *y);

/* LU factorization with partial pivoting (the first largest |A_ik|, l_ik = A_ik / A_kk, each
   entry below row k updated as x - l_ik y: components.transition.ordered_solve's order):
   A[n x n] is overwritten by L (unit lower, below the diagonal) and U; piv[k] = the row
   swapped with row k at step k. Returns 0, or k + 1 if U_kk is exactly zero (singular). */
int ec_lu_factor(size_t n, double *A, size_t *piv);
/* solve A X = B for B[n x nrhs] in place with ec_lu_factor's result (forward substitution with
   k ascending, back substitution with k descending, as ordered_solve: the same bits) */
void ec_lu_solve(size_t n, const double *LU, const size_t *piv, double *B, size_t nrhs);
/* solve A X = B (A[n x n] is overwritten by its LU, B[n x nrhs] by X; work: n size_t);
   returns ec_lu_factor's code (np.linalg.solve) */
int ec_solve(size_t n, double *A, double *B, size_t nrhs, size_t *piv);
/* inverse of A[n x n] into Ainv (A overwritten by its LU; piv: n size_t): np.linalg.inv */
int ec_inverse(size_t n, double *A, double *Ainv, size_t *piv);
/* Cholesky solve of the SPD A[n x n] X = b[n] in place (A overwritten by L, lower):
   LAPACK dposv; returns 0, or k + 1 if the leading minor k + 1 is not positive definite */
int ec_cholesky_solve(size_t n, double *A, double *b);

#endif
