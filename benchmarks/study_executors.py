"""Benchmark: designs per second of one study on the serial, process-pool and Dask executors.

Runs the same design study (a subset of ``problems/hpa_sizing.yaml``: its first `--designs`
designs, each with the task OCP solved) once per executor into a fresh temporary directory, in
one run, and prints designs per second and the ratio to the serial run. A one-design serial
run first, untimed, takes the one-time costs (imports, plugin loading); the serial executor then
reuses the main process's solver, while pool and Dask workers build theirs once per worker
(that cost, and the Dask cluster's start-up, are in their figures).

    python benchmarks/study_executors.py [--designs 12] [--workers 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import yaml
from rich.console import Console
from rich.table import Table

from bmvsa_ocp.studies.study import run_study

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "problems" / "hpa_sizing.yaml"


def subset_study(tmp: Path, designs: int) -> Path:
    """hpa_sizing.yaml cut to about `designs` designs (first values of each field)."""
    doc = yaml.safe_load(STUDY.read_text())
    sweep = doc["designs"]["sweep"]
    sweep["piston_area"] = sweep["piston_area"][:1]
    per_volume = max(1, designs // len(sweep["precharge_pressure"]))
    sweep["hpa_volume"] = sweep["hpa_volume"][:per_volume]
    doc["task"]["file"] = str(ROOT / "problems" / doc["task"]["file"])
    path = tmp / "study.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def run(path: Path, executor: str, workers: int) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"study_{executor}_") as out:
        t0 = time.perf_counter()
        results = run_study(path, Path(out), executor, workers, log=lambda m: None)
        wall = time.perf_counter() - t0
    n = len(results)
    return {
        "executor": executor,
        "designs": n,
        "wall_time": wall,
        "designs_per_s": n / wall,
        "failed": sum(r["status"] != "ok" for r in results),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=12)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    console = Console(width=110)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        run(
            subset_study(Path(tmp), 1), "serial", 1
        )  # untimed warm-up: imports, plugins, first build
        path = subset_study(Path(tmp), args.designs)
        rows = [run(path, ex, args.workers) for ex in ("serial", "process", "dask")]
    base = rows[0]["designs_per_s"]
    table = Table(title=f"study executors, {rows[0]['designs']} designs with the task OCP")
    for col in ("executor", "workers", "wall [s]", "designs/s", "÷ serial", "failed"):
        table.add_column(col)
    for r in rows:
        r["ratio_to_serial"] = r["designs_per_s"] / base
        workers = "1" if r["executor"] == "serial" else str(args.workers)
        table.add_row(
            r["executor"],
            workers,
            f"{r['wall_time']:.1f}",
            f"{r['designs_per_s']:.2f}",
            f"{r['ratio_to_serial']:.2f}",
            str(r["failed"]),
        )
    console.print(table)
    env = {"cpus": os.cpu_count(), "load_before": load0, "load_after": os.getloadavg()[0]}
    console.print(f"{env['cpus']} CPUs, load average {load0:.2f} → {env['load_after']:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"runs": rows, "environment": env}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
