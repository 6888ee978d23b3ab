"""Benchmark: one co-design solve against a sweep over v0 that answers the same question.

The task is the `stiffness=10` case of ``problems/hpa_codesign.yaml`` (a loaded move at
10 N m/rad, full resolution). The co-design finds the smallest v0 in one (two-stage) solve; the
sweep solves the same task at `--designs` fixed v0 spread over ±2 % of the static closed form
(serial study, from a free initial equilibrium, as the co-design) and brackets the answer
between its largest grid point that misses the stiffness band and its smallest that holds it.
Prints wall times, the bracket and where the co-design lies in it.

    python benchmarks/codesign_vs_sweep.py [--designs 9] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from bmvsa_ocp.ocp.codesign import static_minimum_volume
from bmvsa_ocp.params import JointParameters
from bmvsa_ocp.runner import run_batch
from bmvsa_ocp.spec import load
from bmvsa_ocp.studies.study import run_study

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "hpa_codesign.yaml"


def task_file(tmp: Path, stiffness: float) -> Path:
    doc = yaml.safe_load(PROBLEM.read_text())
    doc.pop("batch")
    doc["problem"]["stiffness"] = stiffness
    path = tmp / "task.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def codesign(task: Path, tmp: Path) -> dict:
    t0 = time.perf_counter()
    report = run_batch(load(task), tmp / "codesign", plots=False)
    wall = time.perf_counter() - t0
    res = report.results[0]
    return {
        "status": res.status,
        "hpa_volume": res.design["hpa_volume"],
        "wall_time": wall,
        "solve_time": res.metrics["solve_time"],
        "iterations": res.metrics["iterations"],
    }


def sweep(task: Path, tmp: Path, grid: list[float]) -> dict:
    study = {
        "name": "sweep",
        "designs": {"sweep": {"hpa_volume": grid, "precharge_pressure": [2.0e6]}},
        "task": {"file": str(task)},
    }
    path = tmp / "study.yaml"
    path.write_text(yaml.safe_dump(study))
    t0 = time.perf_counter()
    rows = run_study(path, tmp / "sweep", "serial", log=lambda m: None)
    wall = time.perf_counter() - t0
    met = {r["design"]["hpa_volume"]: r["figures"]["task_targets_met"] for r in rows}
    solve = sum(r["figures"]["task_solve_time"] for r in rows)
    lo = max((v for v in grid if not met[v]), default=float("nan"))
    hi = min((v for v in grid if met[v]), default=float("nan"))
    return {"designs": len(grid), "wall_time": wall, "solve_time": solve, "bracket": [lo, hi]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=9)
    parser.add_argument("--stiffness", type=float, default=10.0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    static = static_minimum_volume(JointParameters(), args.stiffness, "fixed_pressure", 0.01)
    grid = [float(v) for v in static * np.linspace(0.98, 1.02, args.designs)]
    with tempfile.TemporaryDirectory(prefix="codesign_bench_") as tmp:
        tmp = Path(tmp)
        task = task_file(tmp, args.stiffness)
        load(task)  # imports and plugin loading outside the timings
        cd = codesign(task, tmp)
        sw = sweep(task, tmp, grid)
    lo, hi = sw["bracket"]
    out = {
        "static_closed_form": static,
        "codesign": cd,
        "sweep": sw,
        "grid_step": grid[1] - grid[0],
        "codesign_in_bracket": bool(lo < cd["hpa_volume"] <= hi),
        "wall_ratio_sweep_over_codesign": sw["wall_time"] / cd["wall_time"],
    }
    print(json.dumps(out, indent=2))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
