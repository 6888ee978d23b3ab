"""Benchmark: the QP solver of the SQP-RTI NMPC (issues 12 and 17), candidates side by side.

Runs, in one run, the closed loop of the paper case of problems/nmpc_vs_paper.yaml and the
low-stiffness cells of problems/robustness_matrix.yaml (table1_low, top_low, bottom_low) once
per QP variant, the variants interleaved (each case: every variant, in an order rotated per
repeat), and prints per case the quality (θ RMS, K RMS, time outside the limits, fallbacks)
and the step times (median, p99, max; wall and CPU — the thread's CPU time, which another
process's load does not inflate), each as a ratio to the default's (qrqp) of the same run:

    qrqp         the default: sqpmethod, one iteration, qrqp (active set, sparse QR of the
                 whole KKT matrix) warm-started from the shifted primal-dual plan
    hpipm        `qpsol: hpipm` as the library sets it up (interior point, Riccati recursion
                 over the stage-wise layout of DirectCollocation: N, nx, nu, ng from
                 `stage_structure`; balance mode, HPIPM's tolerances)
    hpipm_fast   hpipm, every residual tolerance 1e-6 (`nmpc.HPIPM_FAST`)
    hpipm_robust hpipm in its own default (robust) mode
    hpipm_cap10  hpipm_fast with at most 10 interior-point iterations per QP

and, only when asked (--variants; each loses, by 1.6-73x on the median or 7-800x on the p99:
benchmarks/README.md):
fatrop (fatrop's interior point on the QP, manual structure), osqp, proxqp, daqp, qpoases.

"QP cpu": the QP solver's own CPU time per step (sqpmethod's t_proc_QP); "NLP cpu": the
whole sqpmethod call (its t_proc_* parts: derivatives, convexification, QP); the rest of a
step's CPU time is the controller's Python (observers, governor, bounds, shift).

Usage (from the repository root)::

    python benchmarks/qp_solvers.py                        # every case at full length
    python benchmarks/qp_solvers.py --duration 3           # every case shortened to 3 s
    python benchmarks/qp_solvers.py --cases table1_low --variants qrqp hpipm --repeats 2
    python benchmarks/qp_solvers.py --json out.json
    python benchmarks/qp_solvers.py --stage-sizes         # hpipm per iteration vs stage size
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from bmvsa_ocp.control.nmpc import HPIPM_FAST, NmpcController
from bmvsa_ocp.sim.monitor import limit_report
from bmvsa_ocp.sim.runner import run_loop
from bmvsa_ocp.sim.scenario import load_simulations
from common import environment, finish

ROOT = Path(__file__).resolve().parents[1]
#: case → the problem file it is a case of
CASES = {
    "paper": ROOT / "problems" / "nmpc_vs_paper.yaml",
    "table1_low": ROOT / "problems" / "robustness_matrix.yaml",
    "top_low": ROOT / "problems" / "robustness_matrix.yaml",
    "bottom_low": ROOT / "problems" / "robustness_matrix.yaml",
}
#: variant → NmpcSettings fields over the file's NMPC, with solver sqp_rti (whose QP solver
#: this compares; the library default is rti_riccati since)
VARIANTS: dict[str, dict[str, Any]] = {
    "qrqp": {},
    "hpipm": {"qpsol": "hpipm"},
    "hpipm_robust": {
        "qpsol": "hpipm",
        "options": {"qpsol_options": {"error_on_fail": False, "hpipm": {"mode": "robust"}}},
    },
    "hpipm_fast": {
        "qpsol": "hpipm",
        "options": {"qpsol_options": {"error_on_fail": False, "hpipm": HPIPM_FAST}},
    },
    "hpipm_cap10": {
        "qpsol": "hpipm",
        "options": {
            "qpsol_options": {"error_on_fail": False, "hpipm": {**HPIPM_FAST, "iter_max": 10}}
        },
    },
    "fatrop": {"qpsol": "fatrop"},
    "osqp": {"qpsol": "osqp"},
    "proxqp": {"qpsol": "proxqp"},
    "daqp": {"qpsol": "daqp"},
    "qpoases": {"qpsol": "qpoases"},
}
DEFAULT_VARIANTS = ("qrqp", "hpipm", "hpipm_fast", "hpipm_robust")
BASELINE = "qrqp"
UNCOUNTED_LIMITS = ("flow_max",)

console = Console(width=200)


class CpuTimed:
    """The controller, with the CPU time of its thread and sqpmethod's QP CPU time recorded
    per step; everything else passed through."""

    def __init__(self, controller: NmpcController) -> None:
        self._controller = controller
        self.cpu: list[float] = []
        self.qp: list[float] = []
        self.nlp: list[float] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)

    def step(self, measurement):
        t0 = time.thread_time()
        out = self._controller.step(measurement)
        self.cpu.append(time.thread_time() - t0)
        try:
            st = self._controller.dc.solver.stats()
        except RuntimeError:
            st = {}
        self.qp.append(float(st.get("t_proc_QP", np.nan)))
        parts = [v for k, v in st.items() if k.startswith("t_proc_")]
        self.nlp.append(float(sum(parts)) if parts else np.nan)
        return out


def build(sim, variant: str) -> NmpcController:
    """The file's NMPC with the variant's settings."""
    spec = next(c for c in sim.spec.controllers if c.type == "nmpc")
    base = sim.controller(spec)
    settings = replace(base.s, solver="sqp_rti", **VARIANTS[variant])  # sqp_rti's QP solvers
    if settings == base.s:
        return base
    return NmpcController(
        base.reference,
        base.params,
        sim.limits,
        settings,
        base.tau_ext,
        base.name,
        sim.model_components,
    )


def stats(values) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"median": np.nan, "p99": np.nan, "max": np.nan}
    p50, p99 = np.percentile(v, [50, 99])
    return {"median": float(p50), "p99": float(p99), "max": float(v.max())}


def run(sim, variant: str) -> dict[str, Any]:
    t0 = time.perf_counter()
    controller = CpuTimed(build(sim, variant))
    build_time = time.perf_counter() - t0
    duration = sim.spec.scenario.duration
    result = run_loop(sim, controller, duration)
    table = result.table
    limits = limit_report(table, sim.limits, sim.plant.params)
    counted = {k: v["time_outside"] for k, v in limits.items() if k not in UNCOUNTED_LIMITS}
    rms = lambda a, b: float(np.sqrt(np.mean((table[a] - table[b]) ** 2)))  # noqa: E731
    # the first step after reset is the first timed one, as in the simulator's column
    figures = {
        "variant": variant,
        "build_time": build_time,
        "steps": len(table["controller_time"]),
        "fallbacks": result.failures,
        "theta_rms": rms("theta", "theta_ref"),
        "K_rms": rms("K_joint", "K_joint_ref"),
        "time_outside": sum(counted.values()),
        "time_outside_by_limit": {k: v for k, v in counted.items() if v > 0},
        "wall": stats(table["controller_time"]),
        "cpu": stats(controller.cpu),
        "qp": stats(controller.qp),
        "nlp": stats(controller.nlp),
        "sample_time": controller.sample_time,
    }
    console.log(
        f"{sim.name} {variant}: build {build_time:.1f} s, loop {result.wall_time:.1f} s, "
        f"step median {1e3 * figures['wall']['median']:.2f} ms wall, "
        f"{1e3 * figures['cpu']['median']:.2f} ms cpu, p99 {1e3 * figures['wall']['p99']:.2f} "
        f"wall, {1e3 * figures['cpu']['p99']:.2f} cpu"
    )
    return figures


def merge(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One variant's repeats: quality of the first (the loop is deterministic up to its
    timing), per-step time statistics as the median over repeats."""
    out = dict(runs[0])
    for key in ("wall", "cpu", "qp", "nlp"):
        out[key] = {s: float(np.median([r[key][s] for r in runs])) for s in runs[0][key]}
    out["repeats"] = len(runs)
    out["fallbacks_all"] = [r["fallbacks"] for r in runs]
    return out


def print_case(case: str, rows: list[dict[str, Any]]) -> None:
    base = next((r for r in rows if r["variant"] == BASELINE), rows[0])
    dt = base["sample_time"]
    table = Table(title=f"{case}: step times [ms] (÷ {BASELINE}, same run) and quality")
    cols = ("variant", "median wall", "p99 wall", "max wall", "median cpu", "p99 cpu")
    cols += ("max cpu", "QP cpu p50/p99", "NLP cpu p50/p99", "p99/dt", "fallbacks")
    cols += ("θ RMS", "K RMS", "outside [s]")
    for col in cols:
        table.add_column(col, justify="left" if col == "variant" else "right")

    def cell(r, kind, stat):
        v, b = r[kind][stat], base[kind][stat]
        return f"{1e3 * v:.2f} ({v / b:.2f})" if b > 0 else f"{1e3 * v:.2f}"

    for r in rows:
        table.add_row(
            r["variant"],
            cell(r, "wall", "median"),
            cell(r, "wall", "p99"),
            cell(r, "wall", "max"),
            cell(r, "cpu", "median"),
            cell(r, "cpu", "p99"),
            cell(r, "cpu", "max"),
            f"{1e3 * r['qp']['median']:.2f}/{1e3 * r['qp']['p99']:.2f}",
            f"{1e3 * r['nlp']['median']:.2f}/{1e3 * r['nlp']['p99']:.2f}",
            f"{r['wall']['p99'] / dt:.2f} / {r['cpu']['p99'] / dt:.2f}",
            ",".join(str(f) for f in r["fallbacks_all"]),
            f"{r['theta_rms']:.4g} ({r['theta_rms'] / base['theta_rms']:.3f})",
            f"{r['K_rms']:.4g} ({r['K_rms'] / base['K_rms']:.3f})",
            f"{r['time_outside']:.3f}",
        )
    console.print(table)


#: (nu, ng) per stage: the NMPC's (4 flows + 12 collocation states + 8 slacks; 12 defect rows
#: + 16 soft rows), without the collocation states, without them and the slacks
STAGE_SIZES = ((24, 28), (12, 16), (4, 8))


def stage_sizes(N: int = 20, nx: int = 6, iterations: int = 10, reps: int = 50) -> list[dict]:
    """hpipm's CPU time per interior-point iteration on random stage-structured QPs of the
    NMPC's horizon (N = 20, nx = 6) at `STAGE_SIZES`: what the collocation states and the
    slacks in u_k cost a Riccati solver. Every solve runs exactly `iterations` iterations
    (tolerances 0), so the time is per iteration whatever the data."""
    import casadi as ca

    rng = np.random.default_rng(0)
    rows = []
    for nu, ng in STAGE_SIZES:
        n = nx + nu
        nv = N * n + nx
        H = np.zeros((nv, nv))
        A = []
        for k in range(N):
            o = k * n
            M = rng.standard_normal((n, n))
            H[o : o + n, o : o + n] = M @ M.T + np.eye(n)
            dyn = np.zeros((nx, nv))
            dyn[:, o : o + n] = 0.3 * rng.standard_normal((nx, n))
            dyn[:, o + n : o + n + nx] = np.eye(nx)
            path = np.zeros((ng, nv))
            path[:, o : o + n] = rng.standard_normal((ng, n))
            A += [dyn, path]
        H[N * n :, N * n :] = np.eye(nx)
        H, A = ca.sparsify(ca.DM(H)), ca.sparsify(ca.DM(np.vstack(A)))
        bound = np.tile(np.r_[np.zeros(nx), np.ones(ng)], N)
        args = {"h": H, "g": rng.standard_normal(nv), "a": A, "lba": -bound, "uba": bound}
        args.update(lbx=-10 * np.ones(nv), ubx=10 * np.ones(nv))
        structure = {"N": N, "nx": [nx] * (N + 1), "nu": [nu] * N + [0], "ng": [ng] * N + [0]}
        for mode in ("balance", "robust"):
            hp = {"mode": mode, "iter_max": iterations, **{f"res_{r}_max": 0.0 for r in "gbdm"}}
            opts = {"error_on_fail": False, **structure, "hpipm": hp}
            qp = ca.conic("stage_sizes", "hpipm", {"h": H.sparsity(), "a": A.sparsity()}, opts)
            qp(**args)
            t0 = time.process_time()
            for _ in range(reps):
                qp(**args)
            per_solve = (time.process_time() - t0) / reps
            its = int(qp.stats()["iter_count"])
            rows.append({"nu": nu, "ng": ng, "mode": mode, "per_iteration": per_solve / its})
            console.print(
                f"hpipm, N {N}, nx {nx}, nu {nu}, ng {ng}, {mode}: "
                f"{1e3 * per_solve / its:.3f} ms CPU per iteration ({its} iterations)"
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="shorten every case [s]")
    parser.add_argument("--cases", nargs="+", choices=tuple(CASES), default=tuple(CASES))
    parser.add_argument("--variants", nargs="+", choices=tuple(VARIANTS), default=DEFAULT_VARIANTS)
    parser.add_argument("--repeats", type=int, default=1, help="closed loops per variant")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument(
        "--stage-sizes",
        action="store_true",
        help="only time hpipm per iteration on random QPs of the NMPC's stage sizes",
    )
    args = parser.parse_args(argv)
    started = time.perf_counter()
    out: dict[str, Any] = {"environment": environment(), "duration": args.duration, "cases": {}}
    if args.stage_sizes:
        out["stage_sizes"] = stage_sizes()
        finish(out, started, args.json, console)
        return 0
    variants = list(args.variants)
    for case in args.cases:
        sim = {s.name: s for s in load_simulations(CASES[case], args.duration)}[case]
        runs: dict[str, list] = {v: [] for v in variants}
        for rep in range(args.repeats):
            order = variants[rep % len(variants) :] + variants[: rep % len(variants)]
            for variant in order:
                runs[variant].append(run(sim, variant))
        rows = [merge(runs[v]) for v in variants]
        out["cases"][case] = rows
        print_case(case, rows)
    console.print(
        "ratios: over the qrqp default's figure of the same run; cpu: the stepping thread's "
        "CPU time; QP cpu: sqpmethod's t_proc_QP; p99/dt: wall / cpu"
    )
    finish(out, started, args.json, console)
    return 0


if __name__ == "__main__":
    sys.exit(main())
