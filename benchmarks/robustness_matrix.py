"""The robustness matrix at full length: problems/robustness_matrix.yaml (three designs ×
four scenario types × the default NMPC and the paper's controller), every cell's time outside
each limit, tracking, felt stiffness and step time against its sample time.

    python benchmarks/robustness_matrix.py [--duration S] [--json FILE]

The same runs as `bmvsa-ocp simulate problems/robustness_matrix.yaml` (results/robustness_matrix
is that command's output); this prints the figures per cell, the real-time ratio p99/dt
included, measured in this run. CI runs the matrix shortened (tests/test_robustness_matrix.py).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from bmvsa_ocp.sim.runner import comparison_rows, run_simulation
from bmvsa_ocp.sim.scenario import load_simulations
from common import environment, finish

ROOT = Path(__file__).resolve().parents[1]
FILE = ROOT / "problems" / "robustness_matrix.yaml"
#: (comparison.csv column, heading, scale) of the printed table
COLUMNS = (
    ("time_outside_gas_volume_min", "out v_min [s]", 1.0),
    ("time_outside_gas_volume_max", "out v_max [s]", 1.0),
    ("time_outside_pressure_max", "out P_max [s]", 1.0),
    ("time_outside_tension_min", "out T_min [s]", 1.0),
    ("time_outside_stroke_min", "out x_min [s]", 1.0),
    ("time_outside_stroke_max", "out x_max [s]", 1.0),
    ("theta_eq_rms_error", "θ_eq RMS [rad]", 1.0),
    ("theta_rms_error", "θ RMS [rad]", 1.0),
    ("stiffness_rms_error", "K RMS [N m/rad]", 1.0),
    ("K_apparent_ratio", "K_app/K_d", 1.0),
    ("governor_clipped_time", "clipped [s]", 1.0),
    ("step_median", "step p50 [ms]", 1e3),
    ("step_p99", "step p99 [ms]", 1e3),
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="shorten every case")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args(argv)
    console = Console(width=200)
    started = time.perf_counter()
    out = {"environment": environment(), "cells": []}
    sims = load_simulations(FILE, args.duration)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for sim in sims:
            cases = run_simulation(sim, Path(tmp) / sim.name, plots=False, log=lambda _: None)
            results.append((sim.name, cases))
            console.print(f"{sim.name}: done")
    rows = comparison_rows(results)
    table = Table(title=f"robustness matrix ({FILE.name})")
    for head in ("case", "controller", *(h for _, h, _ in COLUMNS), "p99 / dt"):
        table.add_column(head, justify="right")
    for r in rows:
        cells = [r["scenario"], r["controller"]]
        for key, _, scale in COLUMNS:
            value = r.get(key)
            cells.append("—" if value is None else f"{scale * float(value):.3g}")
        cells.append(f"{r['step_p99'] / r['sample_time']:.2f}")
        table.add_row(*cells)
        out["cells"].append(
            {
                k: r.get(k)
                for k in ("scenario", "controller", *(c for c, *_ in COLUMNS), "sample_time")
            }
        )
    console.print(table)
    nmpc = [r for r in rows if r["controller"] == "nmpc"]
    real_time = sum(r["step_p99"] < r["sample_time"] for r in nmpc)
    clean = sum(r["time_outside_total"] == 0 for r in nmpc)
    console.print(
        f"nmpc: no limit left in {clean}/{len(nmpc)} cells; p99 < dt in {real_time}/{len(nmpc)}"
    )
    finish(out, started, args.json, console)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
