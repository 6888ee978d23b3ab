"""Branches no test reached before: the `limits_violated` and `unverified` verdicts, studies
with a task OCP on the process pool, a local Dask cluster and a real `dask scheduler` over
TCP, and gravity against the closed form of a pendulum link."""

from __future__ import annotations

import csv
import math
import shutil
import socket
import subprocess
import time
from dataclasses import replace

import numpy as np
import pytest
import yaml

from bmvsa_ocp.control.passive import PassiveController
from bmvsa_ocp.models import JointModel, equilibrium_state
from bmvsa_ocp.ocp.kinds import PointToPoint
from bmvsa_ocp.ocp.problems import JointOcp, TranscriptionSettings
from bmvsa_ocp.ocp.result import evaluate
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.sim.closed_loop import PlantSettings, simulate
from bmvsa_ocp.studies import study as study_mod


@pytest.fixture(scope="module")
def solved():
    """One valid point-to-point solution (Table I, 0.5 s, 60 N m/rad)."""
    kind = PointToPoint(
        kind="point_to_point", duration=0.5, theta_start=math.pi / 2, theta_end=1.8, stiffness=60.0
    )
    ocp = JointOcp(kind, JointParameters(), transcription=TranscriptionSettings(intervals=60))
    sol, data = ocp.solve(ocp.build())
    result = evaluate("p2p", ocp, JointModel(), sol, data)
    assert result.status == "optimal", result.reason
    return ocp, sol, data, result


def test_a_table_outside_a_limit_is_reported_limits_violated(solved):
    """The same solution judged against a stroke limit it crosses (x_max just below the
    largest piston position it reaches) is not a valid reference."""
    ocp, sol, data, result = solved
    reached = float(max(result.table["x1"].max(), result.table["x2"].max()))
    tight = JointOcp(ocp.kind, ocp.params, Limits(stroke_max=reached - 1e-3), ocp.transcription)
    verdict = evaluate("p2p", tight, JointModel(), sol, data)
    assert verdict.status == "limits_violated" and not verdict.valid
    assert "stroke_max" in verdict.reason


def test_a_table_that_disagrees_with_its_resimulation_is_unverified(solved):
    """The same states and flows judged with a heavier piston (+20 %): the independent
    re-simulation no longer reproduces them, so the table is `unverified`, not valid."""
    ocp, sol, data, _ = solved
    heavy = replace(ocp.params, piston_mass=1.2 * ocp.params.piston_mass)
    other = JointOcp(ocp.kind, heavy, ocp.limits, ocp.transcription)
    verdict = evaluate("p2p", other, JointModel(), sol, data)
    assert verdict.status == "unverified" and not verdict.valid
    assert verdict.resim_errors["resim_theta_error"] > 1e-4


# ------------------------------------------------------------- studies with a task OCP
def _task_study(tmp_path):
    (tmp_path / "task.yaml").write_text(
        yaml.safe_dump(
            {
                "transcription": {"intervals": 60},
                "problem": {
                    "kind": "point_to_point",
                    "duration": 0.5,
                    "theta_start": 1.5707963,
                    "theta_end": 1.8,
                    "stiffness": 100.0,
                },
            }
        )
    )
    path = tmp_path / "study.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "designs": {"sweep": {"hpa_volume": [1.5e-4, 3.0e-4], "precharge_pressure": [2e6]}},
                "task": {"file": "task.yaml"},
            }
        )
    )
    return path


def _rows(out):
    with open(out / "summary.csv") as handle:
        rows = list(csv.DictReader(handle))
    return [{k: v for k, v in r.items() if k != "task_solve_time"} for r in rows]


@pytest.fixture(scope="module")
def serial_task_rows(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("task_serial")
    study_mod.run_study(_task_study(tmp), tmp / "out", "serial", log=lambda m: None)
    rows = _rows(tmp / "out")
    assert all(r["task_feasible"] == "True" for r in rows)
    return rows


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["process", "dask"])
def test_task_study_on_the_pool_and_dask_gives_the_serial_numbers(
    tmp_path, serial_task_rows, executor
):
    study_mod.run_study(
        _task_study(tmp_path), tmp_path / "out", executor, workers=2, log=lambda m: None
    )
    assert _rows(tmp_path / "out") == serial_task_rows


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("dask") is None, reason="no dask command")
def test_task_study_on_a_real_dask_scheduler_over_tcp(tmp_path, serial_task_rows):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1, started and stopped by
    the test; the study runs on them through `--scheduler tcp://…` and gives the serial rows."""
    from dask.distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = shutil.which("dask")
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [dask, "worker", address, "--nthreads", "1", "--no-dashboard"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        deadline = time.time() + 60
        while True:  # wait for both workers
            try:
                with Client(address, timeout=5) as client:
                    if len(client.scheduler_info()["workers"]) == 2:
                        break
            except OSError:
                pass
            assert time.time() < deadline, "the local dask cluster did not come up"
            time.sleep(0.5)
        out = tmp_path / "out"
        from bmvsa_ocp import cli

        code = cli.main(
            [
                "study",
                str(_task_study(tmp_path)),
                "--out",
                str(out),
                "--executor",
                "dask",
                "--scheduler",
                address,
            ]
        )
        assert code == 0
        assert _rows(out) == serial_task_rows
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


# --------------------------------------------------------------------------- gravity
def test_gravity_against_a_pendulum_link_with_the_oil_held():
    """A link of 0.5 kg with its centre of mass 0.1 m out (J_link = 0.01 kg m²), the oil held
    at the gravity-free equilibrium at θ_a = 1.2 rad with K_joint = 60 N m/rad. Closed forms
    (linearised about θ_a): the link settles at θ_a + δ with
        δ = −m g l cos θ_a / (K_joint − m g l sin θ_a),
    and oscillates about it at ω² = (K_joint − m g l sin θ)/J_eff. Flipping gravity's sign
    changes δ's sign and the frequency, so both checks can fail."""
    weightless = JointParameters(link_inertia=0.01, viscous_damping=0.0)
    theta_a, k = 1.2, 60.0
    x0 = equilibrium_state(weightless, theta_a, k, mean_force=5.0)
    p = replace(weightless, link_mass=0.5, link_com_distance=0.1)
    mgl = p.link_mass * p.gravity * p.link_com_distance
    delta = -mgl * math.cos(theta_a) / (k - mgl * math.sin(theta_a))
    dt = 1e-4
    res = simulate(
        PassiveController(dt),
        PlantSettings(p, tolerance=1e-10),
        x0,
        1.0,
        lambda t: np.zeros_like(np.asarray(t, dtype=float)),
        lambda t: np.vstack([np.full(np.size(t), theta_a), np.full(np.size(t), k)]),
        Limits(),
    )
    t, th = res.table["t"], res.table["theta"]
    # released at θ_a (not at rest for gravity): it swings about θ_a + δ, amplitude |δ|
    centre = 0.5 * (th.max() + th.min())
    assert centre - theta_a == pytest.approx(delta, rel=0.02)
    assert res.table["theta_eq"][-1] - theta_a == pytest.approx(delta, rel=0.02)
    s = th - centre
    up = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    period = float(np.mean(np.diff(t[up])))
    j_eff = p.effective_inertia
    omega = math.sqrt((k - mgl * math.sin(theta_a + delta)) / j_eff)
    assert 2 * math.pi / period == pytest.approx(omega, rel=0.01)
