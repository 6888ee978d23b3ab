/* ocpqp_casadi.c: the OCP-QP solver of ocpqp.c as a CasADi external function.
 *
 * Self-contained (it includes ocpqp_impl.h, the solver body, instantiated with the fixed
 * sizes; ocpqp.h and ocpqp_impl.h must be on the include path, e.g. next to this file).
 * Compile with the function's name and sizes as macros:
 *   gcc -O2 -fPIC -shared -DBMVSA_QP_NAME=bmvsa_ocpqp -DBMVSA_QP_N=20 -DBMVSA_QP_NX=6 \
 *       -DBMVSA_QP_NU=4 -DBMVSA_QP_NG=8 ocpqp_casadi.c -lm -o libbmvsa_ocpqp.so
 * (adding ocpqp.c, the run-time-size plain API, is allowed: no clashing symbols).
 * and load with casadi.external("bmvsa_ocpqp", "libbmvsa_ocpqp.so").
 *
 * Implements CasADi's external C API (the symbols a code-generated function has):
 *   int  NAME(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem)
 *   NAME_n_in, NAME_n_out, NAME_name_in, NAME_name_out, NAME_sparsity_in, NAME_sparsity_out,
 *   NAME_work, NAME_work_bytes, NAME_default_in, NAME_checkout, NAME_release, NAME_incref,
 *   NAME_decref, NAME_casadi_int_size, NAME_casadi_real_size (no-ops /
 *   constants; no memory objects: everything the solve needs is in w, sz_w doubles).
 * Inputs (dense columns): A B b Q S R q r C D lg ug rho lbu ubu x0 lam0; outputs: u x s stats
 * lam, stats = [status (0 converged, 1 iteration cap, 2 numerical failure), iterations,
 * residual] (lam0, lam: ocpqp.h).
 * The return value is 0 even if the QP solve failed (read stats[0]): a non-zero value would
 * make CasADi raise; define BMVSA_QP_FAIL_RETURN to return the status instead.
 */
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif

#ifndef BMVSA_QP_NAME
#define BMVSA_QP_NAME bmvsa_ocpqp
#endif
#ifndef BMVSA_QP_N
#define BMVSA_QP_N 20
#endif
#ifndef BMVSA_QP_NX
#define BMVSA_QP_NX 6
#endif
#ifndef BMVSA_QP_NU
#define BMVSA_QP_NU 4
#endif
#ifndef BMVSA_QP_NG
#define BMVSA_QP_NG 8
#endif

#ifndef CASADI_SYMBOL_EXPORT
#if defined(_WIN32) || defined(__WIN32__) || defined(__CYGWIN__)
#if defined(STATIC_LINKED)
#define CASADI_SYMBOL_EXPORT
#else
#define CASADI_SYMBOL_EXPORT __declspec(dllexport)
#endif
#elif defined(__GNUC__) && defined(GCC_HASCLASSVISIBILITY)
#define CASADI_SYMBOL_EXPORT __attribute__((visibility("default")))
#else
#define CASADI_SYMBOL_EXPORT
#endif
#endif

/* the solver body with these sizes fixed at compile time (all static: no symbol clash with
 * ocpqp.c, which is not needed for the external but may be linked alongside) */
#define QP_FIXED_N BMVSA_QP_N
#define QP_FIXED_NX BMVSA_QP_NX
#define QP_FIXED_NU BMVSA_QP_NU
#define QP_FIXED_NG BMVSA_QP_NG
#include "ocpqp_impl.h"

#define QP_CAT2(a, b) a##b
#define QP_CAT(a, b) QP_CAT2(a, b)
#define QP_FN(suffix) QP_CAT(BMVSA_QP_NAME, suffix)

enum { QP_N = BMVSA_QP_N, QP_NX = BMVSA_QP_NX, QP_NU = BMVSA_QP_NU, QP_NG = BMVSA_QP_NG };


static const char* const qp_in_names[17] = {"A",  "B",  "b",   "Q",   "S",   "R",
                                             "q",  "r",  "C",   "D",   "lg",  "ug",
                                             "rho", "lbu", "ubu", "x0", "lam0"};
static const char* const qp_out_names[5] = {"u", "x", "s", "stats", "lam"};

/* Dense n-by-1 patterns in CasADi's compressed-column form {n, 1, 0, n, 0, 1, ..., n-1};
 * CasADi's convention for a dense pattern is also {n, 1, 1} (flag "dense"): used here. */
#define QP_SP_DENSE(n) {(n), 1, 1}
enum { QP_M = 2 * QP_NU + 3 * QP_NG }; /* inequalities per stage */
static const casadi_int qp_sp_in[17][3] = {
    QP_SP_DENSE(QP_NX * QP_NX * QP_N), QP_SP_DENSE(QP_NX * QP_NU * QP_N),
    QP_SP_DENSE(QP_NX * QP_N),         QP_SP_DENSE(QP_NX * QP_NX * (QP_N + 1)),
    QP_SP_DENSE(QP_NU * QP_NX * QP_N), QP_SP_DENSE(QP_NU * QP_NU * QP_N),
    QP_SP_DENSE(QP_NX * (QP_N + 1)),   QP_SP_DENSE(QP_NU * QP_N),
    QP_SP_DENSE(QP_NG * QP_NX * QP_N), QP_SP_DENSE(QP_NG * QP_NU * QP_N),
    QP_SP_DENSE(QP_NG * QP_N),         QP_SP_DENSE(QP_NG * QP_N),
    QP_SP_DENSE(QP_NG * QP_N),         QP_SP_DENSE(QP_NU * QP_N),
    QP_SP_DENSE(QP_NU * QP_N),         QP_SP_DENSE(QP_NX),
    QP_SP_DENSE(QP_M * QP_N)};
static const casadi_int qp_sp_out[5][3] = {
    QP_SP_DENSE(QP_NU * QP_N), QP_SP_DENSE(QP_NX * (QP_N + 1)), QP_SP_DENSE(QP_NG * QP_N),
    QP_SP_DENSE(3), QP_SP_DENSE(QP_M * QP_N)};

static const bmvsa_ocpqp_dims qp_dims = {QP_N, QP_NX, QP_NU, QP_NG};

CASADI_SYMBOL_EXPORT int QP_FN()(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                                  casadi_real* w, int mem) {
  (void)iw;
  (void)mem;
  double* const out[5] = {res[0], res[1], res[2], res[3], res[4]};
  const int status = qp_solve(&qp_dims, (const double* const*)arg, out, w, 0, 0);
#ifdef BMVSA_QP_FAIL_RETURN
  return status;
#else
  (void)status;
  return 0;
#endif
}

CASADI_SYMBOL_EXPORT casadi_int QP_FN(_n_in)(void) { return 17; }
CASADI_SYMBOL_EXPORT casadi_int QP_FN(_n_out)(void) { return 5; }
CASADI_SYMBOL_EXPORT casadi_real QP_FN(_default_in)(casadi_int i) {
  (void)i;
  return 0.0;
}
CASADI_SYMBOL_EXPORT const char* QP_FN(_name_in)(casadi_int i) {
  return (i >= 0 && i < 17) ? qp_in_names[i] : 0;
}
CASADI_SYMBOL_EXPORT const char* QP_FN(_name_out)(casadi_int i) {
  return (i >= 0 && i < 5) ? qp_out_names[i] : 0;
}
CASADI_SYMBOL_EXPORT const casadi_int* QP_FN(_sparsity_in)(casadi_int i) {
  return (i >= 0 && i < 17) ? qp_sp_in[i] : 0;
}
CASADI_SYMBOL_EXPORT const casadi_int* QP_FN(_sparsity_out)(casadi_int i) {
  return (i >= 0 && i < 5) ? qp_sp_out[i] : 0;
}
CASADI_SYMBOL_EXPORT int QP_FN(_work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw,
                                       casadi_int* sz_w) {
  if (sz_arg) *sz_arg = 17;
  if (sz_res) *sz_res = 5;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = (casadi_int)layout(&qp_dims, 0, 0);
  return 0;
}
CASADI_SYMBOL_EXPORT int QP_FN(_work_bytes)(casadi_int* sz_arg, casadi_int* sz_res,
                                             casadi_int* sz_iw, casadi_int* sz_w) {
  if (sz_arg) *sz_arg = 17 * sizeof(const casadi_real*);
  if (sz_res) *sz_res = 5 * sizeof(casadi_real*);
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = (casadi_int)(layout(&qp_dims, 0, 0) * sizeof(casadi_real));
  return 0;
}
CASADI_SYMBOL_EXPORT int QP_FN(_checkout)(void) { return 0; }
CASADI_SYMBOL_EXPORT void QP_FN(_release)(int mem) { (void)mem; }
CASADI_SYMBOL_EXPORT void QP_FN(_incref)(void) {}
CASADI_SYMBOL_EXPORT void QP_FN(_decref)(void) {}
CASADI_SYMBOL_EXPORT int QP_FN(_casadi_int_size)(void) { return (int)sizeof(casadi_int); }
CASADI_SYMBOL_EXPORT int QP_FN(_casadi_real_size)(void) { return (int)sizeof(casadi_real); }
