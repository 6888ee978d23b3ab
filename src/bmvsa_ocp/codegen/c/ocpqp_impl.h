/* ocpqp_impl.h: the body of the OCP-QP interior-point solver (the algorithm is written out
 * at the top of ocpqp.c), as static functions, included by
 *   ocpqp.c          with run-time sizes (the plain API of ocpqp.h), and
 *   ocpqp_casadi.c   with the sizes fixed at compile time (QP_FIXED_N, QP_FIXED_NX,
 *                    QP_FIXED_NU, QP_FIXED_NG defined before inclusion): every loop then
 *                    has a constant trip count, which the compiler unrolls and vectorises.
 * Not a public header; everything here is static.
 */
#ifndef BMVSA_OCPQP_IMPL_H
#define BMVSA_OCPQP_IMPL_H

#include <math.h>
#include <stddef.h>

#include "ocpqp.h"

#ifdef BMVSA_OCPQP_DEBUG
#include <stdio.h>
#define DBG(...) fprintf(stderr, __VA_ARGS__)
#else
#define DBG(...) ((void)0)
#endif

/* with fixed sizes, the short inner loops are unrolled completely (GCC >= 8 honours this at
 * -O1/-O2, where it would not unroll on its own) so that the vectors stay in registers */
#if defined(QP_FIXED_NX) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 8
#define QP_UNROLL _Pragma("GCC unroll 16")
#else
#define QP_UNROLL
#endif

#if defined(__GNUC__)
#define QP_INLINE __attribute__((always_inline)) inline
#else
#define QP_INLINE inline
#endif

/* fraction to the boundary, starting slacks and multipliers (tuning knobs, also settable
 * as -DBMVSA_OCPQP_TAU=..., _T0, _LAM0, _START_RHO) */
#if defined(BMVSA_OCPQP_TAU) && !defined(QP_TAU)
#define QP_TAU BMVSA_OCPQP_TAU
#endif
#if defined(BMVSA_OCPQP_T0) && !defined(QP_T0)
#define QP_T0 BMVSA_OCPQP_T0
#endif
#if defined(BMVSA_OCPQP_LAM0) && !defined(QP_LAM0)
#define QP_LAM0 BMVSA_OCPQP_LAM0
#endif
#if defined(BMVSA_OCPQP_START_RHO) && !defined(QP_START_RHO)
#define QP_START_RHO BMVSA_OCPQP_START_RHO
#endif
#ifndef QP_TAU
#define QP_TAU 0.995
#endif
#ifndef QP_T0
#define QP_T0 0.1
#endif
#ifndef QP_LAM0
#define QP_LAM0 1.0
#endif

#ifdef QP_FIXED_N
#define QP_DIM_N(d) (QP_FIXED_N)
#else
#define QP_DIM_N(d) ((d)->N)
#endif
#ifdef QP_FIXED_NX
#define QP_DIM_NX(d) (QP_FIXED_NX)
#else
#define QP_DIM_NX(d) ((d)->nx)
#endif
#ifdef QP_FIXED_NU
#define QP_DIM_NU(d) (QP_FIXED_NU)
#else
#define QP_DIM_NU(d) ((d)->nu)
#endif
#ifdef QP_FIXED_NG
#define QP_DIM_NG(d) (QP_FIXED_NG)
#else
#define QP_DIM_NG(d) ((d)->ng)
#endif


#define BIG_BOUND 1e19

/* Pointers into the caller's workspace. */
typedef struct {
  double *x, *u, *s, *pi, *pin;
  double *t, *tinv, *lam, *laminv, *act, *dt, *dlam, *dta, *dlama, *w, *y, *rc, *rp;
  double *lo_u, *hi_u, *lo_g, *hi_g;
  double *dx, *du, *ds, *dg;
  double *fx, *fu, *fs, *gs, *g, *re;
  double *wg, *dd, *gx, *gu;
  double *P, *p, *L, *K, *kv;
  double *At, *Bt, *Ct, *Dt, *Sdt; /* transposed copies of the data (A', B', C', D', S') */
  double *Qt, *St, *Rt, *PA, *PB, *h, *WC, *WD;
  double *zero;
} ws_t;

static void qp_default_opts(bmvsa_ocpqp_opts* o) {
  o->tol = BMVSA_OCPQP_TOL;
  o->max_iter = BMVSA_OCPQP_MAX_ITER;
  o->reg = BMVSA_OCPQP_REG;
  o->reg_fallback = BMVSA_OCPQP_REG_FALLBACK;
  o->eps = BMVSA_OCPQP_EPS;
}

static size_t layout(const bmvsa_ocpqp_dims* d, double* base, ws_t* ws) {
  const size_t N = (size_t)QP_DIM_N(d), nx = (size_t)QP_DIM_NX(d), nu = (size_t)QP_DIM_NU(d),
               ng = (size_t)QP_DIM_NG(d);
  const size_t m = 2 * nu + 3 * ng;
  size_t off = 0, zmax = nx * nx * (N + 1);
  (void)d; /* unused when the sizes are fixed */
#define CARVE(field, n)                     \
  do {                                      \
    if (ws) ws->field = base + off;         \
    off += (n);                             \
  } while (0)
  CARVE(x, nx * (N + 1));
  CARVE(u, nu * N);
  CARVE(s, ng * N);
  CARVE(pi, nx * N);
  CARVE(pin, nx * N);
  CARVE(t, m * N);
  CARVE(tinv, m * N); /* act / t */
  CARVE(laminv, m * N); /* act / lam */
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
  CARVE(K, nx * nu * N); /* M' = Sbar' L^{-T} per stage */
  CARVE(kv, nu * N);
  CARVE(At, nx * nx * N);
  CARVE(Bt, nu * nx * N);
  CARVE(Ct, nx * ng * N);
  CARVE(Dt, nu * ng * N);
  CARVE(Sdt, nx * nu * N);
  CARVE(Qt, nx * nx);
  CARVE(St, nu * nx);
  CARVE(Rt, nu * nu);
  CARVE(PA, nx * nx);
  CARVE(PB, nx * nu);
  CARVE(h, nx);
  CARVE(WC, ng * nx);
  CARVE(WD, ng * nu);
  if (ng * nx * N > zmax) zmax = ng * nx * N;
  if (ng * nu * N > zmax) zmax = ng * nu * N;
  if (nx * nu * N > zmax) zmax = nx * nu * N;
  if (m * N > zmax) zmax = m * N;
  CARVE(zero, zmax);
#undef CARVE
  return off;
}

/* ---- small dense kernels (column-major) ---- */

/* y += M x, M m-by-n */
QP_INLINE static void mv_add(int m, int n, const double* restrict M, const double* restrict x,
                             double* restrict y) {
  QP_UNROLL for (int j = 0; j < n; ++j) {
    const double xj = x[j];
    const double* c = M + (size_t)j * m;
    QP_UNROLL for (int i = 0; i < m; ++i) y[i] += c[i] * xj;
  }
}

/* y += a x */
QP_INLINE static void axpy(int n, double a, const double* restrict x, double* restrict y) {
  QP_UNROLL for (int i = 0; i < n; ++i) y[i] += a * x[i];
}

/* C = A B  (A m-by-k, B k-by-n) */
QP_INLINE static void mm(int m, int k, int n, const double* restrict A,
                         const double* restrict B, double* restrict C) {
  QP_UNROLL for (int j = 0; j < n; ++j) {
    double* cj = C + (size_t)j * m;
    QP_UNROLL for (int i = 0; i < m; ++i) cj[i] = 0.0;
    QP_UNROLL for (int l = 0; l < k; ++l) {
      const double b = B[l + (size_t)j * k];
      const double* al = A + (size_t)l * m;
      QP_UNROLL for (int i = 0; i < m; ++i) cj[i] += al[i] * b;
    }
  }
}

/* C += A B  (A m-by-k, B k-by-n) */
QP_INLINE static void mm_add(int m, int k, int n, const double* restrict A,
                             const double* restrict B, double* restrict C) {
  QP_UNROLL for (int j = 0; j < n; ++j) {
    double* cj = C + (size_t)j * m;
    QP_UNROLL for (int l = 0; l < k; ++l) {
      const double b = B[l + (size_t)j * k];
      const double* al = A + (size_t)l * m;
      QP_UNROLL for (int i = 0; i < m; ++i) cj[i] += al[i] * b;
    }
  }
}

/* T = M' (M m-by-n) */
QP_INLINE static void transpose(int m, int n, const double* M, double* T) {
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i) T[j + (size_t)i * n] = M[i + (size_t)j * m];
}

/* In-place lower Cholesky of the n-by-n matrix M (only the lower triangle is read), the
 * diagonal of the factor stored as its reciprocal (the solves multiply); returns 0 on success, 1 if a pivot is not positive and finite. */
QP_INLINE static int chol(int n, double* M) {
  for (int j = 0; j < n; ++j) {
    double djj = M[j + (size_t)j * n];
    for (int l = 0; l < j; ++l) djj -= M[j + (size_t)l * n] * M[j + (size_t)l * n];
    if (!(djj > 0.0) || !(djj < INFINITY)) return 1;
    const double inv = 1.0 / sqrt(djj);
    M[j + (size_t)j * n] = inv; /* the diagonal is stored inverted */
    for (int i = j + 1; i < n; ++i) {
      double v = M[i + (size_t)j * n];
      for (int l = 0; l < j; ++l) v -= M[i + (size_t)l * n] * M[j + (size_t)l * n];
      M[i + (size_t)j * n] = v * inv;
    }
  }
  return 0;
}

/* x := L^{-1} x, L lower n-by-n with its diagonal stored inverted (chol) */
QP_INLINE static void trsv_ln(int n, const double* L, double* x) {
  QP_UNROLL for (int i = 0; i < n; ++i) {
    double v = x[i];
    QP_UNROLL for (int l = 0; l < i; ++l) v -= L[i + (size_t)l * n] * x[l];
    x[i] = v * L[i + (size_t)i * n];
  }
}

/* x := L^{-T} x, L as for trsv_ln */
QP_INLINE static void trsv_lt(int n, const double* L, double* x) {
  QP_UNROLL for (int i = n - 1; i >= 0; --i) {
    double v = x[i];
    QP_UNROLL for (int l = i + 1; l < n; ++l) v -= L[l + (size_t)i * n] * x[l];
    x[i] = v * L[i + (size_t)i * n];
  }
}

QP_INLINE static double maxabs(size_t n, const double* restrict v, double cur) {
  double m0 = cur, m1 = cur, chk = 0.0; /* chk: non-finite if any entry is */
  size_t i = 0;
  for (; i + 2 <= n; i += 2) {
    const double a0 = fabs(v[i]), a1 = fabs(v[i + 1]);
    m0 = a0 > m0 ? a0 : m0;
    m1 = a1 > m1 ? a1 : m1;
    chk += a0 + a1;
  }
  for (; i < n; ++i) {
    const double a0 = fabs(v[i]);
    m0 = a0 > m0 ? a0 : m0;
    chk += a0;
  }
  m0 = m1 > m0 ? m1 : m0;
  return chk - chk == 0.0 ? m0 : NAN;
}

/* ---- the solver ---- */

typedef struct {
  int N, nx, nu, ng;
  const double *A, *B, *b, *Q, *S, *R, *q, *r, *C, *D, *rho, *x0;
  double eps;
} prob_t;

/* Residuals at the current iterate: fills g, re, fx, fu, fs, rp; returns the max-norms of
 * the stationarity and primal residuals and the mean complementarity. */
static void residuals(const prob_t* pb, ws_t* ws, double* res_d, double* res_p, double* mu,
                      int m_act) {
  const int N = QP_DIM_N(pb), nx = QP_DIM_NX(pb), nu = QP_DIM_NU(pb), ng = QP_DIM_NG(pb);
  const int m = 2 * nu + 3 * ng;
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
      mv_add(nx, nu, ws->Sdt + (size_t)k * nx * nu, uk, fx);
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
    mv_add(nu, ng, ws->Dt + (size_t)k * ng * nu, vg, vu);
    mv_add(nu, nx, ws->Bt + (size_t)k * nx * nu, pik, vu);
    rd = maxabs((size_t)nu, vu, rd);
    if (k > 0) {
      for (int i = 0; i < nx; ++i) vx[i] = ws->fx[(size_t)k * nx + i] - pik[i - nx];
      mv_add(nx, ng, ws->Ct + (size_t)k * ng * nx, vg, vx);
      mv_add(nx, nx, ws->At + (size_t)k * nx * nx, pik, vx);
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
 * factorisation.  Returns 0, or 1 if a factorisation failed even with the fallback.
 * All products are in column (axpy) form on the transposed data copies, so that the inner
 * loops are independent updates the compiler vectorises (no dot-product reductions). */
static int factor(const prob_t* pb, ws_t* ws, double reg, double reg_fb, int* n_fallback) {
  const int N = QP_DIM_N(pb), nx = QP_DIM_NX(pb), nu = QP_DIM_NU(pb), ng = QP_DIM_NG(pb);
  const int m = 2 * nu + 3 * ng;
  const double eps = pb->eps;
  double* PN = ws->P + (size_t)N * nx * nx;
  const double* QN = pb->Q + (size_t)N * nx * nx;
  for (int i = 0; i < nx * nx; ++i) PN[i] = QN[i];
  for (int k = N - 1; k >= 0; --k) {
    const double* Ak = pb->A + (size_t)k * nx * nx;
    const double* Bk = pb->B + (size_t)k * nx * nu;
    const double* At = ws->At + (size_t)k * nx * nx;
    const double* Bt = ws->Bt + (size_t)k * nu * nx;
    const double* Ct = ws->Ct + (size_t)k * nx * ng;
    const double* Dt = ws->Dt + (size_t)k * nu * ng;
    const double* wk = ws->w + (size_t)k * m;
    const double* P1 = ws->P + (size_t)(k + 1) * nx * nx;
    double* Lk = ws->L + (size_t)k * nu * nu;
    double* Mt = ws->K + (size_t)k * nx * nu;
    double* wg = ws->wg + (size_t)k * ng;
    double* dd = ws->dd + (size_t)k * ng;
    double *Qt = ws->Qt, *G = ws->St, *Rt = ws->Rt, *PA = ws->PA, *PB = ws->PB;
    /* stage model with the barrier terms: Rt, G = St' (nx x nu), Qt */
    for (int i = 0; i < nu * nu; ++i) Rt[i] = pb->R[(size_t)k * nu * nu + i];
    for (int i = 0; i < nu; ++i) Rt[i + (size_t)i * nu] += wk[i] + wk[nu + i];
    for (int i = 0; i < nx * nu; ++i) G[i] = ws->Sdt[(size_t)k * nx * nu + i];
    if (k > 0)
      for (int i = 0; i < nx * nx; ++i) Qt[i] = pb->Q[(size_t)k * nx * nx + i];
    for (int j = 0; j < ng; ++j) {
      const double wl = wk[2 * nu + j], wu = wk[2 * nu + ng + j], wsl = wk[2 * nu + 2 * ng + j];
      const double dinv = 1.0 / (wl + wu + wsl + eps);
      const double wj = (4.0 * wl * wu + (wl + wu) * (wsl + eps)) * dinv;
      dd[j] = dinv; /* 1 / d */
      wg[j] = wj;
    }
    /* + [C D]' diag(wg) [C D], as products with WC = diag(wg) C, WD = diag(wg) D */
    {
      const double* Ck = pb->C + (size_t)k * ng * nx;
      const double* Dk = pb->D + (size_t)k * ng * nu;
      double *WC = ws->WC, *WD = ws->WD;
      for (int c = 0; c < nx; ++c)
        for (int j = 0; j < ng; ++j) WC[j + (size_t)c * ng] = wg[j] * Ck[j + (size_t)c * ng];
      for (int c = 0; c < nu; ++c)
        for (int j = 0; j < ng; ++j) WD[j + (size_t)c * ng] = wg[j] * Dk[j + (size_t)c * ng];
      mm_add(nu, ng, nu, Dt, WD, Rt);
      mm_add(nx, ng, nu, Ct, WD, G);
      if (k > 0) mm_add(nx, ng, nx, Ct, WC, Qt);
    }
    /* PB = P B;  Rbar = Rt + B'PB;  G = Sbar' = St' + A'PB */
    mm(nx, nx, nu, P1, Bk, PB);
    mm_add(nu, nx, nu, Bt, PB, Rt);
    mm_add(nx, nx, nu, At, PB, G);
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
    /* M' = G L^{-T}: column i of M' = (G[:, i] - sum_{l<i} M'[:, l] L[i, l]) / L[i, i] */
    QP_UNROLL for (int i = 0; i < nu; ++i) {
      double* mi = Mt + (size_t)i * nx;
      for (int r = 0; r < nx; ++r) mi[r] = G[r + (size_t)i * nx];
      QP_UNROLL for (int l = 0; l < i; ++l) {
        const double f = Lk[i + (size_t)l * nu];
        const double* ml = Mt + (size_t)l * nx;
        axpy(nx, -f, ml, mi);
      }
      const double inv = Lk[i + (size_t)i * nu]; /* 1 / L_ii */
      for (int r = 0; r < nx; ++r) mi[r] *= inv;
    }
    if (k > 0) {
      /* P_k = Qt + A'(P A) - M'M, then symmetrised */
      double* Pk = ws->P + (size_t)k * nx * nx;
      mm(nx, nx, nx, P1, Ak, PA);
      for (int i = 0; i < nx * nx; ++i) Pk[i] = Qt[i];
      mm_add(nx, nx, nx, At, PA, Pk);
      QP_UNROLL for (int c = 0; c < nx; ++c)
        QP_UNROLL for (int l = 0; l < nu; ++l) {
          const double f = Mt[c + (size_t)l * nx];
          const double* ml = Mt + (size_t)l * nx;
          axpy(nx, -f, ml, Pk + (size_t)c * nx);
        }
      for (int c = 0; c < nx; ++c)
        for (int i = c + 1; i < nx; ++i) {
          const double v = 0.5 * (Pk[i + (size_t)c * nx] + Pk[c + (size_t)i * nx]);
          Pk[i + (size_t)c * nx] = v;
          Pk[c + (size_t)i * nx] = v;
        }
    }
  }
  return 0;
}

/* Vector pass and recovery: from ws->y (the inequalities' linear terms) and ws->rc, the
 * Newton direction dx, du, ds, pin (new pi), dt, dlam. */
static void direction(const prob_t* pb, ws_t* ws, int with_pi) {
  const int N = QP_DIM_N(pb), nx = QP_DIM_NX(pb), nu = QP_DIM_NU(pb), ng = QP_DIM_NG(pb);
  const int m = 2 * nu + 3 * ng;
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
              (wk[o + j] - wk[o + ng + j]) * gs[j] * ws->dd[(size_t)k * ng + j];
    }
    for (int i = 0; i < nu; ++i) gu[i] = ws->fu[(size_t)k * nu + i] + yk[i] - yk[nu + i];
    mv_add(nu, ng, ws->Dt + (size_t)k * ng * nu, gg, gu);
    if (k > 0) {
      for (int i = 0; i < nx; ++i) gx[i] = ws->fx[(size_t)k * nx + i];
      mv_add(nx, ng, ws->Ct + (size_t)k * ng * nx, gg, gx);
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
    mv_add(nu, nx, ws->Bt + (size_t)k * nx * nu, h, kv); /* gu' */
    trsv_ln(nu, ws->L + (size_t)k * nu * nu, kv);        /* z = L^{-1} gu' */
    if (k > 0) {
      double* pk = ws->p + (size_t)k * nx;
      for (int i = 0; i < nx; ++i) pk[i] = ws->gx[(size_t)k * nx + i];
      mv_add(nx, nx, ws->At + (size_t)k * nx * nx, h, pk);
      for (int i = 0; i < nu; ++i) h[i] = -kv[i]; /* h is free again: pk -= M'z */
      mv_add(nx, nu, ws->K + (size_t)k * nx * nu, h, pk);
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
    {
      const double* Mt = ws->K + (size_t)k * nx * nu; /* M dx = (M')' dx */
      for (int i = 0; i < nu; ++i) {
        double acc = 0.0;
        for (int j = 0; j < nx; ++j) acc += Mt[j + (size_t)i * nx] * dxk[j];
        duk[i] -= acc;
      }
    }
    trsv_lt(nu, ws->L + (size_t)k * nu * nu, duk); /* du = -L^{-T}(M dx + z) */
    for (int i = 0; i < nx; ++i) dx1[i] = ws->re[(size_t)k * nx + i];
    mv_add(nx, nx, pb->A + (size_t)k * nx * nx, dxk, dx1);
    mv_add(nx, nu, pb->B + (size_t)k * nx * nu, duk, dx1);
    if (with_pi) { /* the affine (predictor) step does not need the multipliers */
      for (int i = 0; i < nx; ++i) pin[i] = ws->p[(size_t)(k + 1) * nx + i];
      mv_add(nx, nx, ws->P + (size_t)(k + 1) * nx * nx, dx1, pin);
    }
    /* slacks and inequalities */
    double* dg = ws->dg + (size_t)k * ng;
    double* dsk = ws->ds + (size_t)k * ng;
    for (int j = 0; j < ng; ++j) dg[j] = 0.0;
    mv_add(ng, nx, pb->C + (size_t)k * ng * nx, dxk, dg);
    mv_add(ng, nu, pb->D + (size_t)k * ng * nu, duk, dg);
    const double* wk = ws->w + (size_t)k * m;
    const int o = 2 * nu;
    for (int j = 0; j < ng; ++j)
      dsk[j] = (-ws->gs[(size_t)k * ng + j] - (wk[o + j] - wk[o + ng + j]) * dg[j]) *
               ws->dd[(size_t)k * ng + j];
    const double* ak = ws->act + (size_t)k * m;
    const double* rp = ws->rp + (size_t)k * m;
    const double* rc = ws->rc + (size_t)k * m;
    const double* ti = ws->tinv + (size_t)k * m;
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
      dl[i] = -(rc[i] + lk[i] * dt[i]) * ti[i];
    }
  }
}

/* Largest a in (0, 1] with v + a dv >= 0 for the present rows, from vinv = act / v (so 0
 * for absent rows): a = 1 / max(1, max_i -dv_i vinv_i).  Branch-free (the data-dependent
 * branches of the textbook ratio test cost more than the whole factorisation here). */
QP_INLINE static double max_step(size_t n, const double* restrict dv,
                                 const double* restrict vinv) {
  double m0 = 1.0, m1 = 1.0, m2 = 1.0, m3 = 1.0; /* four chains: max has a 4-cycle latency */
  size_t i = 0;
  for (; i + 4 <= n; i += 4) {
    const double r0 = -dv[i] * vinv[i], r1 = -dv[i + 1] * vinv[i + 1];
    const double r2 = -dv[i + 2] * vinv[i + 2], r3 = -dv[i + 3] * vinv[i + 3];
    m0 = r0 > m0 ? r0 : m0;
    m1 = r1 > m1 ? r1 : m1;
    m2 = r2 > m2 ? r2 : m2;
    m3 = r3 > m3 ? r3 : m3;
  }
  for (; i < n; ++i) {
    const double r = -dv[i] * vinv[i];
    m0 = r > m0 ? r : m0;
  }
  m0 = m1 > m0 ? m1 : m0;
  m2 = m3 > m2 ? m3 : m2;
  return 1.0 / (m2 > m0 ? m2 : m0);
}

QP_INLINE static const double* in_or_zero(const double* p, const double* zero) { return p ? p : zero; }

/* The warm start of ocpqp.c from lam0 (if any present row's entry is positive): on the
 * present rows lam = max(lam0, lam_min), t = max(G z + c, t_min), with rp = G z + c - 1
 * (the cold start's residuals, computed before). */
static int warm_start(ws_t* ws, const double* lam0, size_t nI, double lam_min, double t_min) {
  int warm = 0;
  if (lam0 == 0) return 0;
  for (size_t i = 0; i < nI && !warm; ++i) warm = ws->act[i] != 0.0 && lam0[i] > 0.0;
  if (!warm) return 0;
  for (size_t i = 0; i < nI; ++i) {
    if (ws->act[i] == 0.0) continue;
    const double l = lam0[i], v = ws->rp[i] + 1.0;
    ws->lam[i] = l > lam_min && l < INFINITY ? l : lam_min;
    ws->t[i] = v > t_min ? v : t_min;
  }
  return 1;
}

/* One interior-point solve from lam0's warm start (NULL or no positive entry: the cold start);
 * *warmed says whether the warm start was taken. */
static int qp_solve_from(const bmvsa_ocpqp_dims* dims, const double* const data[17],
                         const double* lam0, int* warmed, double* const out[5], double* work,
                         const bmvsa_ocpqp_opts* opts, double* stats4) {
  bmvsa_ocpqp_opts o;
  if (opts)
    o = *opts;
  else
    qp_default_opts(&o);
  ws_t ws;
  layout(dims, work, &ws);
  const int N = QP_DIM_N(dims), nx = QP_DIM_NX(dims), nu = QP_DIM_NU(dims), ng = QP_DIM_NG(dims);
  const int m = 2 * nu + 3 * ng;
  const size_t nI = (size_t)m * N;
  {
    const size_t nz = (size_t)(work + layout(dims, 0, 0) - ws.zero);
    for (size_t i = 0; i < nz; ++i) ws.zero[i] = 0.0;
  }
  prob_t pb;
  pb.N = N;
  pb.nx = nx;
  pb.nu = nu;
  pb.ng = ng;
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
  /* transposed copies: every product below is then in column (axpy) form */
  for (int k = 0; k < N; ++k) {
    transpose(nx, nx, pb.A + (size_t)k * nx * nx, ws.At + (size_t)k * nx * nx);
    transpose(nx, nu, pb.B + (size_t)k * nx * nu, ws.Bt + (size_t)k * nu * nx);
    transpose(ng, nx, pb.C + (size_t)k * ng * nx, ws.Ct + (size_t)k * nx * ng);
    transpose(ng, nu, pb.D + (size_t)k * ng * nu, ws.Dt + (size_t)k * nu * ng);
    transpose(nu, nx, pb.S + (size_t)k * nu * nx, ws.Sdt + (size_t)k * nx * nu);
  }
  const double* lg = in_or_zero(data[BMVSA_OCPQP_lg], ws.zero);
  const double* ug = in_or_zero(data[BMVSA_OCPQP_ug], ws.zero);
  const double* lbu = in_or_zero(data[BMVSA_OCPQP_lbu], ws.zero);
  const double* ubu = in_or_zero(data[BMVSA_OCPQP_ubu], ws.zero);

  /* present bounds, scales */
  double sp = 1.0, sd = 0.0;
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
  /* not rho: an exact-penalty weight says nothing about how well u must be determined */
  sd = maxabs((size_t)nx * nx * (N + 1), pb.Q, sd);
  sd = maxabs((size_t)nu * nu * N, pb.R, sd);
  sd = maxabs((size_t)nu * nx * N, pb.S, sd);
  { /* scale-invariant (no floor at 1); a cost of rho alone falls back on rho's scale */
    const double rho_max = maxabs((size_t)ng * N, pb.rho, 0.0);
    if (sd < 1e-6 * rho_max) sd = 1e-6 * rho_max;
    if (!(sd > 0.0)) sd = 1.0;
  }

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
      ws.t[i] = v > QP_T0 ? v : QP_T0;
      ws.lam[i] = QP_LAM0;
    }
#ifndef QP_START_RHO
#define QP_START_RHO 0.5
#endif
    {
    /* soft rows: the three multipliers of a row sum to rho at the solution */
    for (int k = 0; k < N; ++k)
      for (int j = 0; j < ng; ++j) {
        const double l0 = QP_START_RHO * pb.rho[(size_t)k * ng + j];
        const size_t o = (size_t)k * m + 2 * nu + j;
        ws.lam[o] = ws.act[o] * l0;
        ws.lam[o + ng] = ws.act[o + ng] * l0;
        ws.lam[o + 2 * ng] = l0;
      }
    }
    *warmed = warm_start(&ws, lam0, nI, BMVSA_OCPQP_WARM_LAM * sd, BMVSA_OCPQP_WARM_T * sp);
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
    for (size_t i = 0; i < nI; ++i) {
      ws.tinv[i] = ws.act[i] / ws.t[i];
      ws.laminv[i] = ws.act[i] / ws.lam[i];
      ws.w[i] = ws.lam[i] * ws.tinv[i];
    }
    if (factor(&pb, &ws, o.reg, o.reg_fallback, &n_fallback)) {
      status = BMVSA_OCPQP_NUMERICAL_FAILURE;
      break;
    }
    /* predictor */
    for (size_t i = 0; i < nI; ++i) {
      ws.rc[i] = ws.act[i] * ws.t[i] * ws.lam[i];
      ws.y[i] = ws.lam[i] * ws.rp[i] * ws.tinv[i];
    }
    direction(&pb, &ws, 0);
    double alpha = max_step(nI, ws.dt, ws.tinv);
    {
      const double ad = max_step(nI, ws.dlam, ws.laminv);
      if (ad < alpha) alpha = ad;
    }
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
    { /* keep the affine step: swap the buffers (no copy) */
      double* tmp = ws.dta;
      ws.dta = ws.dt;
      ws.dt = tmp;
      tmp = ws.dlama;
      ws.dlama = ws.dlam;
      ws.dlam = tmp;
    }
    for (size_t i = 0; i < nI; ++i) {
      const double rc = ws.act[i] * (ws.t[i] * ws.lam[i] + ws.dta[i] * ws.dlama[i] - sigma * mu);
      ws.rc[i] = rc;
      ws.y[i] = -ws.lam[i] + (rc + ws.lam[i] * ws.rp[i]) * ws.tinv[i]; /* lam = 0 if absent */
    }
    direction(&pb, &ws, 1);
#ifndef QP_COMMON_STEP
    double alpha_p = max_step(nI, ws.dt, ws.tinv);
    double alpha_d = max_step(nI, ws.dlam, ws.laminv);
    alpha_p = alpha_p < 1.0 ? QP_TAU * alpha_p : 1.0;
    alpha_d = alpha_d < 1.0 ? QP_TAU * alpha_d : 1.0;
#else
    alpha = max_step(nI, ws.dt, ws.tinv);
    {
      const double ad = max_step(nI, ws.dlam, ws.laminv);
      if (ad < alpha) alpha = ad;
    }
    alpha = alpha < 1.0 ? QP_TAU * alpha : 1.0;
    const double alpha_p = alpha, alpha_d = alpha;
#endif
    DBG("   sigma %.3e alpha %.3e %.3e\n", sigma, alpha_p, alpha_d);
    /* update */
    for (size_t i = (size_t)nx; i < (size_t)nx * (N + 1); ++i) ws.x[i] += alpha_p * ws.dx[i];
    for (size_t i = 0; i < (size_t)nu * N; ++i) ws.u[i] += alpha_p * ws.du[i];
    for (size_t i = 0; i < (size_t)ng * N; ++i) ws.s[i] += alpha_p * ws.ds[i];
    for (size_t i = 0; i < (size_t)nx * N; ++i) ws.pi[i] += alpha_d * (ws.pin[i] - ws.pi[i]);
    for (size_t i = 0; i < nI; ++i) { /* absent rows: dt = dlam = 0, t = 1, lam = 0 stay */
      const double t = ws.t[i] + alpha_p * ws.dt[i];
      const double l = ws.lam[i] + alpha_d * ws.dlam[i];
      /* guard against an exact zero from rounding */
      ws.t[i] = t > 0.0 ? t : 1e-300;
      ws.lam[i] = l > 0.0 ? l : 1e-300 * ws.act[i];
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
    if (out[4])
      for (size_t i = 0; i < nI; ++i)
        out[4][i] = status == BMVSA_OCPQP_CONVERGED ? ws.lam[i] * ws.act[i] : 0.0;
  }
  if (stats4) {
    stats4[0] = status;
    stats4[1] = iter;
    stats4[2] = resid;
    stats4[3] = n_fallback;
  }
  return status;
}

/* The solve of ocpqp.h: from lam0's warm start if it has one, and if that does not converge
 * once more from the cold start (measured: 3 of 1 600 warm-started QPs of the robust case's
 * position servo hit the iteration cap that the cold start solves). */
static int qp_solve(const bmvsa_ocpqp_dims* dims, const double* const data[17],
                    double* const out[5], double* work, const bmvsa_ocpqp_opts* opts,
                    double* stats4) {
  int warmed = 0;
  const double* lam0 = data[BMVSA_OCPQP_lam0];
  int status = qp_solve_from(dims, data, lam0, &warmed, out, work, opts, stats4);
  if (status != BMVSA_OCPQP_CONVERGED && warmed)
    status = qp_solve_from(dims, data, 0, &warmed, out, work, opts, stats4);
  return status;
}

#endif /* BMVSA_OCPQP_IMPL_H */
