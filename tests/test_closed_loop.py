"""Closed loop: the paper's controllers in the simulator, the limit monitor, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.control.paper import JointReference, PaperController
from bmvsa_ocp.models import JointModel, equilibrium_state
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.signals import make_signal
from bmvsa_ocp.sim.closed_loop import PlantSettings, SensorSettings, simulate
from bmvsa_ocp.sim.monitor import limit_report
from bmvsa_ocp.verify import STATE_COLUMNS, resimulate

P = JointParameters()
PAPER = {
    "theta": {"type": "sine", "offset": np.pi / 2, "amplitude": np.pi / 4, "frequency": 0.1},
    "stiffness": {"type": "sine", "offset": 50.0, "amplitude": 25.0, "frequency": 0.1},
    "tau": {"type": "square", "baseline": 0.0, "amplitude": 0.5, "frequency": 0.1, "phase": 0.5},
}


def run(variant, theta, stiffness, tau, duration, dt=1e-3, plant=None, sensors=None, x0=None):
    th, k, d = make_signal(theta), make_signal(stiffness), make_signal(tau)
    ctrl = PaperController(JointReference(th, k), P, variant=variant, sample_time=dt)
    plant = plant or PlantSettings()
    if x0 is None:
        x0 = equilibrium_state(plant.params, float(th(0.0)), float(k(0.0)))
    res = simulate(
        ctrl, plant, x0, duration, d, lambda t: np.vstack([th(t), k(t)]), Limits(), sensors
    )
    return res.table


def fitted_rate(t, e, t0, t1):
    sel = (t >= t0) & (t <= t1)
    return -np.polyfit(t[sel], np.log(np.abs(e[sel])), 1)[0]


def test_exact_variant_error_dynamics_decay_at_gamma_and_lambda():
    """ė = −|γ| e and ė_p = −|λ| e_p (Table I: |γ| = 70, |λ| = 100), fitted from a step in the
    angle and stiffness references (ideal valves, 0.1 ms sampling)."""
    x0 = equilibrium_state(P, np.pi / 2, 50.0)
    table = run(
        "exact",
        np.pi / 2 + 0.01,
        50.5,
        0.0,
        0.05,
        dt=1e-4,
        plant=PlantSettings(valve_saturation=False),
        x0=x0,
    )
    t = table["t"]
    assert fitted_rate(t, table["e1"], 0.002, 0.04) == pytest.approx(70, rel=0.02)
    # actuator 2 is not asked to pull (τ* > 0): e2 starts at 0 and stays at the sampling
    # residual (the joint accelerates within a sample while the flows are held)
    assert np.abs(table["e2"]).max() < 1e-2 * np.abs(table["e1"]).max()
    assert fitted_rate(t, table["ep1"], 0.002, 0.03) == pytest.approx(100, rel=0.02)
    assert fitted_rate(t, table["ep2"], 0.002, 0.03) == pytest.approx(100, rel=0.02)


def test_paper_variant_is_not_exact_when_pressures_differ():
    """The approximate inverse (10)–(11) is exact only at P1 = P2: with 200 N of co-contraction
    (P1 ≈ 4.5 MPa, P2 ≈ 5.1 MPa) the paper variant's pressure error no longer decays at |λ|,
    while the exact variant's still does."""
    x0 = equilibrium_state(P, np.pi / 2, 100.0, mean_force=200.0)
    rates = {}
    for variant in ("paper", "exact"):
        table = run(
            variant,
            np.pi / 2 + 0.01,
            100.5,
            0.0,
            0.05,
            dt=1e-4,
            plant=PlantSettings(valve_saturation=False),
            x0=x0,
        )
        rates[variant] = fitted_rate(table["t"], table["ep1"], 0.002, 0.03)
    assert rates["exact"] == pytest.approx(100, rel=0.02)
    assert abs(rates["paper"] - 100) > 20


def test_closed_loop_log_is_consistent_with_its_flows():
    """The plant states in the log re-simulate from the logged flows (RK4 and DOP853)."""
    table = run("exact", PAPER["theta"], PAPER["stiffness"], PAPER["tau"], 6.0)
    X = np.vstack([table[c] for c in STATE_COLUMNS])
    tau = make_signal(PAPER["tau"])
    err = np.abs(resimulate(JointModel(), table, P, tau) - X)
    assert err[0].max() < 1e-6 and err[2:].max() < 1e-12
    short = {k: v[:501] for k, v in table.items()}
    err = np.abs(resimulate(JointModel(), short, P, tau, method="dop853") - X[:, :501])
    assert err[0].max() < 1e-6


def test_limit_monitor_reports_a_slack_cable():
    """A 0.5 N m step on the paper's controller without co-contraction: cable 1 goes slack by
    τ/(2r) − T_pre = 4.24 N (docs/physics.md#cable-pre-load) before the actuators respond; the
    monitor shows it (the plant flags the slack and goes on: `cable_slack: flag`)."""
    step = {"type": "step", "time": 0.2, "before": 0.0, "after": 0.5}
    table = run("paper", np.pi / 2, 50.0, step, 0.5, plant=PlantSettings(cable_slack="flag"))
    report = limit_report(table, Limits(), P)
    assert report["tension_min"]["time_outside"] > 0
    assert report["tension_min"]["worst_excursion"] == pytest.approx(4.24, abs=0.05)
    assert report["tension_min"]["first_time"] == pytest.approx(0.2, abs=1e-9)


def test_limit_monitor_reports_gas_volume_below_minimum():
    """Asked for more than the reachable 276.8 N m/rad, the paper's controller, blind to limits,
    compresses the gas below v_min (the HPA's 4:1 limit); the monitor counts time and depth."""
    ramp = {"type": "ramp", "start_time": 0.0, "end_time": 0.5, "start": 250.0, "end": 300.0}
    table = run("paper", np.pi / 2, ramp, 0.0, 1.5)
    report = limit_report(table, Limits(), P)
    assert report["gas_volume_min"]["time_outside"] > 0.01
    assert report["gas_volume_min"]["worst_excursion"] > 0


def test_seed_integrator_and_sample_time_change_results_only_as_expected():
    base = dict(theta=PAPER["theta"], stiffness=PAPER["stiffness"], tau=PAPER["tau"], duration=1.0)
    noisy = SensorSettings(pressure_noise=2e3, encoder_resolution=1e-4, seed=1)
    a = run("exact", **base, sensors=noisy)
    b = run("exact", **base, sensors=noisy)
    c = run(
        "exact", **base, sensors=SensorSettings(pressure_noise=2e3, encoder_resolution=1e-4, seed=2)
    )
    np.testing.assert_array_equal(a["theta"], b["theta"])  # same seed: the same run
    assert np.abs(a["theta"] - c["theta"]).max() > 0  # another seed: another noise sequence
    rms = [np.sqrt(np.mean((x["K_joint"] - x["K_joint_ref"]) ** 2)) for x in (a, c)]
    assert rms[1] == pytest.approx(rms[0], rel=0.3)  # ... with the same statistics
    ideal = run("exact", **base)
    tight = run("exact", **base, plant=PlantSettings(tolerance=1e-11))
    rk4 = run("exact", **base, plant=PlantSettings(integrator="rk4", substeps=20))
    assert np.abs(ideal["theta"] - tight["theta"]).max() < 1e-6
    assert np.abs(ideal["theta"] - rk4["theta"]).max() < 1e-6
    # the sampled-data loop converges as the sample time shrinks: 1 ms → 0.5 ms → 0.25 ms
    half, quarter = run("exact", **base, dt=5e-4), run("exact", **base, dt=2.5e-4)
    d1 = np.abs(ideal["theta"] - quarter["theta"][::4]).max()
    d2 = np.abs(half["theta"] - quarter["theta"][::2]).max()
    assert d2 < 0.7 * d1


def test_cli_simulate_writes_log_figures_and_report(tmp_path):
    doc = yaml.safe_load(
        (Path(__file__).resolve().parents[1] / "problems" / "paper_lugo2019.yaml").read_text()
    )
    doc["scenario"]["duration"] = 6.0
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    assert cli.main(["simulate", str(path), "--out", str(out)]) == 0
    for name in (
        "fig07_torque",
        "fig08_angle",
        "fig09_stiffness",
        "fig10_point_B",
        "fig11_positions",
        "fig12_actuator_stiffness",
        "fig13_tensions",
    ):
        assert (out / f"{name}.png").stat().st_size > 1000
    report = (out / "README.md").read_text()
    assert "virtual-spring prediction" in report and "| paper | exact |" in report
    meta = json.loads((out / "paper" / "metadata.json").read_text())
    assert meta["resimulation"]["verified"] is True
    assert meta["limit_monitor"]["tension_min"]["time_outside"] > 0
    offset = meta["metrics"]["theta_offset_loaded_minus_unloaded"]
    assert offset == pytest.approx(0.5 / (2 * 2500 * P.pulley_radius**2), rel=0.1)


def test_cli_simulate_bad_input(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(
        "scenario: {duration: 1, theta_ref: 1.5, stiffness_ref: 50}\n"
        "controllers: [{name: a, type: fuzzy}]\n"
    )
    assert cli.main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "controllers[0].type" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
