"""Benchmark: the C interior-point OCP-QP solver (`bmvsa_ocp.codegen.ocpqp`) on random QPs of
the NMPC's sizes (N = 20, nx = 6, nu = 4, ng = 8, input bounds and soft rows active), against
CasADi's own conics on the same QPs in their sparse form.

The C solver is timed in C: a small driver (written below, compiled with the solver, called
once through ctypes) times each solve with clock_gettime around the call, so no Python or
CasADi call overhead is included; the thread's CPU time is printed too (on a loaded machine
the wall-clock p99 shows the scheduler, not the solver). Each flag set (the -O1 / -O2 the
integrator uses, and -O3 -march=native for information) is timed over the same problem set,
through the plain API (run-time sizes) and the CasADi entry (sizes fixed at compile time).
CasADi's conics (hpipm: Riccati interior point on the interleaved stage layout, tolerances
1e-9, speed mode; qrqp: active set, sparse QR, cold start) are timed through their Python call
(time.perf_counter around the call, best of --reps; that overhead, tens of µs, is included),
on a subset of the problems, with the largest deviation of their u from the C solver's.

Usage (from the repository root)::

    python benchmarks/ocpqp.py                  # 2000 solves per flag set, 200 distinct QPs
    python benchmarks/ocpqp.py --solves 500 --casadi 20
    python benchmarks/ocpqp.py --npz real_qps.npz --problems 400   # QPs dumped from the NMPC
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from bmvsa_ocp.codegen import ocpqp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import environment

SIZES = (20, 6, 4, 8)

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "ocpqp.h"
/* the CasADi entry point of ocpqp_casadi.c (sizes fixed at compile time) */
int bmvsa_ocpqp(const double** arg, double** res, long long int* iw, double* w, int mem);
/* Solve problem (i mod nprob) for i < nsolve, through the plain API (mode 0: run-time sizes)
 * or the CasADi entry (mode 1: fixed sizes); the wall time of each solve in ns into t[i],
 * the thread's CPU time into tc[i] (what another process's load does not inflate), its
 * iteration count into it[i], its status into st[i]. */
int bench(int mode, const bmvsa_ocpqp_dims* d, int nprob, const double** data, int nsolve,
          double* t, double* it, double* st, double* work, double* u, double* x, double* s,
          double* tc) {
  double stats[3];
  double* out[BMVSA_OCPQP_N_OUT] = {u, x, s, stats, 0}; /* no multipliers out */
  for (int i = 0; i < nsolve; ++i) {
    const double** di = data + BMVSA_OCPQP_N_IN * (i % nprob);
    struct timespec a, b, ca, cb;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ca);
    clock_gettime(CLOCK_MONOTONIC, &a);
    if (mode == 0)
      bmvsa_ocpqp_solve(d, di, out, work);
    else
      bmvsa_ocpqp(di, out, 0, work, 0);
    clock_gettime(CLOCK_MONOTONIC, &b);
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &cb);
    t[i] = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
    tc[i] = (double)(cb.tv_sec - ca.tv_sec) * 1e9 + (double)(cb.tv_nsec - ca.tv_nsec);
    it[i] = stats[1];
    st[i] = stats[0];
  }
  return 0;
}
"""


class Dims(ctypes.Structure):
    """bmvsa_ocpqp_dims."""

    _fields_ = [(n, ctypes.c_int) for n in ("N", "nx", "nu", "ng")]


def problems(count: int) -> list[dict]:
    """`count` seeded random QPs with active input bounds and soft rows (bounds varied)."""
    out = []
    for seed in range(count):
        rng = np.random.default_rng(10_000 + seed)
        out.append(
            ocpqp.random_qp(
                *SIZES,
                seed=seed,
                u_bound=float(rng.uniform(0.3, 1.0)),
                g_bound=float(rng.uniform(0.3, 1.5)),
            )
        )
    return out


def compile_driver(flags: list[str], build: Path) -> ctypes.CDLL:
    """The timing driver with the plain solver and the CasADi wrapper, compiled with `flags`."""
    (build / "driver.c").write_text(DRIVER)
    lib = build / f"bench{abs(hash(tuple(flags)))}.so"
    src = [str(build / "driver.c"), str(ocpqp.SOURCES[1]), str(ocpqp.SOURCES[2])]
    sizes = [f"-DBMVSA_QP_{k}={v}" for k, v in zip(("N", "NX", "NU", "NG"), SIZES, strict=True)]
    cmd = ["gcc", *flags, "-fPIC", "-shared", "-std=c99", f"-I{ocpqp.C_DIR}", *sizes, *src]
    subprocess.run([*cmd, "-lm", "-o", str(lib)], check=True)
    so = ctypes.CDLL(str(lib))
    so.bmvsa_ocpqp_work_size.restype = ctypes.c_size_t
    return so


def time_c(so: ctypes.CDLL, mode: int, qps: list[dict], solves: int) -> dict:
    """Per-solve times (µs), iterations, statuses and the last u of the C solver (mode 0:
    plain API, run-time sizes; 1: the CasADi entry, sizes fixed at compile time)."""
    dims = Dims(*SIZES)
    work = np.zeros(so.bmvsa_ocpqp_work_size(ctypes.byref(dims)) + 64)
    keep = [np.ascontiguousarray(qp[k], dtype=float) for qp in qps for k in ocpqp.INPUTS]
    ptr = ctypes.POINTER(ctypes.c_double)
    data = (ptr * len(keep))(*[a.ctypes.data_as(ptr) for a in keep])
    N, nx, nu, ng = SIZES
    t, it, st, tc = np.zeros(solves), np.zeros(solves), np.zeros(solves), np.zeros(solves)
    u, x, s = np.zeros(nu * N), np.zeros(nx * (N + 1)), np.zeros(ng * N)
    bufs = [a.ctypes.data_as(ptr) for a in (t, it, st, work, u, x, s, tc)]
    so.bench(mode, ctypes.byref(dims), len(qps), data, min(solves, 50), *bufs)  # warm-up
    so.bench(mode, ctypes.byref(dims), len(qps), data, solves, *bufs)
    return {"us": t / 1e3, "cpu_us": tc / 1e3, "iters": it.copy(), "status": st.copy()}


def interleaved_form(data: dict) -> dict:
    """The QP in HPIPM's stage-wise layout: z = (x_0, u_0, s_0, x_1, u_1, s_1, ..., x_N),
    x_0 fixed by its bounds, the slacks as extra inputs; rows per stage: dynamics, then the
    soft rows (C x + D u + s >= lg, C x + D u - s <= ug, both sides as one two-sided row
    each)."""
    N, nx, nu, ng = ocpqp.sizes_of(data)
    nv = nu + ng
    stride = nx + nv
    nz = N * stride + nx
    H, g = np.zeros((nz, nz)), np.zeros(nz)
    lbx, ubx = np.full(nz, -np.inf), np.full(nz, np.inf)
    x0 = np.asarray(data["x0"], dtype=float)
    lbx[:nx] = ubx[:nx] = x0
    rows, lba, uba = [], [], []
    blk = ocpqp._blocks
    for k in range(N + 1):
        ix = slice(k * stride, k * stride + nx)
        H[ix, ix] = blk(data, "Q", k, nx, nx)
        g[ix] = data["q"][k * nx : (k + 1) * nx]
        if k == N:
            break
        iu = slice(ix.stop, ix.stop + nu)
        js = slice(iu.stop, iu.stop + ng)
        S = blk(data, "S", k, nu, nx)
        H[iu, iu] = blk(data, "R", k, nu, nu)
        H[iu, ix], H[ix, iu] = S, S.T
        g[iu] = data["r"][k * nu : (k + 1) * nu]
        g[js] = data["rho"][k * ng : (k + 1) * ng]
        lbx[iu] = data["lbu"][k * nu : (k + 1) * nu]
        ubx[iu] = data["ubu"][k * nu : (k + 1) * nu]
        lbx[js] = 0.0
        dyn = np.zeros((nx, nz))
        dyn[:, ix] = blk(data, "A", k, nx, nx)
        dyn[:, iu] = blk(data, "B", k, nx, nu)
        dyn[:, slice(ix.start + stride, ix.start + stride + nx)] = -np.eye(nx)
        rows.append(dyn)
        b = -np.asarray(data["b"][k * nx : (k + 1) * nx])
        lba.append(b)
        uba.append(b)
        C, D = blk(data, "C", k, ng, nx), blk(data, "D", k, ng, nu)
        for sign, key in ((1.0, "lg"), (-1.0, "ug")):
            row = np.zeros((ng, nz))
            row[:, ix], row[:, iu], row[:, js] = C, D, sign * np.eye(ng)
            rows.append(row)
            bound = np.asarray(data[key][k * ng : (k + 1) * ng])
            lba.append(bound if sign > 0 else np.full(ng, -np.inf))
            uba.append(np.full(ng, np.inf) if sign > 0 else bound)
    return {
        "H": H,
        "g": g,
        "A": np.vstack(rows),
        "lba": np.concatenate(lba),
        "uba": np.concatenate(uba),
        "lbx": lbx,
        "ubx": ubx,
    }


def time_casadi(qps: list[dict], solver: str, reps: int) -> dict:
    """Per-call wall times (µs, Python call included) and the largest deviation of u from
    the C solver's, of a CasADi conic on `qps`."""
    N, nx, nu, ng = SIZES
    forms = [interleaved_form(qp) for qp in qps]
    H = ca.sparsify(ca.DM(forms[0]["H"]))
    A = ca.sparsify(ca.DM(forms[0]["A"]))
    if solver == "hpipm":
        opts = {
            "N": N,
            "nx": [nx] * (N + 1),
            "nu": [nu + ng] * N + [0],
            "ng": [2 * ng] * N + [0],
            "hpipm": {"mode": "speed", "iter_max": 50, **{f"res_{r}_max": 1e-9 for r in "gbdm"}},
        }
    else:
        opts = {"print_iter": False, "print_header": False, "print_info": False, "max_iter": 1000}
    opts["error_on_fail"] = False
    qp = ca.conic(solver, solver, {"h": H.sparsity(), "a": A.sparsity()}, opts)
    times, sols = [], []
    for f in forms:
        args = {k: f[k] for k in ("g", "lba", "uba", "lbx", "ubx")}
        args["h"], args["a"] = ca.sparsify(ca.DM(f["H"])), ca.sparsify(ca.DM(f["A"]))
        best = np.inf
        for _ in range(reps):
            t0 = time.perf_counter()
            sol = qp(**args)
            best = min(best, time.perf_counter() - t0)
        times.append(best * 1e6)
        z = np.asarray(sol["x"]).ravel()
        stride = nx + nu + ng
        sols.append(np.concatenate([z[k * stride + nx : k * stride + nx + nu] for k in range(N)]))
    return {"us": np.array(times), "u": sols}


def summary(name: str, us: np.ndarray, iters: np.ndarray | None = None) -> str:
    """One line: median, p99, max in µs (and the iterations' median and range)."""
    line = (
        f"{name:<52} median {np.median(us):8.1f} µs   p99 {np.percentile(us, 99):8.1f} µs"
        f"   max {us.max():8.1f} µs"
    )
    if iters is not None:
        lo, hi = iters.min(), iters.max()
        line += f"   iterations median {np.median(iters):.0f} [{lo:.0f}, {hi:.0f}]"
    return line


def main(argv: list[str] | None = None) -> None:
    """Time the C solver under each flag set and CasADi's conics; print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solves", type=int, default=2000, help="timed C solves per flag set")
    ap.add_argument("--problems", type=int, default=200, help="distinct random QPs")
    ap.add_argument("--casadi", type=int, default=40, help="QPs solved by hpipm (qrqp: <= 10)")
    ap.add_argument("--reps", type=int, default=3, help="CasADi calls per QP (best kept)")
    ap.add_argument(
        "--npz",
        help="QPs from this file instead of random ones (np.savez of arrays named as the "
        "external's inputs, one row per QP, e.g. dumped from the NMPC's closed loop)",
    )
    a = ap.parse_args(argv)
    env = environment()
    print(
        f"CasADi {env['casadi']}, {env['platform']}, {env['cpu_count']} CPUs, "
        f"load {env['load_average_start']}"
    )
    if a.npz:
        stored = np.load(a.npz)
        count = min(a.problems, stored["x0"].shape[0])
        # a file of QPs without a multiplier guess: the cold start (lam0 zero)
        lam0 = np.zeros(ocpqp.input_sizes(*SIZES)["lam0"])
        qps = [
            {k: stored[k][i] if k in stored else lam0 for k in ocpqp.INPUTS} for i in range(count)
        ]
        print(f"{count} QPs from {a.npz}")
    else:
        qps = problems(a.problems)
        print(f"{a.problems} random QPs, N={SIZES[0]} nx={SIZES[1]} nu={SIZES[2]} ng={SIZES[3]}")
    with tempfile.TemporaryDirectory() as tmp:
        for flags in (["-O1"], ["-O2"], ["-O3", "-march=native"]):
            so = compile_driver(flags, Path(tmp))
            for mode, what in ((0, "plain API, run-time sizes"), (1, "CasADi entry, fixed sizes")):
                res = time_c(so, mode, qps, a.solves)
                bad = int(np.sum(res["status"] != 0))
                name = f"C {' '.join(flags)} {what}"
                note = f"  NOT CONVERGED: {bad}" if bad else ""
                print(summary(name, res["us"], res["iters"]) + note)
                print(summary("   (thread CPU time)", res["cpu_us"]))
    # u of the C solver, for the agreement check (one solve per QP, through CasADi)
    ext = ocpqp.build_external(*SIZES)
    u_c = [ocpqp.call(ext, qp)["u"] for qp in qps[: a.casadi]]
    for solver, count, reps in (("hpipm", a.casadi, a.reps), ("qrqp", min(a.casadi, 10), 1)):
        try:
            res = time_casadi(qps[:count], solver, reps)
        except RuntimeError as err:
            print(f"{solver}: failed ({str(err).splitlines()[0]})")
            continue
        dev = max(np.abs(u - v).max() for u, v in zip(res["u"], u_c[:count], strict=True))
        print(
            summary(f"CasADi {solver} ({count} QPs, Python call incl.)", res["us"])
            + f"   max |u - u_C| {dev:.1e}"
        )


if __name__ == "__main__":
    main()
