"""The NMPC's state estimate on the robust scenario of problems/nmpc_vs_paper.yaml (a gas
with heat transfer in the plant, C +10 %, piston mass −20 %, a 16-bit encoder, 5 kPa gauges):
the observer with an exact rate sensor, the observer with the rate differenced from the
encoder (the file's), and the EKF (`nmpc.estimator: ekf`, no rate needed), in one run.

    python benchmarks/estimators.py [--duration S] [--json FILE]

Issue 12's goal: the robust scenario tracks within 2× of the rate-sensor case.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from rich.console import Console

from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulations
from common import environment, finish

ROOT = Path(__file__).resolve().parents[1]
#: name -> (sensor settings over the file's, NMPC settings)
VARIANTS = {
    "observer, rate sensor": ({"velocity": "exact"}, {}),
    "observer, differenced rate": ({}, {}),
    "ekf, no rate": ({}, {"estimator": "ekf"}),
}


def robust_file(folder: Path, sensors: dict, nmpc: dict, duration: float) -> Path:
    """The robust case of nmpc_vs_paper.yaml with one NMPC of these settings."""
    raw = yaml.safe_load((ROOT / "problems" / "nmpc_vs_paper.yaml").read_text())
    case = next(c for c in raw.pop("cases") if c["name"] == "robust")["set"]
    for key, value in case.items():
        node, (*parents, leaf) = raw, key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = copy.deepcopy(value)
    raw["sensors"] = {**raw["sensors"], **sensors}
    raw["scenario"]["duration"] = duration
    raw["controllers"] = [
        {"name": "nmpc", "type": "nmpc", "sample_time": 0.005, "nmpc": {"horizon": 20, **nmpc}}
    ]
    path = folder / "robust.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    started, env = time.perf_counter(), environment()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, (sensors, nmpc) in VARIANTS.items():
            (sim,) = load_simulations(robust_file(Path(tmp), sensors, nmpc, args.duration))
            case = run_controller(sim, sim.controllers()[0])
            t = case.result.table["controller_time"]
            rows.append(
                {
                    "estimate": name,
                    "theta_rms": case.metrics["theta_rms_error"],
                    "theta_eq_rms": case.metrics["theta_eq_rms_error"],
                    "stiffness_rms": case.metrics["stiffness_rms_error"],
                    "step_median_ms": 1e3 * float(np.median(t)),
                    "verified": case.verified,
                    "detections": len(case.result.detections),
                }
            )
    base = rows[0]["theta_eq_rms"]
    for r in rows:
        r["theta_eq_vs_rate_sensor"] = r["theta_eq_rms"] / base
        print(
            f"{r['estimate']:28s} θ RMS {r['theta_rms']:.5f}  θ_eq RMS {r['theta_eq_rms']:.5f} "
            f"({r['theta_eq_vs_rate_sensor']:.2f}× the rate sensor)  K RMS "
            f"{r['stiffness_rms']:.3f}  step median {r['step_median_ms']:.2f} ms  "
            f"verified {r['verified']}  detections {r['detections']}"
        )
    finish({"environment": env, "rows": rows}, started, args.json, Console())


if __name__ == "__main__":
    main()
