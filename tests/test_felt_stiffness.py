"""Felt stiffness (docs/physics.md#felt-stiffness as documented in sim/stiffness.py): what an
external moment meets, per controller and objective, quasi-static and over frequency; the objective
in OCPs."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.ocp.kinds import PointToPoint
from bmvsa_ocp.ocp.problems import JointOcp, TranscriptionSettings
from bmvsa_ocp.params import JointParameters
from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulation
from bmvsa_ocp.sim.stiffness import (
    StiffnessProbe,
    dynamic_stiffness_rows,
    passive_dynamic_stiffness,
    quasi_static_stiffness,
)
from bmvsa_ocp.spec import SpecError

#: A design other than Table I (larger, softer-charged HPAs on a smaller pulley):
#: reachable 11.5–184.8 N m/rad.
DESIGN = {"hpa_volume": 2.0e-4, "gas_constant": 400.0, "pulley_radius": 0.045}


def _ramp_file(tmp_path, stiffness: float, controllers: list[dict]) -> object:
    """A slow 0 → 0.4 N m moment ramp at a constant angle and stiffness."""
    spec = {
        "name": f"ramp_{stiffness:g}",
        "model": {"parameters": "lugo2019", "overrides": DESIGN},
        "scenario": {
            "duration": 2.5,
            "theta_ref": 1.7,
            "stiffness_ref": stiffness,
            "tau_ext": {
                "type": "ramp",
                "start_time": 0.3,
                "end_time": 2.3,
                "start": 0.0,
                "end": 0.4,
            },
            "initial": {"preload_force": 6.0},
        },
        "controllers": controllers,
    }
    path = tmp_path / f"ramp_{stiffness:g}.yaml"
    path.write_text(yaml.safe_dump(spec))
    return load_simulation(path)


def _felt(sim) -> dict[str, dict]:
    out = {}
    for c in sim.spec.controllers:
        case = run_controller(sim, sim.controller(c))
        assert case.verified, c.name
        out[c.name] = case.metrics
    return out


@pytest.mark.slow
@pytest.mark.parametrize("stiffness", [25.0, 60.0, 150.0])
def test_felt_stiffness_on_a_slow_moment_ramp(tmp_path, stiffness):
    """The acceptance of issue 10: NMPC `equilibrium` within 5 % of K_d, the exact paper-type
    controller `equilibrium` within 10 %, NMPC `position` at least 20 K_d."""
    sim = _ramp_file(
        tmp_path,
        stiffness,
        [
            {"name": "nmpc", "type": "nmpc"},
            {"name": "nmpc_position", "type": "nmpc", "objective": "position"},
            {"name": "exact", "type": "exact", "preload_force": 6.0},
        ],
    )
    felt = _felt(sim)
    assert felt["nmpc"]["K_apparent"] == pytest.approx(stiffness, rel=0.05)
    assert felt["nmpc"]["K_apparent_ratio"] == pytest.approx(1.0, rel=0.05)
    assert felt["exact"]["K_apparent"] == pytest.approx(stiffness, rel=0.10)
    assert felt["nmpc_position"]["K_apparent"] >= 20 * stiffness
    # the equilibrium controllers track the rest angle, the servo the angle itself
    assert felt["nmpc"]["theta_eq_rms_error"] < 1e-4
    assert felt["nmpc_position"]["theta_rms_error"] < 1e-3


def test_paper_controller_as_printed_felt_through_its_virtual_spring(tmp_path):
    """The paper's controller (objective position, K_E = 2500 N/m) presents 2 K_E r² whatever
    K_d is; with `objective: equilibrium` its virtual spring follows K_d."""
    sim = _ramp_file(
        tmp_path,
        60.0,
        [
            {"name": "paper", "type": "paper"},
            {"name": "paper_eq", "type": "paper", "objective": "equilibrium"},
            {"name": "exact_position", "type": "exact", "objective": "position"},
        ],
    )
    felt = _felt(sim)
    spring = 2 * 2500.0 * DESIGN["pulley_radius"] ** 2
    assert felt["paper"]["K_apparent"] == pytest.approx(spring, rel=0.05)
    assert felt["exact_position"]["K_apparent"] == pytest.approx(spring, rel=0.05)
    assert felt["paper_eq"]["K_apparent"] == pytest.approx(60.0, rel=0.10)


def _probe_file(tmp_path, controllers, stiffness=100.0, damping=20.0) -> object:
    spec = {
        "name": "probe",
        "model": {
            "parameters": "lugo2019",
            "overrides": {**DESIGN, "viscous_damping": damping},
        },
        "scenario": {
            "duration": 3.0,
            "theta_ref": 1.7,
            "stiffness_ref": stiffness,
            "initial": {"preload_force": 5.0},
            "stiffness_probe": {
                "amplitude": 0.005,
                "frequency_min": 1.0,
                "frequency_max": 20.0,
                "count": 8,
                "settle": 2.0,
            },
        },
        "controllers": controllers,
    }
    path = tmp_path / "probe.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_dynamic_stiffness_of_the_passive_joint_matches_the_closed_form(tmp_path):
    """Oil held: K_app(jω) = K_joint + jωB − ω² J_eff within 2 % from 1 to 20 Hz (the
    resonance, 33 Hz, lies above; k_v = 20 N s/m lets the start transient decay in 2 s)."""
    sim = load_simulation(_probe_file(tmp_path, [{"name": "passive", "type": "passive"}]))
    case = run_controller(sim, sim.controller(sim.spec.controllers[0]))
    rows = dynamic_stiffness_rows(sim, [case])
    p = sim.plant.params
    assert [r["frequency"] for r in rows][-1] == 20.0
    for r in rows:
        closed = passive_dynamic_stiffness(
            [r["frequency"]], 100.0, 2 * p.viscous_damping * p.pulley_radius**2, p.effective_inertia
        )[0]
        assert r["K_magnitude"] == pytest.approx(abs(closed), rel=0.02), r
        assert math.radians(r["K_phase_deg"]) == pytest.approx(np.angle(closed), abs=0.02), r
    # and the magnitude really falls with frequency (mass line): 20 Hz well below K
    assert rows[-1]["K_magnitude"] < 0.5 * rows[0]["K_magnitude"]


def test_simulate_cli_reports_felt_stiffness(tmp_path):
    """comparison.csv has K_apparent next to K_joint; the probe writes dynamic_stiffness.csv
    and .png with one row per controller and frequency."""
    path = _probe_file(
        tmp_path,
        [
            {"name": "passive", "type": "passive"},
            {"name": "exact", "type": "exact", "preload_force": 5.0},
        ],
    )
    out = tmp_path / "out"
    assert cli.main(["simulate", str(path), "--out", str(out)]) == 0
    with open(out / "comparison.csv") as fh:
        rows = list(csv.DictReader(fh))
    head = list(rows[0])
    assert head.index("K_apparent") == head.index("K_joint") + 1
    assert {r["objective"] for r in rows} == {"equilibrium"}
    with open(out / "dynamic_stiffness.csv") as fh:
        dyn = list(csv.DictReader(fh))
    assert len(dyn) == 2 * len(
        StiffnessProbe(amplitude=1.0, frequency_min=1.0, frequency_max=20.0, count=8).frequencies
    )
    assert (out / "dynamic_stiffness.png").stat().st_size > 1000
    assert "K_apparent" in (out / "comparison.md").read_text()


def test_quasi_static_fit_recovers_a_known_compliance(rng):
    """δ = τ/K + tracking noise, with a moment step whose transient window is left out."""
    t = np.arange(0.0, 6.0, 1e-3)
    tau = np.where(t > 1.0, 0.3, 0.0) + 0.1 * np.sin(2 * np.pi * 0.2 * t)
    k_d = 60.0 + 10 * np.sin(2 * np.pi * 0.1 * t)
    k_true = 0.8 * k_d
    delta = tau / k_true + 1e-5 * rng.standard_normal(t.size)
    delta[(t > 1.0) & (t < 1.5)] += 0.05  # a transient inside the settle window
    out = quasi_static_stiffness(t, 1.0 + delta, np.ones_like(t), tau, k_d, k_d, settle=1.0)
    assert out["K_apparent_ratio"] == pytest.approx(0.8, rel=1e-2)
    jump = t[t > 1.0][0]  # the first sample at the new level
    kept = (t < jump) | (t >= jump + 1.0)
    assert out["K_d_mean"] == pytest.approx(np.mean(k_d[kept]), rel=1e-12)
    none = quasi_static_stiffness(t, 1.0 + delta, np.ones_like(t), 0 * tau, k_d, k_d)
    assert none["K_apparent"] is None


def test_felt_stiffness_is_fitted_against_the_governed_references():
    """A θ_ref step the governor turns into a ramp (the log's governor_theta_clip at the 5 ms
    samples, NaN between them) and a K_d beyond reach clipped to 80 N m/rad: the joint sits
    on the governed reference, deflected by τ/K_gov. Against the governed references the fit
    reads K_app/K_d = 1; against the requested ones the ramp's lag would count as
    deflection. The second after the requested step is left out."""
    from bmvsa_ocp.sim.metrics import felt_stiffness, governed_references

    t = np.arange(0.0, 6.0, 1e-3)
    theta_req = np.where(t >= 2.0, 1.9, 1.5)
    theta_gov = 1.5 + np.clip((t - 2.0) * 1.0, 0.0, 0.4)  # the governed ramp at 1 rad/s
    k_req, k_gov = np.full(t.size, 100.0), np.full(t.size, 80.0)
    tau = 0.4 * t / 6.0 - 0.2  # a slow moment ramp
    sampled = np.arange(t.size) % 5 == 0
    table = {
        "t": t,
        "theta": theta_gov + tau / k_gov,
        "theta_ref": theta_req,
        "K_joint_ref": k_req,
        "K_joint": k_gov,
        "governor_theta_clip": np.where(sampled, theta_gov - theta_req, np.nan),
        "governor_stiffness_clip": np.where(sampled, k_gov - k_req, np.nan),
    }
    th, k = governed_references(table)
    np.testing.assert_allclose(k, 80.0)
    assert np.max(np.abs(th - theta_gov)) < 1.0 * 5e-3 + 1e-12  # held for one sample at most
    out = felt_stiffness(table, tau)
    assert out["K_apparent_ratio"] == pytest.approx(1.0, rel=1e-2)
    assert out["K_d_mean"] == pytest.approx(80.0)
    assert out["K_apparent_samples"] == t.size - 1000  # [2 s, 3 s) after the step left out


def test_probe_frequencies_and_checks():
    probe = StiffnessProbe(amplitude=0.01, frequency_min=0.1, frequency_max=30.0, count=16)
    f = probe.frequencies
    assert f[0] == pytest.approx(0.1) and f[-1] == pytest.approx(30.0)
    assert np.allclose(np.round(f / 0.1), f / 0.1)  # whole periods in the window
    assert probe.check(20.0, 1e-3) == []
    assert "duration" in probe.check(5.0, 1e-3)[0]
    assert "Nyquist" in probe.check(20.0, 0.02)[0]


def test_probe_that_does_not_fit_is_a_clear_error(tmp_path):
    path = _probe_file(tmp_path, [{"name": "passive", "type": "passive"}])
    spec = yaml.safe_load(path.read_text())
    spec["scenario"]["duration"] = 1.5
    path.write_text(yaml.safe_dump(spec))
    with pytest.raises(SpecError, match="stiffness_probe"):
        load_simulation(path)


def test_passive_controller_cannot_hold_a_position(tmp_path):
    path = _probe_file(tmp_path, [{"name": "p", "type": "passive", "objective": "position"}])
    with pytest.raises(SpecError, match="passive"):
        load_simulation(path)


@pytest.mark.parametrize("objective", ["position", "equilibrium"])
def test_point_to_point_objective_under_a_constant_moment(objective):
    """Rest-to-rest under τ_ext = 0.3 N m at 60 N m/rad: `position` ends at θ_end, `equilibrium`
    ends with its rest angle θ_eq at θ_end and the link deflected by ≈ τ_ext/K."""
    kind = PointToPoint(
        kind="point_to_point",
        duration=0.5,
        theta_start=math.pi / 2,
        theta_end=1.8,
        stiffness=60.0,
        tau_ext=0.3,
        objective=objective,
    )
    ocp = JointOcp(kind, JointParameters(), transcription=TranscriptionSettings(intervals=50))
    sol, data = ocp.solve(ocp.build())
    assert sol.success
    from bmvsa_ocp.models import JointModel
    from bmvsa_ocp.ocp.result import evaluate

    result = evaluate("p2p", ocp, JointModel(), sol, data)
    assert result.valid, result.reason
    tab = result.table
    if objective == "position":
        assert tab["theta"][-1] == pytest.approx(1.8, abs=1e-6)
        assert tab["theta_eq"][-1] == pytest.approx(1.8 - 0.3 / 60.0, rel=0.02)
    else:
        assert tab["theta_eq"][-1] == pytest.approx(1.8, abs=1e-6)
        assert tab["theta"][-1] == pytest.approx(1.8 + 0.3 / 60.0, rel=0.02)
        assert tab["theta_eq"][0] == pytest.approx(math.pi / 2, abs=1e-9)
    assert tab["K_joint_eq"][-1] == pytest.approx(60.0, rel=0.011)


@pytest.mark.parametrize("link_mass", [0.0, 0.4])
@pytest.mark.parametrize("deflection", [-0.2, 0.05, 0.2])
def test_equilibrium_angle_output_against_an_independent_root(link_mass, deflection):
    """`theta_eq` (four Newton steps from θ) equals the root of r (F1 − F2) + τ_g found by
    bracketing (scipy's brentq on the closed-form pressures, not CasADi), within 1e-12 rad,
    from 0.2 rad away; `K_joint_eq` is K_joint there."""
    from scipy.optimize import brentq

    from bmvsa_ocp.models import JointModel, equilibrium_state

    p = JointParameters(link_mass=link_mass)
    x = equilibrium_state(p, 1.7, 60.0, mean_force=5.0)
    S, C, v0, r = p.piston_area, p.gas_constant, p.hpa_volume, p.pulley_radius

    def moment(theta):
        dx = r * (theta - p.theta_mid)
        v = (v0 - x[2] - S * dx, v0 - x[3] + S * dx, v0 - x[4] + S * dx, v0 - x[5] - S * dx)
        F1, F2 = S * C * (1 / v[1] - 1 / v[0]), S * C * (1 / v[3] - 1 / v[2])
        tau_g = -p.link_mass * p.gravity * p.link_com_distance * math.cos(theta)
        return r * (F1 - F2) + tau_g, r**2 * S**2 * C * sum(1 / vi**2 for vi in v)

    root = brentq(lambda th: moment(th)[0], 1.4, 2.0, xtol=1e-15)
    model = JointModel()
    moved = x.copy()
    moved[0] += deflection
    y = dict(
        zip(
            model.output_names,
            np.array(model.outputs(moved, np.zeros(4), [0.0], p.vector())).ravel(),
            strict=True,
        )
    )
    assert y["theta_eq"] == pytest.approx(root, abs=1e-12)
    assert y["K_joint_eq"] == pytest.approx(moment(root)[1], rel=1e-12)
    assert root == pytest.approx(1.7, abs=1e-9)  # equilibrium_state put it at 1.7
