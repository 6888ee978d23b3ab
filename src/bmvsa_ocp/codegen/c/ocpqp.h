/* ocpqp.h: a small, allocation-free primal-dual interior-point solver for QPs with the
 * structure of an optimal-control problem (Riccati-based Newton steps, Mehrotra
 * predictor-corrector).  Plain C99, libm only, no global mutable state, no I/O.
 *
 * The QP (block k of an input array starts at offset k * size_of_block; dense, column-major):
 *
 *   minimise  sum_{k<N} [ 1/2 x_k'Q_k x_k + u_k'S_k x_k + 1/2 u_k'R_k u_k + q_k'x_k + r_k'u_k
 *                         + rho_k's_k + 1/2 eps s_k's_k ]  + 1/2 x_N'Q_N x_N + q_N'x_N
 *   subject to x_0 = x0,  x_{k+1} = A_k x_k + B_k u_k + b_k,
 *              lbu_k <= u_k <= ubu_k                          (hard)
 *              lg_k - s_k <= C_k x_k + D_k u_k <= ug_k + s_k  (soft, one slack per row)
 *              s_k >= 0.
 * A bound with |value| >= 1e19 or non-finite is absent.  x_0 is not a variable: Q_0 plays
 * no role, S_0 enters through S_0 x0.  See ocpqp.c for the algorithm.
 */
#ifndef BMVSA_OCPQP_H
#define BMVSA_OCPQP_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Compile-time defaults (override with -D...). */
#ifndef BMVSA_OCPQP_TOL
#define BMVSA_OCPQP_TOL 1e-9 /* on the scaled residuals, see ocpqp.c */
#endif
#ifndef BMVSA_OCPQP_MAX_ITER
#define BMVSA_OCPQP_MAX_ITER 50
#endif
#ifndef BMVSA_OCPQP_REG
#define BMVSA_OCPQP_REG 1e-10 /* added to the diagonal of each reduced Hessian factored */
#endif
#ifndef BMVSA_OCPQP_REG_FALLBACK
#define BMVSA_OCPQP_REG_FALLBACK 1e-6 /* relative, used if a Cholesky factorisation fails */
#endif
#ifndef BMVSA_OCPQP_EPS
#define BMVSA_OCPQP_EPS 0.0 /* quadratic weight on the slacks */
#endif
/* Warm start (lam0 given): the least multiplier, relative to the cost's scale, and the least
 * inequality slack, relative to the constraints' scale (see ocpqp.c) */
#ifndef BMVSA_OCPQP_WARM_LAM
#define BMVSA_OCPQP_WARM_LAM 5e-4
#endif
#ifndef BMVSA_OCPQP_WARM_T
#define BMVSA_OCPQP_WARM_T 2.5e-3
#endif

/* Return codes of bmvsa_ocpqp_solve (also stats[0]). */
#define BMVSA_OCPQP_CONVERGED 0
#define BMVSA_OCPQP_MAX_ITER_REACHED 1
#define BMVSA_OCPQP_NUMERICAL_FAILURE 2

/* Problem sizes: N stages, nx states, nu inputs, ng soft rows per stage (all >= 0, N >= 1). */
typedef struct {
  int N, nx, nu, ng;
} bmvsa_ocpqp_dims;

/* Run-time options; bmvsa_ocpqp_solve uses the compile-time defaults above. */
typedef struct {
  double tol;
  int max_iter;
  double reg;
  double reg_fallback;
  double eps;
} bmvsa_ocpqp_opts;

/* Indices into `data` (the order of the CasADi external's inputs). */
enum {
  BMVSA_OCPQP_A, BMVSA_OCPQP_B, BMVSA_OCPQP_b, BMVSA_OCPQP_Q, BMVSA_OCPQP_S, BMVSA_OCPQP_R,
  BMVSA_OCPQP_q, BMVSA_OCPQP_r, BMVSA_OCPQP_C, BMVSA_OCPQP_D, BMVSA_OCPQP_lg, BMVSA_OCPQP_ug,
  BMVSA_OCPQP_rho, BMVSA_OCPQP_lbu, BMVSA_OCPQP_ubu, BMVSA_OCPQP_x0, BMVSA_OCPQP_lam0,
  BMVSA_OCPQP_N_IN
};
#define BMVSA_OCPQP_N_OUT 5

/* Number of doubles of workspace bmvsa_ocpqp_solve needs for these sizes. */
size_t bmvsa_ocpqp_work_size(const bmvsa_ocpqp_dims* dims);

/* Fill `opts` with the compile-time defaults. */
void bmvsa_ocpqp_default_opts(bmvsa_ocpqp_opts* opts);

/* Solve the QP.
 *   data[17]: A (nx*nx*N), B (nx*nu*N), b (nx*N), Q (nx*nx*(N+1)), S (nu*nx*N), R (nu*nu*N),
 *             q (nx*(N+1)), r (nu*N), C (ng*nx*N), D (ng*nu*N), lg (ng*N), ug (ng*N),
 *             rho (ng*N), lbu (nu*N), ubu (nu*N), x0 (nx), lam0 (m*N, m = 2 nu + 3 ng: a
 *             guess of the inequalities' multipliers, per stage in the order u >= lbu,
 *             u <= ubu, the soft rows' lower sides, their upper sides, s >= 0; all zero:
 *             no guess, the cold start).  A NULL pointer means all zeros (CasADi's
 *             convention).
 *   out[5]:   u (nu*N), x (nx*(N+1)), s (ng*N), stats (3: status, iterations, final scaled
 *             residual), lam (m*N, the inequalities' multipliers as lam0; zeros unless
 *             converged); any may be NULL.  The last iterate is written whatever the
 *             status.
 *   work:     bmvsa_ocpqp_work_size(dims) doubles, owned by the caller (no other state).
 * Returns 0 converged, 1 iteration cap reached, 2 numerical failure (non-finite values, or
 * a Cholesky factorisation failed even with the fallback regularisation). */
int bmvsa_ocpqp_solve(const bmvsa_ocpqp_dims* dims, const double* const data[17],
                      double* const out[5], double* work);

/* As bmvsa_ocpqp_solve with run-time options (NULL: the defaults).  `stats4`, if not NULL,
 * receives 4 values: status, iterations, final scaled residual, number of Newton systems
 * factored with the fallback regularisation. */
int bmvsa_ocpqp_solve_opts(const bmvsa_ocpqp_dims* dims, const double* const data[17],
                           double* const out[5], double* work, const bmvsa_ocpqp_opts* opts,
                           double* stats4);

#ifdef __cplusplus
}
#endif

#endif /* BMVSA_OCPQP_H */
