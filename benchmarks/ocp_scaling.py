"""Benchmark: what a sweep costs, what warm starts save, and how a solve grows with N.

Measures, in one run, on the machine it is run on:

1. Sweep: ``problems/stiffness_sweep.yaml`` solved through the library
   (``bmvsa_ocp.runner.run_batch``, into a temporary directory, no plots) once with warm starts
   and once without. Per case: solve wall time and IPOPT iterations, cold vs warm. Totals: batch
   wall time (build + solve + verification + writing), summed solve time, the solver build time,
   and the ratio total(warm) / total(cold). A warm-started case whose warm start failed is solved
   again from the guess by the library; its reported solve time is then that of the cold re-solve
   only (the failed attempt is counted in the batch wall time, not in the per-case figure), and it
   is marked ``fallback``.
2. Scaling: ``problems/tracking_example.yaml`` transcribed with N = 50, 100, 200, 400, 800, 1600
   intervals. For each N: build time, guess time, cold solve time (from the forward-simulation
   guess), iterations, time per iteration, the part of the solve spent evaluating CasADi functions
   (IPOPT's ``t_wall_nlp_*`` statistics; the rest is IPOPT itself, linear algebra included), and
   the NLP size (variables, constraints). The ratios
   t(1600) / t(100) of solve time and of time per iteration (linear growth: 16).
3. Baseline: MUMPS' default ordering (``mumps_pivot_order: 7``, automatic, what the library
   uses) against QAMD (6) on the same tracking problem at N = 400, same guess, same options.

Usage (from the repository root)::

    python benchmarks/ocp_scaling.py                  # full run (minutes; use an idle machine)
    python benchmarks/ocp_scaling.py --json out.json  # also write every figure as JSON
    python benchmarks/ocp_scaling.py --quick          # smoke test: N in {50, 100}, 4 sweep
                                                      # cases, ordering baseline at N = 100

A small tracking problem is built and solved once first, untimed, so that one-time costs (plugin
loading, first-call caches) fall on no measurement. Every figure is a single measurement (no
repeats); timings on a loaded machine are noisy, so the load average before and after the run is
printed and stored with the results, and the sweep cases that both runs solve cold (the same
computation twice) are compared as a gauge of that noise.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from bmvsa_ocp import runner, spec
from bmvsa_ocp.ocp.collocation import DirectCollocation
from bmvsa_ocp.ocp.problems import JointOcp
from common import environment, finish

ROOT = Path(__file__).resolve().parents[1]
SWEEP_FILE = ROOT / "problems" / "stiffness_sweep.yaml"
TRACKING_FILE = ROOT / "problems" / "tracking_example.yaml"
INTERVALS_FULL = (50, 100, 200, 400, 800, 1600)
INTERVALS_QUICK = (50, 100)
QUICK_CASES = 4
ORDERING_N_FULL = 400
QAMD_ORDER = 6  # QAMD, the alternative measured against the default
DEFAULT_ORDER = 7  # IPOPT's / MUMPS' default: automatic choice

console = Console()
if not console.is_terminal:  # piped or redirected: wide enough for the tables
    console = Console(width=132)


# ------------------------------------------------------------------------------------ sweep
def _case_rows(report: runner.BatchReport, warm_start: bool) -> list[dict[str, Any]]:
    """Per-case figures of one batch run; `warm_attempted` replays the runner's neighbour rule."""
    rows, solved_keys = [], set()
    for result in report.results:
        sol, key = result.solution, result.ocp.structure_key()
        attempted = warm_start and key in solved_keys
        rows.append(
            {
                "case": result.name,
                "intervals": result.ocp.intervals,
                "status": result.status,
                "success": sol.success,
                "solve_time": sol.wall_time,
                "iterations": sol.iterations,
                "warm_started": result.warm_started,
                "warm_attempted": attempted,
                "fallback": attempted and not result.warm_started,
            }
        )
        if sol.success:
            solved_keys.add(key)
    return rows


def run_sweep(batch: spec.Batch, warm_start: bool) -> dict[str, Any]:
    """One library batch run into a throw-away directory."""
    with tempfile.TemporaryDirectory(prefix="ocp_bench_") as tmp:
        report = runner.run_batch(batch, out_dir=Path(tmp), plots=False, warm_start=warm_start)
    cases = _case_rows(report, warm_start)
    return {
        "warm_start": warm_start,
        "wall_time": report.wall_time,
        "build_time": report.build_time,
        "wall_time_minus_build": report.wall_time - report.build_time,
        "solve_time_sum": sum(c["solve_time"] for c in cases),
        "iterations_sum": sum(c["iterations"] for c in cases),
        "failures": list(report.failures),
        "cases": cases,
    }


def sweep_benchmark(quick: bool) -> dict[str, Any]:
    batch = spec.load(SWEEP_FILE)
    if quick:
        batch = dataclasses.replace(batch, cases=batch.cases[:QUICK_CASES])
    cold = run_sweep(batch, warm_start=False)
    warm = run_sweep(batch, warm_start=True)
    return {
        "file": str(SWEEP_FILE.relative_to(ROOT)),
        "n_cases": len(batch.cases),
        "cold": cold,
        "warm": warm,
        "ratio_wall_time": _ratio(warm["wall_time"], cold["wall_time"]),
        "ratio_wall_time_minus_build": _ratio(
            warm["wall_time_minus_build"], cold["wall_time_minus_build"]
        ),
        "ratio_solve_time_sum": _ratio(warm["solve_time_sum"], cold["solve_time_sum"]),
        "ratio_iterations_sum": _ratio(warm["iterations_sum"], cold["iterations_sum"]),
        "noise_ratios": noise_ratios(cold["cases"], warm["cases"]),
    }


def noise_ratios(cold: list[dict[str, Any]], warm: list[dict[str, Any]]) -> list[float]:
    """Warm-run / cold-run solve time of the cases both runs solve cold from the same guess
    (the first of each structure): the same computation twice, a gauge of timing noise."""
    return [
        w["solve_time"] / c["solve_time"]
        for c, w in zip(cold, warm, strict=True)
        if not w["warm_attempted"] and c["solve_time"] > 0
    ]


# ---------------------------------------------------------------------------------- scaling
def warm_up() -> float:
    """Build and solve a small tracking problem once, untimed, so that one-time costs (loading
    the IPOPT plugin and MUMPS, first-call caches) fall on none of the measurements."""
    ocp = with_intervals(spec.load(TRACKING_FILE).cases[0].ocp, 20)
    t0 = time.perf_counter()
    ocp.solve(ocp.build())
    return time.perf_counter() - t0


def with_intervals(ocp: JointOcp, intervals: int) -> JointOcp:
    update = {"intervals": intervals, "step": None}
    return dataclasses.replace(ocp, transcription=ocp.transcription.model_copy(update=update))


def timed_solve(ocp: JointOcp, dc: DirectCollocation) -> dict[str, Any]:
    """Cold solve from the forward-simulation guess; guess and solve timed apart."""
    data = ocp.data()
    t0 = time.perf_counter()
    guess = ocp.guess(dc, data)
    guess_time = time.perf_counter() - t0
    sol = dc.solve(data, guess)
    stats = dc.solver.stats()
    fun_time = sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_"))
    return {
        "intervals": dc.N,
        "n_var": dc.n_var,
        "n_con": int(dc.solver.size1_in("lbg")),
        "guess_time": guess_time,
        "solve_time": sol.wall_time,
        "iterations": sol.iterations,
        "time_per_iter": _ratio(sol.wall_time, sol.iterations),
        "function_eval_time": fun_time,
        "success": sol.success,
        "status": sol.status,
    }


def scaling_point(base: JointOcp, intervals: int) -> dict[str, Any]:
    ocp = with_intervals(base, intervals)
    t0 = time.perf_counter()
    dc = ocp.build()
    build_time = time.perf_counter() - t0
    return {"build_time": build_time, **timed_solve(ocp, dc)}


def scaling_benchmark(intervals: tuple[int, ...]) -> dict[str, Any]:
    base = spec.load(TRACKING_FILE).cases[0].ocp
    points = []
    for n in intervals:
        points.append(scaling_point(base, n))
        console.log(f"tracking N = {n}: solve {points[-1]['solve_time']:.3f} s")
    by_n = {p["intervals"]: p for p in points}
    lo, hi = _ratio_pair(intervals)
    return {
        "file": str(TRACKING_FILE.relative_to(ROOT)),
        "points": points,
        "ratio_intervals": [lo, hi],
        "ratio_solve_time": _ratio(by_n[hi]["solve_time"], by_n[lo]["solve_time"]),
        "ratio_time_per_iter": _ratio(by_n[hi]["time_per_iter"], by_n[lo]["time_per_iter"]),
        "ratio_linear": hi / lo,
    }


def _ratio_pair(intervals: tuple[int, ...]) -> tuple[int, int]:
    """(100, largest N) when N = 100 was run and is not the largest, else (smallest, largest)."""
    hi = max(intervals)
    lo = 100 if 100 in intervals and hi > 100 else min(intervals)
    return lo, hi


# --------------------------------------------------------------------------------- ordering
def ordering_benchmark(intervals: int) -> dict[str, Any]:
    ocp = with_intervals(spec.load(TRACKING_FILE).cases[0].ocp, intervals)
    runs = {}
    for label, order in (("qamd", QAMD_ORDER), ("default", DEFAULT_ORDER)):
        runs[label] = {
            "mumps_pivot_order": order,
            **timed_solve(ocp, ocp.build({"mumps_pivot_order": order})),
        }
    lib, dflt = runs["qamd"], runs["default"]
    return {
        "intervals": intervals,
        "runs": runs,
        "ratio_solve_time": _ratio(dflt["solve_time"], lib["solve_time"]),
        "ratio_time_per_iter": _ratio(dflt["time_per_iter"], lib["time_per_iter"]),
    }


# ---------------------------------------------------------------------------------- helpers
def _ratio(num: float, den: float) -> float | None:
    return num / den if den else None


def _f(value: float | None, fmt: str = ".3f") -> str:
    return "—" if value is None else format(value, fmt)


# ---------------------------------------------------------------------------------- printing
def _warm_label(case: dict[str, Any]) -> str:
    if case["warm_started"]:
        return "yes"
    return "fallback" if case["fallback"] else "no (first)"


def print_sweep(res: dict[str, Any]) -> None:
    cold, warm = res["cold"], res["warm"]
    table = Table(title=f"Sweep {res['file']}: {res['n_cases']} cases, cold vs warm-started")
    for col in ("case", "N", "cold (s)", "iters", "warm (s)", "iters", "warm start", "warm/cold"):
        table.add_column(col, justify="left" if col in ("case", "warm start") else "right")
    for c, w in zip(cold["cases"], warm["cases"], strict=True):
        ok = "" if c["success"] and w["success"] else " [red](failed)[/red]"
        table.add_row(
            c["case"] + ok,
            str(c["intervals"]),
            _f(c["solve_time"]),
            str(c["iterations"]),
            _f(w["solve_time"]),
            str(w["iterations"]),
            _warm_label(w),
            _f(_ratio(w["solve_time"], c["solve_time"]), ".2f"),
        )
    console.print(table)
    totals = Table(title="Sweep totals (same run)")
    for col in ("", "cold", "warm", "warm/cold"):
        totals.add_column(col, justify="left" if not col else "right")
    for label, key, fmt in (
        ("batch wall time (s)", "wall_time", ".2f"),
        ("  of which not building (s)", "wall_time_minus_build", ".2f"),
        ("sum of solve times (s)", "solve_time_sum", ".2f"),
        ("sum of iterations", "iterations_sum", "d"),
        ("solver build time (s)", "build_time", ".2f"),
    ):
        ratio = _ratio(warm[key], cold[key])
        totals.add_row(label, _f(cold[key], fmt), _f(warm[key], fmt), _f(ratio, ".3f"))
    console.print(totals)
    fallbacks = sum(c["fallback"] for c in warm["cases"])
    console.print(
        f"warm run: {sum(c['warm_started'] for c in warm['cases'])} cases warm-started, "
        f"{fallbacks} fallbacks to the guess; invalid cases: cold {len(cold['failures'])}, "
        f"warm {len(warm['failures'])}"
    )
    noise = res["noise_ratios"]
    if noise:
        console.print(
            f"timing noise: the {len(noise)} cases solved cold in both runs (same computation) "
            f"took {min(noise):.2f} to {max(noise):.2f} × as long in the second run"
        )
    console.print()


def print_scaling(res: dict[str, Any]) -> None:
    table = Table(title=f"Tracking {res['file']}: cold solve vs N (radau, degree 3)")
    cols = ("N", "n_var", "n_con", "build (s)", "guess (s)", "solve (s)", "iters", "ms/iter")
    for col in (*cols, "fun eval (s)", "status"):
        table.add_column(col, justify="left" if col == "status" else "right")
    for p in res["points"]:
        table.add_row(
            str(p["intervals"]),
            str(p["n_var"]),
            str(p["n_con"]),
            _f(p["build_time"], ".2f"),
            _f(p["guess_time"], ".2f"),
            _f(p["solve_time"]),
            str(p["iterations"]),
            _f(None if p["time_per_iter"] is None else 1e3 * p["time_per_iter"], ".2f"),
            _f(p["function_eval_time"]),
            p["status"] if p["success"] else f"[red]{p['status']}[/red]",
        )
    console.print(table)
    lo, hi = res["ratio_intervals"]
    console.print(
        f"t({hi})/t({lo}): solve time {_f(res['ratio_solve_time'], '.2f')}, "
        f"time per iteration {_f(res['ratio_time_per_iter'], '.2f')} "
        f"(linear growth: {res['ratio_linear']:g})\n"
    )


def print_ordering(res: dict[str, Any]) -> None:
    table = Table(title=f"MUMPS ordering, tracking problem at N = {res['intervals']}")
    for col in ("ordering", "mumps_pivot_order", "solve (s)", "iters", "ms/iter", "status"):
        table.add_column(col, justify="left" if col in ("ordering", "status") else "right")
    for label, run in res["runs"].items():
        per_iter = None if run["time_per_iter"] is None else 1e3 * run["time_per_iter"]
        table.add_row(
            label,
            str(run["mumps_pivot_order"]),
            _f(run["solve_time"]),
            str(run["iterations"]),
            _f(per_iter, ".2f"),
            run["status"],
        )
    console.print(table)
    console.print(
        f"default/qamd: solve time {_f(res['ratio_solve_time'], '.2f')}, "
        f"time per iteration {_f(res['ratio_time_per_iter'], '.2f')}\n"
    )


# -------------------------------------------------------------------------------------- main
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, metavar="FILE", help="write all figures as JSON")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="smoke test: N in {50, 100}, the first 4 sweep cases, ordering baseline at N = 100",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    intervals = INTERVALS_QUICK if args.quick else INTERVALS_FULL
    ordering_n = max(INTERVALS_QUICK) if args.quick else ORDERING_N_FULL
    out: dict[str, Any] = {"quick": args.quick, "environment": environment()}
    t0 = time.perf_counter()
    out["environment"]["warm_up_time"] = warm_up()
    out["sweep"] = sweep_benchmark(args.quick)
    print_sweep(out["sweep"])
    out["scaling"] = scaling_benchmark(intervals)
    print_scaling(out["scaling"])
    out["ordering"] = ordering_benchmark(ordering_n)
    print_ordering(out["ordering"])
    finish(out, t0, args.json, console)
    return 0


if __name__ == "__main__":
    sys.exit(main())
