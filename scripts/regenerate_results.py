"""Regenerate everything in results/ from the committed problem files.

    python3 scripts/regenerate_results.py              # all of results/ (about 6 min, 2 cores)
    python3 scripts/regenerate_results.py --only stiffness_sweep hpa_sizing
    python3 scripts/regenerate_results.py --dry-run    # print the commands, run nothing

Each job is one `bmvsa-ocp` command (JOBS below), run as its own process with this Python. It
writes into a fresh hidden sibling `results/.<name>.regen/`, which replaces `results/<name>/`
only when the command succeeds (exit code 0): a study never resumes from stale designs, a
removed case never lingers, and a failed job leaves the previous results in place. `.gitignore`
decides which of the written files are committed (summaries, metadata, figures, and the full
tables of a few representative cases). tests/test_results_drift.py checks that results/ agrees
with the code.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (output folder under results/, verb, problem file): every folder of results/ is made here.
JOBS: tuple[tuple[str, str, str], ...] = (
    ("stiffness_sweep", "solve", "problems/stiffness_sweep.yaml"),
    ("paper_lugo2019", "simulate", "problems/paper_lugo2019.yaml"),
    ("nmpc_vs_paper", "simulate", "problems/nmpc_vs_paper.yaml"),
    ("felt_stiffness", "simulate", "problems/felt_stiffness.yaml"),
    ("fidelity_study", "simulate", "problems/fidelity_study.yaml"),
    ("robustness_matrix", "simulate", "problems/robustness_matrix.yaml"),
    ("fault_scenarios", "simulate", "problems/fault_scenarios.yaml"),
    ("hpa_sizing", "study", "problems/hpa_sizing.yaml"),
    ("lugo2019_fig5_fig6", "study", "problems/lugo2019_fig5_fig6.yaml"),
    ("hpa_codesign", "solve", "problems/hpa_codesign.yaml"),
    ("vsa_hammer", "solve", "problems/vsa_hammer.yaml"),
    ("periodic_swing", "solve", "problems/periodic_swing.yaml"),
    ("phases_example", "solve", "problems/phases_example.yaml"),
    ("hpa_closed_loop", "study", "problems/hpa_closed_loop.yaml"),
    ("hpa_search", "study", "problems/hpa_search.yaml"),
)


def command(verb: str, file: str, out: Path) -> list[str]:
    """The `bmvsa-ocp VERB FILE --out OUT` command line, run with this interpreter."""
    return [sys.executable, "-m", "bmvsa_ocp.cli", verb, file, "--out", str(out)]


def run_job(name: str, verb: str, file: str, results: Path, dry_run: bool = False) -> bool:
    """Run one job into a temporary folder and swap it in on success; True if it succeeded."""
    final, tmp = results / name, results / f".{name}.regen"
    print(f"$ bmvsa-ocp {verb} {file}   -> {final}", flush=True)
    if dry_run:
        return True
    shutil.rmtree(tmp, ignore_errors=True)
    t0 = time.perf_counter()
    rc = subprocess.call(command(verb, file, tmp), cwd=ROOT)
    if rc != 0:
        print(f"  FAILED (exit code {rc}); {final} left as it was", flush=True)
        shutil.rmtree(tmp, ignore_errors=True)
        return False
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    print(f"  done in {time.perf_counter() - t0:.0f} s", flush=True)
    return True


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the selected jobs in order; exit code 1 if any failed."""
    names = [name for name, _, _ in JOBS]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=names, help="run only these jobs")
    parser.add_argument("--dry-run", action="store_true", help="print the commands only")
    parser.add_argument(
        "--results", type=Path, default=ROOT / "results", help="default: the repository's"
    )
    args = parser.parse_args(argv)
    args.results.mkdir(parents=True, exist_ok=True)
    failed = [
        name
        for name, verb, file in JOBS
        if (not args.only or name in args.only)
        and not run_job(name, verb, file, args.results.resolve(), args.dry_run)
    ]
    if failed:
        print("failed: " + ", ".join(failed))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
