"""`bmvsa-ocp codegen`: the C step of the default NMPC, built with make and replayed over its
example log, gives the Python controller's commands (issue 12, item 3)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from bmvsa_ocp.cli import EXIT_BAD_INPUT, EXIT_OK, main

ROOT = Path(__file__).resolve().parents[1]
FILE = ROOT / "problems" / "nmpc_vs_paper.yaml"
LAST_LINE = re.compile(r"median_us=(\S+) p99_us=(\S+) max_rel_error=(\S+)$")


@pytest.mark.skipif(
    shutil.which("make") is None or shutil.which("gcc") is None, reason="needs make and gcc"
)
def test_codegen_builds_and_replays_the_python_commands(tmp_path, capsys):
    out = tmp_path / "c"
    argv = ["codegen", str(FILE), "--controller", "nmpc", "--out", str(out), "--duration", "0.3"]
    assert main(argv) == EXIT_OK
    names = {p.name for p in out.iterdir()}
    for name in ("bmvsa_nmpc.h", "bmvsa_nmpc.c", "replay.c", "Makefile", "log.csv"):
        assert name in names
    summary = json.loads((out / "codegen.json").read_text())
    assert summary["rows"] == 60  # t = 5 ms … 0.3 s (the sample at t = 0 is IPOPT's)
    # the step Function evaluated by CasADi against the live (JIT-compiled) controller
    assert summary["python_step_vs_live_max_rel_error"] <= 1e-8
    subprocess.run(["make", "-s"], cwd=out, check=True, timeout=300)
    run = subprocess.run(
        ["./replay", "log.csv"], cwd=out, check=True, capture_output=True, text=True, timeout=60
    )
    last = run.stdout.strip().splitlines()[-1]
    match = LAST_LINE.match(last)
    assert match, last
    median_us, p99_us, error = (float(x) for x in match.groups())
    print(f"C step on {summary['rows']} rows: {last}")  # timing is reported, not asserted
    assert error <= 1e-8
    assert 0 < median_us <= p99_us
    assert "failed_steps=0" in run.stdout


def test_codegen_refuses_a_controller_it_does_not_cover(tmp_path, capsys):
    out = tmp_path / "c"
    argv = ["codegen", str(FILE), "--controller", "paper", "--out", str(out)]
    assert main(argv) == EXIT_BAD_INPUT
    assert "not nmpc" in capsys.readouterr().err
    assert not out.exists()
