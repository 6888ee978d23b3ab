/* ocpqp.c: primal-dual interior-point solver (Mehrotra predictor-corrector) for the
 * OCP-structured QP of ocpqp.h, with Riccati-based Newton steps.
 *
 * ---------------------------------------------------------------------------------------
 * Formulation.  Every inequality is written a_i'z + c_i >= 0 (z = all x_1..x_N, u, s) and
 * gets a slack t_i > 0 and a multiplier lam_i > 0.  Per stage, m = 2 nu + 3 ng of them, in
 * this order (absent ones are masked out, act_i = 0):
 *     u - lbu >= 0,  ubu - u >= 0,  g + s - lg >= 0,  ug - g + s >= 0,  s >= 0,
 * with g = C x + D u.  The dynamics x_{k+1} = A x_k + B u_k + b get multipliers pi_{k+1}.
 * KKT conditions (f the cost, G the inequality rows, J the dynamics Jacobian):
 *     r_d = grad f - G'lam + J'pi = 0,    r_e = A x + B u + b - x_{k+1} = 0,
 *     r_p = G z + c - t = 0,              t .* lam = 0,  t, lam >= 0.
 *
 * Newton step.  Linearising t.*lam = sigma mu and eliminating dt, dlam:
 *     dt = G dz + r_p,   dlam = -(r_c + lam .* dt) ./ t,   r_c = t.*lam - sigma mu (+ corr.)
 *     (H + G'WG) dz + J'pi+ = -(grad f + G'y),   W = diag(lam./t),
 *     y = -lam + (r_c + lam.*r_p)./t,            J dz = -r_e,
 * i.e. an equality-constrained QP in dz with the stage structure, solved by a Riccati
 * recursion; pi+ (the new dynamics multipliers, not a step) comes out of it.
 *
 * Slack elimination.  The slack s_j of soft row j (row c' of [C D]) appears only in its
 * three inequalities (weights wl, wu, ws; linear terms yl, yu, ys) and its own cost, so
 * with dg = c'dz the (dg, ds_j) part of the Newton system is
 *     [wl+wu   wl-wu        ] [dg ]   [ . - (yl - yu)            ]
 *     [wl-wu   wl+wu+ws+eps ] [ds ] = [ -gs ],  gs = rho + eps s + yl + yu + ys - lam-terms
 * (precisely gs = rho_j + eps s_j + yl + yu + ys).  With d = wl+wu+ws+eps:
 *     ds = (-gs - (wl-wu) dg) / d,
 * and what remains for dz is the row c with weight and linear term
 *     wg = (4 wl wu + (wl+wu)(ws+eps)) / d   (>= 0, the Schur complement, cancellation-free)
 *     gg = (yl - yu) - (wl-wu) gs / d.
 * Input bounds add w_lb + w_ub to diag(R) and y_lb - y_ub to the input gradient.  So per
 * stage the condensed quadratic model is
 *     Qt = Q + C'diag(wg)C,  St = S + D'diag(wg)C,  Rt = R + diag(w_lb+w_ub) + D'diag(wg)D,
 *     gx = Q x + S'u + q + C'gg,  gu = R u + S x + r + y_lb - y_ub + D'gg.
 *
 * Riccati recursion (dx_0 = 0 since x_0 is fixed; value V_k(dx) = 1/2 dx'P_k dx + p_k'dx):
 *     P_N = Q_N,  p_N = Q_N x_N + q_N;   for k = N-1 .. 0:
 *       Rbar = Rt + B'P B,  Sbar = St + B'P A,  Qbar = Qt + A'P A      (P = P_{k+1})
 *       L L' = Rbar + reg I  (Cholesky; on failure retried with reg_fallback * max(1, max diag))
 *       M = L^{-1} Sbar,   P_k = Qbar - M'M                   (matrix pass, once per iteration)
 *       h = P e + p_{k+1} (e = r_e,k),  gu' = gu + B'h,  z = L^{-1} gu',
 *       p_k = gx + A'h - M'z                                  (vector pass, twice per iteration)
 *     forward: du_k = -L^{-T}(M dx_k + z)  (= K dx + kv, K = -Rbar^{-1}Sbar, kv = -Rbar^{-1}gu'),
 *              dx_{k+1} = A dx_k + B du_k + r_e,k,
 *              pi+_{k+1} = P_{k+1} dx_{k+1} + p_{k+1}.
 * Only the nu x nu matrix Rbar is factored per stage; the factorisation is shared by the
 * predictor and corrector solves.  P_k = Qbar - M'M is the Schur complement a Cholesky
 * factorisation of [Rbar Sbar; Sbar' Qbar] computes (backward stable, symmetric by
 * construction), rather than Qbar + Sbar'K, which loses definiteness sooner when the barrier
 * weights are large.
 *
 * Mehrotra: affine step (r_c = t.*lam), its largest feasible step alpha_aff and
 * mu_aff = (t + a dt)'(lam + a dlam)/m, sigma = (mu_aff/mu)^3, corrector with
 * r_c = t.*lam + dt_aff.*dlam_aff - sigma mu; separate primal (x, u, s, t) and dual
 * (lam, pi) step lengths, each min(1, 0.995 * the largest feasible one) (measured: 13.2
 * iterations on average instead of 14.5 with one common step on the benchmark's QPs).
 * Start: u = 0 clipped to its bounds, x simulated (so r_e = 0), s = 0, pi = 0,
 * t = max(G z + c, 0.1), lam = 1 for the input bounds and rho/2 for each of the three
 * inequalities of a soft row (their multipliers sum to rho when the row is violated).
 * Measured on the NMPC's real QPs (rho = 50 >> the cost's other terms): median 7 / 10
 * iterations (paper / stress cases) against 18 / 24 with t = max(Gz + c, 1), lam = 1.
 *
 * Warm start (lam0 has a positive entry for a present row, e.g. the last sample's multipliers
 * shifted one stage): lam = max(lam0, WARM_LAM sd) and t = max(G z + c, WARM_T sp) on the
 * present rows, the primal start as above.  Measured on the paper log's QPs: 4.0 iterations
 * on average instead of 7.7, the step 0.7x; the floors matter (WARM_LAM 5e-6 took 9 on
 * average: a guess too close to the last solution's complementarity stalls the centring).
 *
 * Termination: ||r_d||_inf <= tol * sd, max(||r_e||_inf, ||r_p||_inf) <= tol * sp and
 * the complementarity gap t'lam = m mu <= tol * sd (it bounds the objective's error), with
 * sd = max(|q|, |r|, |Q|, |R|, |S|, 1e-6 |rho|) (the cost's scale, 1 if that is 0; rho left
 * out: with rho = 50 on a cost of scale 1e-2 it made the tolerance 50x looser and u, whose
 * curvature is ~1e-7 in the real QPs, undetermined by ~10%; no floor at 1, so that scaling
 * the cost scales the tolerance) and
 * sp = max(1, |b|, |x0|, finite bounds) (the constraints' scale), all max-norms.  The
 * reported residual is max(||r_d||/sd, ||r_e, r_p||/sp, t'lam/sd).  The centring target
 * sigma mu is kept >= 0.1 tol sd / m: this bounds the barrier weights lam/t, which keeps the
 * condensed Riccati recursion accurate (without it, asking for a tolerance below what
 * rounding allows drives mu to 1e-20 and the reduced Hessians lose definiteness).
 * Status 2 (numerical failure): a non-finite residual (NaN/inf in the data or the
 * iterates) or a reduced Hessian that is not positive definite even with the fallback
 * regularisation (seen only when asking for tol ~1e-15, below rounding level).
 *
 * Implementation.  The body is in ocpqp_impl.h; this file instantiates it with run-time
 * sizes, ocpqp_casadi.c with compile-time sizes (about 2x faster: constant trip counts,
 * fully unrolled inner loops).  Workspace: only the caller's `work` (layout() carves it);
 * no allocation, no static mutable data, no I/O.  Data matrices are copied transposed once
 * per solve so that every product is in column (axpy) form; the Cholesky factors keep their
 * diagonal inverted, so the solves do not divide.
 * ---------------------------------------------------------------------------------------
 */
#include "ocpqp.h"

#include "ocpqp_impl.h" /* the solver body, here with run-time sizes */

size_t bmvsa_ocpqp_work_size(const bmvsa_ocpqp_dims* dims) { return layout(dims, 0, 0); }

void bmvsa_ocpqp_default_opts(bmvsa_ocpqp_opts* o) { qp_default_opts(o); }

int bmvsa_ocpqp_solve(const bmvsa_ocpqp_dims* dims, const double* const data[17],
                      double* const out[5], double* work) {
  return qp_solve(dims, data, out, work, 0, 0);
}

int bmvsa_ocpqp_solve_opts(const bmvsa_ocpqp_dims* dims, const double* const data[17],
                           double* const out[5], double* work, const bmvsa_ocpqp_opts* opts,
                           double* stats4) {
  return qp_solve(dims, data, out, work, opts, stats4);
}
