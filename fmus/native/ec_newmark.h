/* Newmark-beta's coefficients and updates (components/newmark.py NewmarkCoefficients). */
#ifndef EC_NEWMARK_H
#define EC_NEWMARK_H

#include <stddef.h>

typedef struct {
    double dt, beta, gamma;
    double a0; /* 1 / (beta dt^2) */
    double a1; /* gamma / (beta dt) */
} ec_newmark;

/* NewmarkCoefficients(dt, beta, gamma): 0, or -1 (dt), -2 (beta), -3 (gamma) for a value out of range */
int ec_newmark_init(ec_newmark *c, double dt, double beta, double gamma);
/* effective(M, C, K) = K + a0 M + a1 C for a diagonal M[n] and full C, K[n x n] */
void ec_newmark_effective(const ec_newmark *c, size_t n, const double *M, const double *C, const double *K,
                          double *out);
/* history(s): hm, hc (n) from q, v, a (n) */
void ec_newmark_history(const ec_newmark *c, size_t n, const double *q, const double *v, const double *a,
                        double *hm, double *hc);
/* update(s, q_new): a_new, v_new (n) from q, v, a and q_new (n) */
void ec_newmark_update(const ec_newmark *c, size_t n, const double *q, const double *v, const double *a,
                       const double *q_new, double *v_new, double *a_new);

/* BlockSolver(K, n_block).solve(b): K x = b (n) through the Schur complement of the diagonal
   trailing block (entries of D off its diagonal ignored), in the Python's ordered arithmetic
   (lu_factor_ordered / lu_solve_ordered: no pivoting); 0, or -1 for a zero pivot (n_block <= 8,
   n <= 32) */
int ec_block_solve(size_t n, size_t n_block, const double *K, const double *b, double *x);

#endif
