"""`bmvsa-ocp codegen`: the C step of the default NMPC, built with make and replayed over its
example log, gives the Python controller's commands (issue 12, item 3); so does that of an
NMPC whose estimate is the EKF (`estimator: ekf`, issue 12, item 4)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp.cli import EXIT_BAD_INPUT, EXIT_OK, main
from bmvsa_ocp.codegen.step import MEASUREMENT_NAMES

ROOT = Path(__file__).resolve().parents[1]
FILE = ROOT / "problems" / "nmpc_vs_paper.yaml"
LAST_LINE = re.compile(r"median_us=(\S+) p99_us=(\S+) max_rel_error=(\S+)$")


NEEDS_CC = pytest.mark.skipif(
    shutil.which("make") is None or shutil.which("gcc") is None, reason="needs make and gcc"
)


def _generate_build_replay(file: Path, out: Path) -> tuple[dict, str]:
    """`bmvsa-ocp codegen` of controller nmpc of `file` on 0.3 s of its first case, checked
    and built; replay's output on the log."""
    argv = ["codegen", str(file), "--controller", "nmpc", "--out", str(out), "--duration", "0.3"]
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
    return summary, run.stdout


def _check_replay(summary: dict, stdout: str) -> None:
    """replay's last line: every command within 1e-8 of q_max of the live controller's."""
    last = stdout.strip().splitlines()[-1]
    match = LAST_LINE.match(last)
    assert match, last
    median_us, p99_us, error = (float(x) for x in match.groups())
    print(f"C step on {summary['rows']} rows: {last}")  # timing is reported, not asserted
    assert error <= 1e-8
    assert 0 < median_us <= p99_us
    assert "failed_steps=0" in stdout


@NEEDS_CC
def test_codegen_builds_and_replays_the_python_commands(tmp_path, capsys):
    _check_replay(*_generate_build_replay(FILE, tmp_path / "c"))


def _with_nmpc(folder: Path, name: str, **nmpc) -> Path:
    """problems/nmpc_vs_paper.yaml with these `nmpc` fields of its NMPC `nmpc`."""
    raw = yaml.safe_load(FILE.read_text())
    (spec,) = (c for c in raw["controllers"] if c["name"] == "nmpc")
    spec["nmpc"].update(nmpc)
    path = folder / f"nmpc_vs_paper_{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@NEEDS_CC
def test_codegen_of_the_riccati_iteration_replays_the_python_commands(tmp_path, capsys):
    """`solver: rti_riccati`: the stage QP's solver is part of the generated C (appended to
    bmvsa_nmpc_casadi.c); the replay gives the live controller's commands."""
    file = _with_nmpc(tmp_path, "riccati", solver="rti_riccati")
    summary, stdout = _generate_build_replay(file, tmp_path / "c")
    _check_replay(summary, stdout)
    assert "ocpqp" in (tmp_path / "c" / "bmvsa_nmpc.h").read_text()


def ekf_file(folder: Path) -> Path:
    """problems/nmpc_vs_paper.yaml with its NMPC `nmpc` estimating by the EKF."""
    return _with_nmpc(folder, "ekf", estimator="ekf")


@NEEDS_CC
def test_codegen_of_an_ekf_controller_replays_the_python_commands(tmp_path, capsys):
    """The EKF's prediction and correction, its covariance in the memory, are in the C step:
    the replay gives the live EKF controller's commands (paper scenario, 0.3 s). With a gauge
    dropped out (NaN) on some rows, the C step leaves it out of the correction as the Python
    step Function does (the same commands)."""
    from bmvsa_ocp.codegen.log import record_log, replay_python
    from bmvsa_ocp.codegen.step import step_function
    from bmvsa_ocp.sim.scenario import load_simulations

    out = tmp_path / "c"
    file = ekf_file(tmp_path)
    summary, stdout = _generate_build_replay(file, out)
    assert "extended Kalman filter" in (out / "bmvsa_nmpc.h").read_text()
    _check_replay(summary, stdout)

    dropped, column = [10, 11, 12, 30], 1 + MEASUREMENT_NAMES.index("P12")
    lines = (out / "log.csv").read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    for k in dropped:
        rows[k][column] = "nan"
    (out / "dropped.csv").write_text("\n".join([lines[0], *map(",".join, rows)]) + "\n")
    subprocess.run(
        ["./replay", "dropped.csv", "1", "q.csv"], cwd=out, check=True, capture_output=True
    )
    q_c = np.loadtxt(out / "q.csv", delimiter=",", ndmin=2)[:, -4:]
    (sim,) = (s for s in load_simulations(file) if s.name == summary["case"])
    c = sim.controller(next(spec for spec in sim.spec.controllers if spec.name == "nmpc"))
    log = record_log(sim, c, summary["log_duration_s"])  # its memory0 is the C code's
    log.meas[dropped, column - 1] = np.nan
    q_python, _ = replay_python(step_function(c), log)
    assert np.isfinite(q_c).all()
    assert abs(q_c - q_python).max() / c.limits.flow_max <= 1e-12


def test_codegen_refuses_a_controller_it_does_not_cover(tmp_path, capsys):
    out = tmp_path / "c"
    argv = ["codegen", str(FILE), "--controller", "paper", "--out", str(out)]
    assert main(argv) == EXIT_BAD_INPUT
    assert "not nmpc" in capsys.readouterr().err
    assert not out.exists()


def test_the_step_function_governs_and_steps_as_the_live_controller():
    """On the stress scenario, whose stiffness reference the governor clips, the governor of
    the step (`governor_function`) gives the live governor's references bit for bit, and the
    step Function evaluated by CasADi the live controller's commands (no C build here)."""
    from bmvsa_ocp.codegen.log import record_log, replay_python
    from bmvsa_ocp.codegen.step import governor_function, memory_layout, step_function
    from bmvsa_ocp.sim.scenario import load_simulations

    sim = next(s for s in load_simulations(FILE) if s.name == "stress")
    c = sim.controller(next(spec for spec in sim.spec.controllers if spec.name == "nmpc"))
    step, governor = step_function(c), governor_function(c)
    log = record_log(sim, c, 0.5)  # the governor clips K from t = 0.4 s on
    assert (abs(log.governed - log.ref).max(axis=1) > 1e-9).any()  # the governor acts
    n = c.dc.N + 1
    state = log.memory0[memory_layout(c).slices()["governor"]]
    for t, ref, live in zip(log.t, log.ref, log.governed, strict=True):
        governed, state = governor(t, ref.reshape(n, 2).T, state)
        assert (np.array(governed).T.ravel() == live).all()
    q, _ = replay_python(step, log)
    assert abs(q - log.q_live).max() / c.limits.flow_max <= 1e-8


def test_the_step_refuses_fault_diagnosis():
    """The diagnosis screens the measurement in Python; a C step without it would not be the
    controller's, so `step_function` refuses a controller that diagnoses."""
    from dataclasses import replace

    from bmvsa_ocp.codegen.step import check_supported
    from bmvsa_ocp.sim.scenario import load_simulations

    sim = load_simulations(FILE)[0]
    c = sim.controller(next(spec for spec in sim.spec.controllers if spec.name == "nmpc"))
    check_supported(c)
    c.s = replace(c.s, fault_diagnosis=True)
    with pytest.raises(ValueError, match="fault diagnosis"):
        check_supported(c)
