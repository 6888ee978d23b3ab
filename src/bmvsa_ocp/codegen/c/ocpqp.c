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
 * r_c = t.*lam + dt_aff.*dlam_aff - sigma mu; one common step length for all variables,
 * alpha = min(1, 0.995 * max feasible).  Start: u = 0 clipped to its bounds, x simulated,
 * s = 0, pi = 0, t = max(G z + c, 1), lam = 1.
 *
 * Termination: ||r_d||_inf <= tol * sd, max(||r_e||_inf, ||r_p||_inf) <= tol * sp and
 * the complementarity gap t'lam = m mu <= tol * sd (it bounds the objective's error), with sd = max(1, |q|, |r|, |rho|, |Q|, |R|, |S|) (the cost's scale) and
 * sp = max(1, |b|, |x0|, finite bounds) (the constraints' scale), all max-norms.  The
 * reported residual is max(||r_d||/sd, ||r_e, r_p||/sp, t'lam/sd).  The centring target
 * sigma mu is kept >= 0.1 tol sd / m: this bounds the barrier weights lam/t, which keeps the
 * condensed Riccati recursion accurate (without it, asking for a tolerance below what
 * rounding allows drives mu to 1e-20 and the reduced Hessians lose definiteness).
 * ---------------------------------------------------------------------------------------
 */
#include "ocpqp.h"

#include <math.h>
#ifdef BMVSA_OCPQP_DEBUG
#include <stdio.h>
#define DBG(...) fprintf(stderr, __VA_ARGS__)
#else
#define DBG(...) ((void)0)
#endif

#define BIG_BOUND 1e19

/* Pointers into the caller's workspace. */
typedef struct {
  double *x, *u, *s, *pi, *pin;
  double *t, *lam, *act, *dt, *dlam, *dta, *dlama, *w, *y, *rc, *rp;
  double *lo_u, *hi_u, *lo_g, *hi_g;
  double *dx, *du, *ds, *dg;
  double *fx, *fu, *fs, *gs, *g, *re;
  double *wg, *dd, *gx, *gu;
  double *P, *p, *L, *K, *kv;
  double *Qt, *St, *Rt, *PA, *PB, *h;
  double *zero;
} ws_t;

static size_t layout(const bmvsa_ocpqp_dims* d, double* base, ws_t* ws) {
  const size_t N = (size_t)d->N, nx = (size_t)d->nx, nu = (size_t)d->nu, ng = (size_t)d->ng;
  const size_t m = 2 * nu + 3 * ng;
  size_t off = 0, zmax = nx * nx * (N + 1);
#define CARVE(field, n)                     \
  do {                                      \
    if (base) ws->field = base + off;       \
    off += (n);                             \
  } while (0)
  CARVE(x, nx * (N + 1));
  CARVE(u, nu * N);
  CARVE(s, ng * N);
  CARVE(pi, nx * N);
  CARVE(pin, nx * N);
  CARVE(t, m * N);
  CARVE(lam, m * N);
  CARVE(act, m * N);
  CARVE(dt, m * N);
  CARVE(dlam, m * N);
  CARVE(dta, m * N);
  CARVE(dlama, m * N);
  CARVE(w, m * N);
  CARVE(y, m * N);
  CARVE(rc, m * N);
  CARVE(rp, m * N);
  CARVE(lo_u, nu * N);
  CARVE(hi_u, nu * N);
  CARVE(lo_g, ng * N);
  CARVE(hi_g, ng * N);
  CARVE(dx, nx * (N + 1));
  CARVE(du, nu * N);
  CARVE(ds, ng * N);
  CARVE(dg, ng * N);
  CARVE(fx, nx * (N + 1));
  CARVE(fu, nu * N);
  CARVE(fs, ng * N);
  CARVE(gs, ng * N);
  CARVE(g, ng * N);
  CARVE(re, nx * N);
  CARVE(wg, ng * N);
  CARVE(dd, ng * N);
  CARVE(gx, nx * (N + 1));
  CARVE(gu, nu * N);
  CARVE(P, nx * nx * (N + 1));
  CARVE(p, nx * (N + 1));
  CARVE(L, nu * nu * N);
  CARVE(K, nu * nx * N);
  CARVE(kv, nu * N);
  CARVE(Qt, nx * nx);
  CARVE(St, nu * nx);
  CARVE(Rt, nu * nu);
  CARVE(PA, nx * nx);
  CARVE(PB, nx * nu);
  CARVE(h, nx);
  if (ng * nx * N > zmax) zmax = ng * nx * N;
  if (ng * nu * N > zmax) zmax = ng * nu * N;
  if (nx * nu * N > zmax) zmax = nx * nu * N;
  if (m * N > zmax) zmax = m * N;
  CARVE(zero, zmax);
#undef CARVE
  return off;
}

size_t bmvsa_ocpqp_work_size(const bmvsa_ocpqp_dims* dims) { return layout(dims, 0, 0); }

void bmvsa_ocpqp_default_opts(bmvsa_ocpqp_opts* o) {
  o->tol = BMVSA_OCPQP_TOL;
  o->max_iter = BMVSA_OCPQP_MAX_ITER;
  o->reg = BMVSA_OCPQP_REG;
  o->reg_fallback = BMVSA_OCPQP_REG_FALLBACK;
  o->eps = BMVSA_OCPQP_EPS;
}

/* ---- small dense kernels (column-major) ---- */

/* y += M x, M m-by-n */
static void mv_add(int m, int n, const double* M, const double* x, double* y) {
  for (int j = 0; j < n; ++j) {
    const double xj = x[j];
    const double* c = M + (size_t)j * m;
    for (int i = 0; i < m; ++i) y[i] += c[i] * xj;
  }
}

/* y += M' x, M m-by-n */
static void mtv_add(int m, int n, const double* M, const double* x, double* y) {
  for (int j = 0; j < n; ++j) {
    const double* c = M + (size_t)j * m;
    double acc = 0.0;
    for (int i = 0; i < m; ++i) acc += c[i] * x[i];
    y[j] += acc;
  }
}

/* C = A B  (A m-by-k, B k-by-n) */
static void mm(int m, int k, int n, const double* A, const double* B, double* C) {
  for (int j = 0; j < n; ++j) {
    double* cj = C + (size_t)j * m;
    for (int i = 0; i < m; ++i) cj[i] = 0.0;
    for (int l = 0; l < k; ++l) {
      const double b = B[l + (size_t)j * k];
      const double* al = A + (size_t)l * m;
      for (int i = 0; i < m; ++i) cj[i] += al[i] * b;
    }
  }
}

/* C += A' B  (A k-by-m, B k-by-n, C m-by-n) */
static void mtm_add(int m, int k, int n, const double* A, const double* B, double* C) {
  for (int j = 0; j < n; ++j) {
    const double* bj = B + (size_t)j * k;
    for (int i = 0; i < m; ++i) {
      const double* ai = A + (size_t)i * k;
      double acc = 0.0;
      for (int l = 0; l < k; ++l) acc += ai[l] * bj[l];
      C[i + (size_t)j * m] += acc;
    }
  }
}

/* In-place lower Cholesky of the n-by-n matrix M (only the lower triangle is read);
 * returns 0 on success, 1 if a pivot is not positive and finite. */
static int chol(int n, double* M) {
  for (int j = 0; j < n; ++j) {
    double djj = M[j + (size_t)j * n];
    for (int l = 0; l < j; ++l) djj -= M[j + (size_t)l * n] * M[j + (size_t)l * n];
    if (!(djj > 0.0) || !(djj < INFINITY)) return 1;
    djj = sqrt(djj);
    M[j + (size_t)j * n] = djj;
    const double inv = 1.0 / djj;
    for (int i = j + 1; i < n; ++i) {
      double v = M[i + (size_t)j * n];
      for (int l = 0; l < j; ++l) v -= M[i + (size_t)l * n] * M[j + (size_t)l * n];
      M[i + (size_t)j * n] = v * inv;
    }
  }
  return 0;
}

/* x := L^{-1} x, L lower n-by-n */
static void trsv_ln(int n, const double* L, double* x) {
  for (int i = 0; i < n; ++i) {
    double v = x[i];
    for (int l = 0; l < i; ++l) v -= L[i + (size_t)l * n] * x[l];
    x[i] = v / L[i + (size_t)i * n];
  }
}

/* x := L^{-T} x, L lower n-by-n */
static void trsv_lt(int n, const double* L, double* x) {
  for (int i = n - 1; i >= 0; --i) {
    double v = x[i];
    for (int l = i + 1; l < n; ++l) v -= L[l + (size_t)i * n] * x[l];
    x[i] = v / L[i + (size_t)i * n];
  }
}

static double maxabs(size_t n, const double* v, double cur) {
  for (size_t i = 0; i < n; ++i) {
    const double a = fabs(v[i]);
    if (a > cur || a != a) cur = a; /* NaN propagates */
  }
  return cur;
}

/* ---- the solver ---- */

typedef struct {
  int N, nx, nu, ng, m;
  const double *A, *B, *b, *Q, *S, *R, *q, *r, *C, *D, *rho, *x0;
  double eps;
} prob_t;

/* Residuals at the current iterate: fills g, re, fx, fu, fs, rp; returns the max-norms of
 * the stationarity and primal residuals and the mean complementarity. */
static void residuals(const prob_t* pb, ws_t* ws, double* res_d, double* res_p, double* mu,
                      int m_act) {
  const int N = pb->N, nx = pb->nx, nu = pb->nu, ng = pb->ng, m = pb->m;
  double rd = 0.0, rpn = 0.0, comp = 0.0;
  for (int k = 0; k < N; ++k) {
    const double* xk = ws->x + (size_t)k * nx;
    const double* uk = ws->u + (size_t)k * nu;
    const double* sk = ws->s + (size_t)k * ng;
    const double* Ak = pb->A + (size_t)k * nx * nx;
    const double* Bk = pb->B + (size_t)k * nx * nu;
    const double* Ck = pb->C + (size_t)k * ng * nx;
    const double* Dk = pb->D + (size_t)k * ng * nu;
    const double* Sk = pb->S + (size_t)k * nu * nx;
    double* re = ws->re + (size_t)k * nx;
    double* g = ws->g + (size_t)k * ng;
    double* fu = ws->fu + (size_t)k * nu;
    double* fx = ws->fx + (size_t)k * nx;
    double* fs = ws->fs + (size_t)k * ng;
    const double* tk = ws->t + (size_t)k * m;
    const double* lk = ws->lam + (size_t)k * m;
    const double* ak = ws->act + (size_t)k * m;
    double* rp = ws->rp + (size_t)k * m;
    /* dynamics */
    for (int i = 0; i < nx; ++i) re[i] = pb->b[(size_t)k * nx + i] - xk[nx + i];
    mv_add(nx, nx, Ak, xk, re);
    mv_add(nx, nu, Bk, uk, re);
    rpn = maxabs((size_t)nx, re, rpn);
    /* g = C x + D u */
    for (int j = 0; j < ng; ++j) g[j] = 0.0;
    mv_add(ng, nx, Ck, xk, g);
    mv_add(ng, nu, Dk, uk, g);
    /* cost gradient */
    for (int i = 0; i < nu; ++i) fu[i] = pb->r[(size_t)k * nu + i];
    mv_add(nu, nu, pb->R + (size_t)k * nu * nu, uk, fu);
    mv_add(nu, nx, Sk, xk, fu);
    if (k > 0) {
      for (int i = 0; i < nx; ++i) fx[i] = pb->q[(size_t)k * nx + i];
      mv_add(nx, nx, pb->Q + (size_t)k * nx * nx, xk, fx);
      mtv_add(nu, nx, Sk, uk, fx);
    }
    for (int j = 0; j < ng; ++j) fs[j] = pb->rho[(size_t)k * ng + j] + pb->eps * sk[j];
    /* inequality values minus slacks */
    const double* lou = ws->lo_u + (size_t)k * nu;
    const double* hiu = ws->hi_u + (size_t)k * nu;
    const double* log_ = ws->lo_g + (size_t)k * ng;
    const double* hig = ws->hi_g + (size_t)k * ng;
    for (int i = 0; i < nu; ++i) {
      rp[i] = ak[i] * (uk[i] - lou[i] - tk[i]);
      rp[nu + i] = ak[nu + i] * (hiu[i] - uk[i] - tk[nu + i]);
    }
    const int o = 2 * nu;
    for (int j = 0; j < ng; ++j) {
      rp[o + j] = ak[o + j] * (g[j] + sk[j] - log_[j] - tk[o + j]);
      rp[o + ng + j] = ak[o + ng + j] * (hig[j] - g[j] + sk[j] - tk[o + ng + j]);
      rp[o + 2 * ng + j] = ak[o + 2 * ng + j] * (sk[j] - tk[o + 2 * ng + j]);
    }
    rpn = maxabs((size_t)m, rp, rpn);
    for (int i = 0; i < m; ++i) comp += ak[i] * tk[i] * lk[i];
  }
  /* terminal gradient */
  {
    double* fx = ws->fx + (size_t)N * nx;
    for (int i = 0; i < nx; ++i) fx[i] = pb->q[(size_t)N * nx + i];
    mv_add(nx, nx, pb->Q + (size_t)N * nx * nx, ws->x + (size_t)N * nx, fx);
  }
  /* stationarity r_d = grad f - G'lam + J'pi, into the scratch dg/dx/du (not yet used) */
  for (int k = 0; k < N; ++k) {
    const double* lk = ws->lam + (size_t)k * m;
    const double* pik = ws->pi + (size_t)k * nx; /* pi_{k+1} */
    double* vu = ws->du + (size_t)k * nu;
    double* vx = ws->dx + (size_t)k * nx;
    double* vg = ws->dg + (size_t)k * ng;
    for (int j = 0; j < ng; ++j) vg[j] = lk[2 * nu + ng + j] - lk[2 * nu + j];
    for (int i = 0; i < nu; ++i) vu[i] = ws->fu[(size_t)k * nu + i] - lk[i] + lk[nu + i];
    mtv_add(ng, nu, pb->D + (size_t)k * ng * nu, vg, vu);
    mtv_add(nx, nu, pb->B + (size_t)k * nx * nu, pik, vu);
    rd = maxabs((size_t)nu, vu, rd);
    if (k > 0) {
      for (int i = 0; i < nx; ++i) vx[i] = ws->fx[(size_t)k * nx + i] - pik[i - nx];
      mtv_add(ng, nx, pb->C + (size_t)k * ng * nx, vg, vx);
      mtv_add(nx, nx, pb->A + (size_t)k * nx * nx, pik, vx);
      rd = maxabs((size_t)nx, vx, rd);
    }
    for (int j = 0; j < ng; ++j) {
      const double v = ws->fs[(size_t)k * ng + j] - lk[2 * nu + j] - lk[2 * nu + ng + j] -
                       lk[2 * nu + 2 * ng + j];
      const double a = fabs(v);
      if (a > rd || a != a) rd = a;
    }
  }
  for (int i = 0; i < nx; ++i) {
    const double v = ws->fx[(size_t)N * nx + i] - ws->pi[(size_t)(N - 1) * nx + i];
    const double a = fabs(v);
    if (a > rd || a != a) rd = a;
  }
  *res_d = rd;
  *res_p = rpn;
  *mu = m_act > 0 ? comp / m_act : 0.0;
}

/* Matrix pass: condense the barrier weights w into the stage models and run the Riccati
 * factorisation.  Returns 0, or 1 if a factorisation failed even with the fallback. */
static int factor(const prob_t* pb, ws_t* ws, double reg, double reg_fb, int* n_fallback) {
  const int N = pb->N, nx = pb->nx, nu = pb->nu, ng = pb->ng, m = pb->m;
  const double eps = pb->eps;
  double* PN = ws->P + (size_t)N * nx * nx;
  const double* QN = pb->Q + (size_t)N * nx * nx;
  for (int i = 0; i < nx * nx; ++i) PN[i] = QN[i];
  for (int k = N - 1; k >= 0; --k) {
    const double* Ak = pb->A + (size_t)k * nx * nx;
    const double* Bk = pb->B + (size_t)k * nx * nu;
    const double* Ck = pb->C + (size_t)k * ng * nx;
    const double* Dk = pb->D + (size_t)k * ng * nu;
    const double* wk = ws->w + (size_t)k * m;
    const double* P1 = ws->P + (size_t)(k + 1) * nx * nx;
    double* Lk = ws->L + (size_t)k * nu * nu;
    double* Kk = ws->K + (size_t)k * nu * nx;
    double* wg = ws->wg + (size_t)k * ng;
    double* dd = ws->dd + (size_t)k * ng;
    double *Qt = ws->Qt, *St = ws->St, *Rt = ws->Rt, *PA = ws->PA, *PB = ws->PB;
    /* stage model with the barrier terms */
    for (int i = 0; i < nu * nu; ++i) Rt[i] = pb->R[(size_t)k * nu * nu + i];
    for (int i = 0; i < nu; ++i) Rt[i + (size_t)i * nu] += wk[i] + wk[nu + i];
    for (int i = 0; i < nu * nx; ++i) St[i] = pb->S[(size_t)k * nu * nx + i];
    if (k > 0)
      for (int i = 0; i < nx * nx; ++i) Qt[i] = pb->Q[(size_t)k * nx * nx + i];
    for (int j = 0; j < ng; ++j) {
      const double wl = wk[2 * nu + j], wu = wk[2 * nu + ng + j], wsl = wk[2 * nu + 2 * ng + j];
      const double d = wl + wu + wsl + eps;
      const double wj = (4.0 * wl * wu + (wl + wu) * (wsl + eps)) / d;
      dd[j] = d;
      wg[j] = wj;
      if (wj == 0.0) continue;
      for (int c = 0; c < nu; ++c) {
        const double dc = wj * Dk[j + (size_t)c * ng];
        for (int i = c; i < nu; ++i) Rt[i + (size_t)c * nu] += Dk[j + (size_t)i * ng] * dc;
      }
      for (int c = 0; c < nx; ++c) {
        const double cc = wj * Ck[j + (size_t)c * ng];
        for (int i = 0; i < nu; ++i) St[i + (size_t)c * nu] += Dk[j + (size_t)i * ng] * cc;
        if (k > 0)
          for (int i = c; i < nx; ++i) Qt[i + (size_t)c * nx] += Ck[j + (size_t)i * ng] * cc;
      }
    }
    /* Rbar = Rt + B'P B, Sbar = St + B'P A, Qbar = Qt + A'P A (lower triangles of Rt, Qt) */
    mm(nx, nx, nu, P1, Bk, PB);
    for (int c = 0; c < nu; ++c)
      for (int i = c; i < nu; ++i) {
        double acc = 0.0;
        for (int l = 0; l < nx; ++l) acc += Bk[l + (size_t)i * nx] * PB[l + (size_t)c * nx];
        Rt[i + (size_t)c * nu] += acc;
      }
    mm(nx, nx, nx, P1, Ak, PA);
    mtm_add(nu, nx, nx, Bk, PA, St);
    /* factor Rbar + reg I */
    int fail = 1;
    for (int attempt = 0; attempt < 2 && fail; ++attempt) {
      double rg = reg;
      if (attempt == 1) {
        double dmax = 1.0;
        for (int i = 0; i < nu; ++i) {
          const double a = fabs(Rt[i + (size_t)i * nu]);
          if (a > dmax) dmax = a;
        }
        rg = reg_fb * dmax;
        ++*n_fallback;
      }
      for (int i = 0; i < nu * nu; ++i) Lk[i] = Rt[i];
      for (int i = 0; i < nu; ++i) Lk[i + (size_t)i * nu] += rg;
      fail = chol(nu, Lk);
    }
    if (fail) return 1;
    /* M = L^{-1} Sbar (stored in K) */
    for (int c = 0; c < nx; ++c) {
      double* kc = Kk + (size_t)c * nu;
      for (int i = 0; i < nu; ++i) kc[i] = St[i + (size_t)c * nu];
      trsv_ln(nu, Lk, kc);
    }
    if (k > 0) {
      /* P_k = Qt + A'P A - M'M, lower triangle then mirrored */
      double* Pk = ws->P + (size_t)k * nx * nx;
      for (int c = 0; c < nx; ++c)
        for (int i = c; i < nx; ++i) {
          double acc = Qt[i + (size_t)c * nx];
          for (int l = 0; l < nx; ++l) acc += Ak[l + (size_t)i * nx] * PA[l + (size_t)c * nx];
          for (int l = 0; l < nu; ++l) acc -= Kk[l + (size_t)i * nu] * Kk[l + (size_t)c * nu];
          Pk[i + (size_t)c * nx] = acc;
          Pk[c + (size_t)i * nx] = acc;
        }
    }
  }
  return 0;
}

/* Vector pass and recovery: from ws->y (the inequalities' linear terms) and ws->rc, the
 * Newton direction dx, du, ds, pin (new pi), dt, dlam. */
static void direction(const prob_t* pb, ws_t* ws) {
  const int N = pb->N, nx = pb->nx, nu = pb->nu, ng = pb->ng, m = pb->m;
  /* condensed linear terms */
  for (int k = 0; k < N; ++k) {
    const double* yk = ws->y + (size_t)k * m;
    const double* wk = ws->w + (size_t)k * m;
    double* gs = ws->gs + (size_t)k * ng;
    double* gg = ws->dg + (size_t)k * ng; /* scratch */
    double* gu = ws->gu + (size_t)k * nu;
    double* gx = ws->gx + (size_t)k * nx;
    const int o = 2 * nu;
    for (int j = 0; j < ng; ++j) {
      gs[j] = ws->fs[(size_t)k * ng + j] + yk[o + j] + yk[o + ng + j] + yk[o + 2 * ng + j];
      gg[j] = (yk[o + j] - yk[o + ng + j]) -
              (wk[o + j] - wk[o + ng + j]) * gs[j] / ws->dd[(size_t)k * ng + j];
    }
    for (int i = 0; i < nu; ++i) gu[i] = ws->fu[(size_t)k * nu + i] + yk[i] - yk[nu + i];
    mtv_add(ng, nu, pb->D + (size_t)k * ng * nu, gg, gu);
    if (k > 0) {
      for (int i = 0; i < nx; ++i) gx[i] = ws->fx[(size_t)k * nx + i];
      mtv_add(ng, nx, pb->C + (size_t)k * ng * nx, gg, gx);
    }
  }
  /* backward */
  double* h = ws->h;
  for (int i = 0; i < nx; ++i) ws->p[(size_t)N * nx + i] = ws->fx[(size_t)N * nx + i];
  for (int k = N - 1; k >= 0; --k) {
    const double* P1 = ws->P + (size_t)(k + 1) * nx * nx;
    const double* p1 = ws->p + (size_t)(k + 1) * nx;
    double* kv = ws->kv + (size_t)k * nu;
    for (int i = 0; i < nx; ++i) h[i] = p1[i];
    mv_add(nx, nx, P1, ws->re + (size_t)k * nx, h);
    for (int i = 0; i < nu; ++i) kv[i] = ws->gu[(size_t)k * nu + i];
    mtv_add(nx, nu, pb->B + (size_t)k * nx * nu, h, kv); /* gu' */
    trsv_ln(nu, ws->L + (size_t)k * nu * nu, kv);        /* z = L^{-1} gu' */
    if (k > 0) {
      double* pk = ws->p + (size_t)k * nx;
      for (int i = 0; i < nx; ++i) pk[i] = ws->gx[(size_t)k * nx + i];
      mtv_add(nx, nx, pb->A + (size_t)k * nx * nx, h, pk);
      for (int i = 0; i < nu; ++i) h[i] = -kv[i]; /* h is free again: pk -= M'z */
      mtv_add(nu, nx, ws->K + (size_t)k * nu * nx, h, pk);
    }
  }
  /* forward */
  for (int i = 0; i < nx; ++i) ws->dx[i] = 0.0;
  for (int k = 0; k < N; ++k) {
    const double* dxk = ws->dx + (size_t)k * nx;
    double* duk = ws->du + (size_t)k * nu;
    double* dx1 = ws->dx + (size_t)(k + 1) * nx;
    double* pin = ws->pin + (size_t)k * nx;
    for (int i = 0; i < nu; ++i) duk[i] = -ws->kv[(size_t)k * nu + i];
    for (int j = 0; j < nx; ++j) {
      const double* mc = ws->K + (size_t)k * nu * nx + (size_t)j * nu;
      for (int i = 0; i < nu; ++i) duk[i] -= mc[i] * dxk[j];
    }
    trsv_lt(nu, ws->L + (size_t)k * nu * nu, duk); /* du = -L^{-T}(M dx + z) */
    for (int i = 0; i < nx; ++i) dx1[i] = ws->re[(size_t)k * nx + i];
    mv_add(nx, nx, pb->A + (size_t)k * nx * nx, dxk, dx1);
    mv_add(nx, nu, pb->B + (size_t)k * nx * nu, duk, dx1);
    for (int i = 0; i < nx; ++i) pin[i] = ws->p[(size_t)(k + 1) * nx + i];
    mv_add(nx, nx, ws->P + (size_t)(k + 1) * nx * nx, dx1, pin);
    /* slacks and inequalities */
    double* dg = ws->dg + (size_t)k * ng;
    double* dsk = ws->ds + (size_t)k * ng;
    for (int j = 0; j < ng; ++j) dg[j] = 0.0;
    mv_add(ng, nx, pb->C + (size_t)k * ng * nx, dxk, dg);
    mv_add(ng, nu, pb->D + (size_t)k * ng * nu, duk, dg);
    const double* wk = ws->w + (size_t)k * m;
    const int o = 2 * nu;
    for (int j = 0; j < ng; ++j)
      dsk[j] = (-ws->gs[(size_t)k * ng + j] - (wk[o + j] - wk[o + ng + j]) * dg[j]) /
               ws->dd[(size_t)k * ng + j];
    const double* ak = ws->act + (size_t)k * m;
    const double* rp = ws->rp + (size_t)k * m;
    const double* rc = ws->rc + (size_t)k * m;
    const double* tk = ws->t + (size_t)k * m;
    const double* lk = ws->lam + (size_t)k * m;
    double* dt = ws->dt + (size_t)k * m;
    double* dl = ws->dlam + (size_t)k * m;
    for (int i = 0; i < nu; ++i) {
      dt[i] = duk[i];
      dt[nu + i] = -duk[i];
    }
    for (int j = 0; j < ng; ++j) {
      dt[o + j] = dg[j] + dsk[j];
      dt[o + ng + j] = -dg[j] + dsk[j];
      dt[o + 2 * ng + j] = dsk[j];
    }
    for (int i = 0; i < m; ++i) {
      dt[i] = ak[i] * (dt[i] + rp[i]);
      dl[i] = -ak[i] * (rc[i] + lk[i] * dt[i]) / tk[i];
    }
  }
}

/* Largest a in (0, 1] with t + a dt >= 0 and lam + a dlam >= 0 (present rows only). */
static double max_step(size_t n, const double* act, const double* t, const double* dt,
                       const double* l, const double* dl) {
  double a = 1.0;
  for (size_t i = 0; i < n; ++i) {
    if (act[i] == 0.0) continue;
    if (dt[i] < 0.0 && a * dt[i] < -t[i]) a = -t[i] / dt[i];
    if (dl[i] < 0.0 && a * dl[i] < -l[i]) a = -l[i] / dl[i];
  }
  return a;
}

static const double* in_or_zero(const double* p, const double* zero) { return p ? p : zero; }

int bmvsa_ocpqp_solve(const bmvsa_ocpqp_dims* dims, const double* const data[16],
                      double* const out[4], double* work) {
  return bmvsa_ocpqp_solve_opts(dims, data, out, work, 0, 0);
}

int bmvsa_ocpqp_solve_opts(const bmvsa_ocpqp_dims* dims, const double* const data[16],
                           double* const out[4], double* work, const bmvsa_ocpqp_opts* opts,
                           double* stats4) {
  bmvsa_ocpqp_opts o;
  if (opts)
    o = *opts;
  else
    bmvsa_ocpqp_default_opts(&o);
  ws_t ws;
  layout(dims, work, &ws);
  const int N = dims->N, nx = dims->nx, nu = dims->nu, ng = dims->ng;
  const int m = 2 * nu + 3 * ng;
  const size_t nI = (size_t)m * N;
  {
    const size_t nz = (size_t)(work + bmvsa_ocpqp_work_size(dims) - ws.zero);
    for (size_t i = 0; i < nz; ++i) ws.zero[i] = 0.0;
  }
  prob_t pb;
  pb.N = N;
  pb.nx = nx;
  pb.nu = nu;
  pb.ng = ng;
  pb.m = m;
  pb.A = in_or_zero(data[BMVSA_OCPQP_A], ws.zero);
  pb.B = in_or_zero(data[BMVSA_OCPQP_B], ws.zero);
  pb.b = in_or_zero(data[BMVSA_OCPQP_b], ws.zero);
  pb.Q = in_or_zero(data[BMVSA_OCPQP_Q], ws.zero);
  pb.S = in_or_zero(data[BMVSA_OCPQP_S], ws.zero);
  pb.R = in_or_zero(data[BMVSA_OCPQP_R], ws.zero);
  pb.q = in_or_zero(data[BMVSA_OCPQP_q], ws.zero);
  pb.r = in_or_zero(data[BMVSA_OCPQP_r], ws.zero);
  pb.C = in_or_zero(data[BMVSA_OCPQP_C], ws.zero);
  pb.D = in_or_zero(data[BMVSA_OCPQP_D], ws.zero);
  pb.rho = in_or_zero(data[BMVSA_OCPQP_rho], ws.zero);
  pb.x0 = in_or_zero(data[BMVSA_OCPQP_x0], ws.zero);
  pb.eps = o.eps;
  const double* lg = in_or_zero(data[BMVSA_OCPQP_lg], ws.zero);
  const double* ug = in_or_zero(data[BMVSA_OCPQP_ug], ws.zero);
  const double* lbu = in_or_zero(data[BMVSA_OCPQP_lbu], ws.zero);
  const double* ubu = in_or_zero(data[BMVSA_OCPQP_ubu], ws.zero);

  /* present bounds, scales */
  double sp = 1.0, sd = 1.0;
  int m_act = 0;
  for (int k = 0; k < N; ++k) {
    double* ak = ws.act + (size_t)k * m;
    for (int i = 0; i < nu; ++i) {
      const size_t id = (size_t)k * nu + i;
      const double lo = lbu[id], hi = ubu[id];
      ak[i] = fabs(lo) < BIG_BOUND ? 1.0 : 0.0;
      ak[nu + i] = fabs(hi) < BIG_BOUND ? 1.0 : 0.0;
      ws.lo_u[id] = ak[i] != 0.0 ? lo : 0.0;
      ws.hi_u[id] = ak[nu + i] != 0.0 ? hi : 0.0;
    }
    for (int j = 0; j < ng; ++j) {
      const size_t id = (size_t)k * ng + j;
      const double lo = lg[id], hi = ug[id];
      ak[2 * nu + j] = fabs(lo) < BIG_BOUND ? 1.0 : 0.0;
      ak[2 * nu + ng + j] = fabs(hi) < BIG_BOUND ? 1.0 : 0.0;
      ak[2 * nu + 2 * ng + j] = 1.0;
      ws.lo_g[id] = ak[2 * nu + j] != 0.0 ? lo : 0.0;
      ws.hi_g[id] = ak[2 * nu + ng + j] != 0.0 ? hi : 0.0;
    }
    for (int i = 0; i < m; ++i) m_act += ak[i] != 0.0;
  }
  sp = maxabs((size_t)nu * N, ws.lo_u, sp);
  sp = maxabs((size_t)nu * N, ws.hi_u, sp);
  sp = maxabs((size_t)ng * N, ws.lo_g, sp);
  sp = maxabs((size_t)ng * N, ws.hi_g, sp);
  sp = maxabs((size_t)nx * N, pb.b, sp);
  sp = maxabs((size_t)nx, pb.x0, sp);
  sd = maxabs((size_t)nx * (N + 1), pb.q, sd);
  sd = maxabs((size_t)nu * N, pb.r, sd);
  sd = maxabs((size_t)ng * N, pb.rho, sd);
  sd = maxabs((size_t)nx * nx * (N + 1), pb.Q, sd);
  sd = maxabs((size_t)nu * nu * N, pb.R, sd);
  sd = maxabs((size_t)nu * nx * N, pb.S, sd);

  /* starting point */
  for (int i = 0; i < nx; ++i) ws.x[i] = pb.x0[i];
  for (int k = 0; k < N; ++k) {
    for (int i = 0; i < nu; ++i) {
      const size_t id = (size_t)k * nu + i;
      const double* ak = ws.act + (size_t)k * m;
      double v = 0.0;
      if (ak[i] != 0.0 && ak[nu + i] != 0.0 && !(ws.lo_u[id] < 0.0 && ws.hi_u[id] > 0.0))
        v = 0.5 * (ws.lo_u[id] + ws.hi_u[id]);
      else if (ak[i] != 0.0 && v < ws.lo_u[id])
        v = ws.lo_u[id];
      else if (ak[nu + i] != 0.0 && v > ws.hi_u[id])
        v = ws.hi_u[id];
      ws.u[id] = v;
    }
    double* x1 = ws.x + (size_t)(k + 1) * nx;
    for (int i = 0; i < nx; ++i) x1[i] = pb.b[(size_t)k * nx + i];
    mv_add(nx, nx, pb.A + (size_t)k * nx * nx, ws.x + (size_t)k * nx, x1);
    mv_add(nx, nu, pb.B + (size_t)k * nx * nu, ws.u + (size_t)k * nu, x1);
  }
  for (size_t i = 0; i < (size_t)ng * N; ++i) ws.s[i] = 0.0;
  for (size_t i = 0; i < (size_t)nx * N; ++i) ws.pi[i] = 0.0;
  for (size_t i = 0; i < nI; ++i) {
    ws.t[i] = 1.0;
    ws.lam[i] = 0.0;
  }
  {
    double rd, rpn, mu;
    residuals(&pb, &ws, &rd, &rpn, &mu, m_act); /* rp = G z + c - 1 where present */
    for (size_t i = 0; i < nI; ++i) {
      if (ws.act[i] == 0.0) continue;
      const double v = ws.rp[i] + 1.0;
      ws.t[i] = v > 1.0 ? v : 1.0;
      ws.lam[i] = 1.0;
    }
  }

  /* the smallest centring target: a tenth of the tolerance on the gap, spread over the rows */
  const double mu_min = m_act > 0 ? 0.1 * o.tol * sd / m_act : 0.0;
  int status = BMVSA_OCPQP_MAX_ITER_REACHED, iter = 0, n_fallback = 0;
  double resid = INFINITY;
  for (;;) {
    double rd, rpn, mu;
    residuals(&pb, &ws, &rd, &rpn, &mu, m_act);
    const double gap = mu * m_act; /* = t'lam */
    resid = rd / sd;
    if (rpn / sp > resid) resid = rpn / sp;
    if (gap / sd > resid) resid = gap / sd;
    DBG("it %2d rd %.3e rp %.3e mu %.3e fb %d\n", iter, rd, rpn, mu, n_fallback);
    if (!(resid < INFINITY)) {
      status = BMVSA_OCPQP_NUMERICAL_FAILURE;
      break;
    }
    if (rd <= o.tol * sd && rpn <= o.tol * sp && gap <= o.tol * sd) {
      status = BMVSA_OCPQP_CONVERGED;
      break;
    }
    if (iter >= o.max_iter) break;
    ++iter;
    /* barrier weights and the Riccati factorisation */
    for (size_t i = 0; i < nI; ++i) ws.w[i] = ws.act[i] * ws.lam[i] / ws.t[i];
    if (factor(&pb, &ws, o.reg, o.reg_fallback, &n_fallback)) {
      status = BMVSA_OCPQP_NUMERICAL_FAILURE;
      break;
    }
    /* predictor */
    for (size_t i = 0; i < nI; ++i) {
      ws.rc[i] = ws.act[i] * ws.t[i] * ws.lam[i];
      ws.y[i] = ws.act[i] * ws.lam[i] * ws.rp[i] / ws.t[i];
    }
    direction(&pb, &ws);
    double alpha = max_step(nI, ws.act, ws.t, ws.dt, ws.lam, ws.dlam);
    double sigma = 0.0;
    if (m_act > 0 && mu > 0.0) {
      double mu_aff = 0.0;
      for (size_t i = 0; i < nI; ++i)
        mu_aff += ws.act[i] * (ws.t[i] + alpha * ws.dt[i]) * (ws.lam[i] + alpha * ws.dlam[i]);
      mu_aff /= m_act;
      sigma = mu_aff / mu;
      sigma = sigma * sigma * sigma;
      if (sigma > 1.0) sigma = 1.0;
    }
    /* corrector; the centring target is kept above mu_min so that the barrier weights
     * stay bounded (~1/mu_min) once the residuals have stalled at rounding level */
    if (sigma * mu < mu_min) sigma = mu > 0.0 ? mu_min / mu : 0.0;
    if (sigma > 1.0) sigma = 1.0;
    for (size_t i = 0; i < nI; ++i) {
      ws.dta[i] = ws.dt[i];
      ws.dlama[i] = ws.dlam[i];
    }
    for (size_t i = 0; i < nI; ++i) {
      const double rc = ws.act[i] * (ws.t[i] * ws.lam[i] + ws.dta[i] * ws.dlama[i] - sigma * mu);
      ws.rc[i] = rc;
      ws.y[i] = ws.act[i] * (-ws.lam[i] + (rc + ws.lam[i] * ws.rp[i]) / ws.t[i]);
    }
    direction(&pb, &ws);
    alpha = max_step(nI, ws.act, ws.t, ws.dt, ws.lam, ws.dlam);
    alpha = alpha < 1.0 ? 0.995 * alpha : 1.0;
    DBG("   sigma %.3e alpha %.3e\n", sigma, alpha);
    /* update */
    for (size_t i = (size_t)nx; i < (size_t)nx * (N + 1); ++i) ws.x[i] += alpha * ws.dx[i];
    for (size_t i = 0; i < (size_t)nu * N; ++i) ws.u[i] += alpha * ws.du[i];
    for (size_t i = 0; i < (size_t)ng * N; ++i) ws.s[i] += alpha * ws.ds[i];
    for (size_t i = 0; i < (size_t)nx * N; ++i) ws.pi[i] += alpha * (ws.pin[i] - ws.pi[i]);
    for (size_t i = 0; i < nI; ++i) {
      if (ws.act[i] == 0.0) continue;
      ws.t[i] += alpha * ws.dt[i];
      ws.lam[i] += alpha * ws.dlam[i];
      /* guard against an exact zero from rounding */
      if (!(ws.t[i] > 0.0)) ws.t[i] = 1e-300;
      if (!(ws.lam[i] > 0.0)) ws.lam[i] = 1e-300;
    }
  }

  if (out) {
    if (out[0])
      for (size_t i = 0; i < (size_t)nu * N; ++i) out[0][i] = ws.u[i];
    if (out[1])
      for (size_t i = 0; i < (size_t)nx * (N + 1); ++i) out[1][i] = ws.x[i];
    if (out[2])
      for (size_t i = 0; i < (size_t)ng * N; ++i) out[2][i] = ws.s[i];
    if (out[3]) {
      out[3][0] = status;
      out[3][1] = iter;
      out[3][2] = resid;
    }
  }
  if (stats4) {
    stats4[0] = status;
    stats4[1] = iter;
    stats4[2] = resid;
    stats4[3] = n_fallback;
  }
  return status;
}
