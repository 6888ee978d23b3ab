"""Benchmark: the generated C step of the default NMPC against the Python step, in one run.

For each case of problems/nmpc_vs_paper.yaml asked for (default: paper and stress), runs
`bmvsa-ocp codegen` for controller `nmpc` (the live Python controller in closed loop over
`--duration` seconds: its step times are the Python figures), builds the folder with `make`
and runs `./replay log.csv REPEATS`. `--estimator ekf` does the same for that NMPC with
`nmpc.estimator: ekf` (the extended Kalman filter in the step instead of the observers).
Per case:

* the C step's median / p99 / max wall time [µs] (replay's own clock_gettime figures, over
  every row of every repeat), the same in the thread's CPU time (what the step costs whatever
  else the machine runs), and max |q_C − q_Python| / q_max;
* the live Python step's median / p99 (`NmpcController.step`, JIT-compiled solver, in the
  closed loop that made the log) and the step Function evaluated by CasADi in Python (median);
* C median ÷ Python median, and the build time (`make`, both compilations).

Usage (from the repository root)::

    python benchmarks/codegen_step.py                      # paper and stress, 2 s, 5 repeats
    python benchmarks/codegen_step.py --json out.json      # also write every figure as JSON
    python benchmarks/codegen_step.py --quick              # smoke test: paper, 0.3 s, 1 repeat
    python benchmarks/codegen_step.py --estimator ekf      # the NMPC with the EKF
"""

from __future__ import annotations

import argparse
import copy
import re
import subprocess
import tempfile
import time
from pathlib import Path

import yaml
from rich.console import Console
from rich.table import Table

from bmvsa_ocp.codegen.emit import generate
from common import environment, finish

ROOT = Path(__file__).resolve().parents[1]
FILE = ROOT / "problems" / "nmpc_vs_paper.yaml"
LAST = re.compile(r"median_us=(\S+) p99_us=(\S+) max_rel_error=(\S+)")
MAX = re.compile(r"^rows=.* max_us=(\S+)", re.M)
CPU = re.compile(r"cpu_median_us=(\S+) cpu_p99_us=(\S+) cpu_max_us=(\S+)")


def simulation_file(estimator: str, folder: Path) -> Path:
    """problems/nmpc_vs_paper.yaml as it is (`observer`, the default), or with every NMPC
    named `nmpc` (the file's own and those of its cases) estimating by `estimator`."""
    if estimator == "observer":
        return FILE
    raw = yaml.safe_load(FILE.read_text())
    lists = [raw["controllers"]]
    lists += [c["set"]["controllers"] for c in raw["cases"] if "controllers" in c["set"]]
    for controllers in lists:
        for spec in controllers:
            if spec["name"] == "nmpc":
                spec["nmpc"] = {**copy.deepcopy(spec.get("nmpc", {})), "estimator": estimator}
    path = folder / f"nmpc_vs_paper_{estimator}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def run_case(file: Path, case: str, duration: float, repeats: int, work: Path) -> dict:
    """Generate, build and replay one case of `file`; the figures of both implementations."""
    out = work / case
    summary = generate(file, "nmpc", out, case, duration)
    t0 = time.perf_counter()
    subprocess.run(["make", "-s"], cwd=out, check=True, capture_output=True)
    build = time.perf_counter() - t0
    run = subprocess.run(
        ["./replay", "log.csv", str(repeats)], cwd=out, check=True, capture_output=True, text=True
    )
    median, p99, error = (float(x) for x in LAST.search(run.stdout.splitlines()[-1]).groups())
    cpu_median, cpu_p99, cpu_max = (float(x) for x in CPU.search(run.stdout).groups())
    return {
        "case": case,
        "rows": summary["rows"],
        "repeats": repeats,
        "c_median_us": median,
        "c_p99_us": p99,
        "c_max_us": float(MAX.search(run.stdout).group(1)),
        "c_max_rel_error": error,
        "c_cpu_median_us": cpu_median,
        "c_cpu_p99_us": cpu_p99,
        "c_cpu_max_us": cpu_max,
        "python_live_median_us": summary["python_live_step_median_us"],
        "python_live_p99_us": summary["python_live_step_p99_us"],
        "python_step_function_median_us": summary["python_step_function_median_us"],
        "python_step_vs_live_max_rel_error": summary["python_step_vs_live_max_rel_error"],
        "c_over_python_median": median / summary["python_live_step_median_us"],
        "make_s": build,
        "generated_c_kib": summary["generated_c_kib"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", nargs="+", default=["paper", "stress"])
    parser.add_argument("--duration", type=float, default=2.0, help="log length [s]")
    parser.add_argument("--repeats", type=int, default=5, help="replays of the log")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--quick", action="store_true", help="paper, 0.3 s, one replay")
    parser.add_argument(
        "--estimator",
        choices=("observer", "ekf"),
        default="observer",
        help="the NMPC's estimator (nmpc.estimator)",
    )
    args = parser.parse_args()
    if args.quick:
        args.cases, args.duration, args.repeats = ["paper"], 0.3, 1
    console = Console()
    started = time.perf_counter()
    out = {
        "environment": environment(),
        "duration": args.duration,
        "estimator": args.estimator,
        "cases": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        file = simulation_file(args.estimator, Path(tmp))
        for case in args.cases:
            out["cases"].append(run_case(file, case, args.duration, args.repeats, Path(tmp)))
    title = f"NMPC step ({args.estimator}): generated C against Python (same run)"
    table = Table(title=title)
    for col in (
        "case",
        "rows × repeats",
        "C median / p99 / max [µs]",
        "C CPU time median / p99 [µs]",
        "C max |Δq|/q_max",
        "Python live median / p99 [µs]",
        "step Function in Python, median [µs]",
        "C ÷ Python (median)",
        "make [s]",
    ):
        table.add_column(col)
    for r in out["cases"]:
        table.add_row(
            r["case"],
            f"{r['rows']} × {r['repeats']}",
            f"{r['c_median_us']:.0f} / {r['c_p99_us']:.0f} / {r['c_max_us']:.0f}",
            f"{r['c_cpu_median_us']:.0f} / {r['c_cpu_p99_us']:.0f}",
            f"{r['c_max_rel_error']:.2e}",
            f"{r['python_live_median_us']:.0f} / {r['python_live_p99_us']:.0f}",
            f"{r['python_step_function_median_us']:.0f}",
            f"{r['c_over_python_median']:.2f}",
            f"{r['make_s']:.1f}",
        )
    console.print(table)
    finish(out, started, args.json, console)


if __name__ == "__main__":
    main()
