"""Fault detection and accommodation in the NMPC (issue 14, item 2; `control.diagnosis`).

A paper-type scenario (θ ± π/4 at 0.5 Hz, K_d 50 ± 25 N m/rad, a 0.5 N m square moment at
1 Hz), 0.6 s, one fault at 0.3 s per run. For each fault type: it is detected within 0.1 s
with the right type and target, the action is the one the diagnosis declares, its estimate is
close to the injected magnitude, nothing else is flagged, and the joint stays inside its
limits (time outside ≤ 0.05 s) with a log that verifies. Without a fault nothing is flagged.
"""

from __future__ import annotations

import math
import tempfile
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp.ocp import jit
from bmvsa_ocp.sim.faults import false_alarms
from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulations
from paper_task import paper_task, run_task

FAULT_TIME = 0.3
FAULTS = {
    "none": None,
    "valve_stuck": {"type": "valve_stuck", "valve": "q12", "flow": -1.0e-5},
    "gauge_dropout": {"type": "gauge_dropout", "gauge": "P21", "duration": 0.2},
    "gauge_bias": {"type": "gauge_bias", "gauge": "P11", "bias": 2.0e5},
    "gas_leak": {"type": "gas_leak", "accumulator": "22", "rate": 0.5},
    "encoder_glitch": {"type": "encoder_glitch", "offset": 0.02},
}
#: (target, the estimate the diagnosis should find, its relative tolerance)
EXPECTED = {
    "valve_stuck": ("q12", -1.0e-5, 0.2),
    "gauge_dropout": ("P21", None, None),
    "gauge_bias": ("P11", 2.0e5, 0.05),
    "gas_leak": ("22", None, None),
    "encoder_glitch": ("encoder", 0.02, 0.1),
}


def _paper_type_run(
    name: str, faults: list, duration: float, noisy: bool, nmpc: dict | None, with_ctrl=False
):
    """One closed loop of an NMPC (its `nmpc` block, if given) on the paper-type task
    (tests/paper_task.py) with these `faults`, the gauges and encoder `NOISY` if `noisy`:
    (simulation, case), and the controller after the run if `with_ctrl`."""
    controller = {"name": "nmpc", "type": "nmpc", "sample_time": 0.005}
    controller = {**controller, **({"nmpc": nmpc} if nmpc else {})}
    sim, case, ctrl = run_task(paper_task(name, faults, duration, controller, noisy))
    return (sim, case, ctrl) if with_ctrl else (sim, case)


@cache
def run(name: str, noisy: bool = False, duration: float = 0.6):
    """One closed loop of the default NMPC with fault `name` at 0.3 s."""
    fault = FAULTS[name]
    faults = [] if fault is None else [{**fault, "time": FAULT_TIME}]
    # on by default where faults are injected; asked for here so that the fault-free runs
    # check for false alarms
    return _paper_type_run(name, faults, duration, noisy, {"fault_diagnosis": True})


def test_without_a_fault_nothing_is_flagged():
    _, case = run("none")
    assert case.result.detections == []
    assert case.verified


def test_diagnosis_is_on_where_faults_are_injected_and_off_elsewhere():
    """A simulation file's NMPC diagnoses when its scenario injects faults (unless the file
    says otherwise); the library default is off."""
    from bmvsa_ocp.control.nmpc import NmpcSettings

    assert NmpcSettings().fault_diagnosis is None
    sim, _ = run("gauge_dropout")
    (spec,) = sim.spec.controllers
    doc = spec.model_dump()
    doc["nmpc"]["fault_diagnosis"] = None
    from bmvsa_ocp.sim.scenario import ControllerSpec

    ctrl = sim.controller(ControllerSpec.model_validate(doc))
    assert ctrl.s.fault_diagnosis is True


def test_noisy_sensors_raise_no_false_alarm():
    """Quantised encoder, differenced rate, 5 kPa gauge noise, 2 s without a fault."""
    _, case = run("none", noisy=True, duration=2.0)
    assert case.result.detections == []


@pytest.mark.parametrize("name", list(EXPECTED))
def test_each_fault_is_detected_within_a_tenth_of_a_second_and_accommodated(name):
    sim, case = run(name)
    res = case.result
    (record,) = res.faults
    target, value, rel = EXPECTED[name]
    assert record["detected_at"] is not None, res.detections
    assert record["detected_at"] - record["active_from"] <= 0.1 + 1e-9
    assert record["action"]
    assert false_alarms(sim.faults, res.detections) == []
    first = next(d for d in res.detections if d["type"] == name and d["target"] == target)
    if value is not None:
        assert first["estimate"] == pytest.approx(value, rel=rel)
    assert case.verified, case.resim_errors
    outside = {k: v["time_outside"] for k, v in case.limits.items() if k != "flow_max"}
    assert max(outside.values(), default=0.0) <= 0.05, outside
    assert res.slack is None


def test_a_stuck_valve_is_fixed_in_the_plan():
    """After detection the NMPC commands the stuck valve's measured flow: it plans with it."""
    _, case = run("valve_stuck")
    tab = case.result.table
    at = next(d["detected_at"] for d in case.result.detections if d["type"] == "valve_stuck")
    after = tab["t"] > at + 1e-9
    estimate = case.result.detections[0]["estimate"]
    assert np.allclose(tab["q12_cmd"][after], estimate, rtol=1e-9, atol=1e-12)


def test_a_fast_leak_within_twice_what_a_valve_refills_is_accommodated():
    """0.5 /s on accumulator 22: its drain (1.4 q_max) is beyond what valve q22 refills, but
    within `LEAK_HOLD_FLOW` (2 q_max): the NMPC keeps controlling with the drain in its oil
    estimate and the leaking gas's bound. With the former hold (valves closed at a drain
    beyond q_max) cable 2 went slack 10 ms after it and the rigid-cable plant stopped the
    log; accommodated the run goes to its end with no limit left."""
    _, case = run("gas_leak")
    tab = case.result.table
    assert tab["t"][-1] == pytest.approx(0.6)
    assert np.nanmax(tab["nmpc_safe_hold"]) == 0.0
    assert "accommodated" in case.result.detections[0]["action"]
    outside = {k: v["time_outside"] for k, v in case.limits.items() if k != "flow_max"}
    assert max(outside.values(), default=0.0) == 0.0, outside


def test_a_dropped_gauge_costs_no_tracking():
    """The model's estimate stands in for the gauge: θ RMS within 5 % of the fault-free run."""
    _, clean = run("none")
    _, dropped = run("gauge_dropout")
    assert dropped.metrics["theta_rms_error"] == pytest.approx(
        clean.metrics["theta_rms_error"], rel=0.05
    )


#: the top-of-range design of problems/robustness_matrix.yaml (P0 2 MPa, C 400 J)
TOP = {"hpa_volume": 2.0e-4, "gas_constant": 400.0, "pulley_radius": 0.045}


def run_on_top(fault: dict, duration: float = 1.6):
    """The default NMPC on the top-of-range design (θ ± 0.5 rad at 0.3 Hz, K_d 60 ± 30 N m/rad,
    a 0.4 N m square moment at 0.5 Hz) with `fault` at 1 s: a file none of the thresholds
    were set on."""
    doc = {
        "model": {"parameters": "lugo2019", "overrides": TOP},
        "scenario": {
            "duration": duration,
            "theta_ref": {
                "type": "sine",
                "offset": math.pi / 2,
                "amplitude": 0.5,
                "frequency": 0.3,
            },
            "stiffness_ref": {"type": "sine", "offset": 60.0, "amplitude": 30.0, "frequency": 0.3},
            "tau_ext": {
                "type": "square",
                "amplitude": 0.4,
                "frequency": 0.5,
                "phase": 0.5,
            },
            "faults": [{**fault, "time": 1.0}],
        },
        "controllers": [{"name": "nmpc", "type": "nmpc", "sample_time": 0.005}],
    }
    path = Path(tempfile.mkdtemp(prefix="bmvsa_faults_top_")) / "top.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    (sim,) = load_simulations(path)
    (ctrl,) = sim.controllers()
    return sim, run_controller(sim, ctrl)


def test_a_bias_at_high_pressure_is_found_as_a_bias():
    """−150 kPa on P22 while it reads 5.6 MPa: the implied oil moves by C ΔP / P² ≈ 1 % of v0
    only, below a threshold on oil of 2 % v0 (which took it for a stuck valve, then raised
    glitches and a leak); the test on the pressure jump finds it as what it is."""
    sim, case = run_on_top({"type": "gauge_bias", "gauge": "P22", "bias": -1.5e5})
    (record,) = case.result.faults
    assert record["detected_at"] - record["active_from"] <= 0.1 + 1e-9
    assert false_alarms(sim.faults, case.result.detections) == []
    first = case.result.detections[0]
    assert (first["type"], first["target"]) == ("gauge_bias", "P22")
    assert first["estimate"] == pytest.approx(-1.5e5, rel=0.05)


@pytest.mark.parametrize(("valve", "flow"), [("q21", 0.0), ("q11", -1.5e-5)])
def test_a_stuck_valve_is_not_taken_for_a_leak_afterwards(valve, flow):
    """Once the stuck flow is in the model the line's evidence starts afresh: the residual
    the detection left behind no longer sums to a leak (before: a safe hold 80 ms later)."""
    sim, case = run_on_top({"type": "valve_stuck", "valve": valve, "flow": flow})
    (record,) = case.result.faults
    assert record["detected_at"] - record["active_from"] <= 0.1 + 1e-9
    assert false_alarms(sim.faults, case.result.detections) == []
    assert np.nanmax(case.result.table["nmpc_safe_hold"]) == 0.0
    outside = {k: v["time_outside"] for k, v in case.limits.items() if k != "flow_max"}
    assert max(outside.values(), default=0.0) <= 0.05, outside


def test_a_slow_leak_is_told_from_a_stuck_valve_and_accommodated():
    """0.2 /s on accumulator 11 of the top design: its apparent flow (0.8 q_max) a valve could
    deliver, but the line's implied oil does not run straight while the commands vary (a
    stuck valve's would); y − ∫q_cmd does. Declared a leak at once, with its rate (before: a
    stuck q11 at 85 ms, a false alarm, and the leak 80 ms later). Its drain is within what
    valve q11 refills: the NMPC keeps controlling (no hold) with the drain in its oil estimate
    and the leaking gas's true volume on v_min, and for the 1 s that follows keeps every
    limit and both cables taut (the hold let the joint sag: θ RMS 0.56 rad)."""
    sim, case = run_on_top({"type": "gas_leak", "accumulator": "11", "rate": 0.2}, duration=2.0)
    (record,) = case.result.faults
    assert record["detected_at"] - record["active_from"] <= 0.1 + 1e-9
    assert false_alarms(sim.faults, case.result.detections) == []
    (first,) = case.result.detections
    assert (first["type"], first["target"]) == ("gas_leak", "11")
    assert first["estimate"] == pytest.approx(0.2, rel=0.1)
    assert "accommodated" in first["action"]
    tab = case.result.table
    assert tab["t"][-1] == pytest.approx(2.0) and case.verified
    assert np.nanmax(tab["nmpc_safe_hold"]) == 0.0
    outside = {k: v["time_outside"] for k, v in case.limits.items() if k != "flow_max"}
    assert max(outside.values(), default=0.0) == 0.0, outside
    assert case.metrics["theta_rms_error"] < 0.02


def test_a_fast_leak_is_no_bias_and_its_hold_keeps_the_limits():
    """1 /s on accumulator 21: the gauge's reading falls 0.5 % a sample. Against the drift
    observer, which lags a ramp by drain / L, that read as a bias every few samples (36 false
    biases in 1.5 s); against the last reading it is a leak, found in 30 ms, whose drain (2×
    q_max) no valve refills: the declared hold, and with the oil held no limit is left."""
    sim, case = run_on_top({"type": "gas_leak", "accumulator": "21", "rate": 1.0}, duration=1.5)
    assert false_alarms(sim.faults, case.result.detections) == []
    (first,) = case.result.detections
    assert (first["type"], first["target"]) == ("gas_leak", "21")
    assert first["detected_at"] - 1.0 <= 0.1 + 1e-9
    assert first["action"].startswith("safe hold")
    assert first["estimate"] == pytest.approx(1.0, rel=0.1)
    outside = {k: v["time_outside"] for k, v in case.limits.items() if k != "flow_max"}
    assert max(outside.values(), default=0.0) == 0.0, outside


def _line_history(kind: str, commands: str) -> list:
    """The diagnosis fed a synthetic line 11 at rest (θ = π/2) for 0.6 s: commanded flows
    `commands` ("steady": 0.2 q_max; "varying": 0.2 q_max ± 0.5 q_max at 3 Hz), and from
    0.2 s a valve stuck at −0.4 q_max (`kind` "stuck"; once found, commanded at its estimate,
    as the NMPC's plan does) or a leak draining the implied oil at 0.6 q_max ("leak": rate
    λ = 0.6 q_max / V_gas; the implied oil falls by V_gas (e^{λ t} − 1) on top of the
    commanded oil). Returns the events (type, target, estimate, detected_at) and λ."""
    from bmvsa_ocp.control.base import Measurement
    from bmvsa_ocp.control.diagnosis import FaultDiagnosis
    from bmvsa_ocp.params import JointParameters

    params = JointParameters()
    dt, q_max = 0.005, 3e-5
    diag = FaultDiagnosis(params, dt, q_max)
    theta, oil = math.pi / 2, 0.0
    gas0 = diag._volume(0, theta, oil)
    rate = 0.6 * q_max / gas0
    for k in range(121):
        t = k * dt
        wave = 0.5 * math.sin(2 * math.pi * 3 * t) if commands == "varying" else 0.0
        flows = np.array([(0.2 + wave) * q_max, 0.0, 0.0, 0.0])
        if 0 in diag.stuck:  # the plan's flow, and the drain of a suspected leak on top
            flows[0] = diag.stuck[0]
        flows += diag.command_offset
        delivered = -0.4 * q_max if kind == "stuck" and t > 0.2 else flows[0]
        oil += dt * delivered
        implied = oil
        if kind == "leak" and t > 0.2:
            implied = oil - gas0 * (math.exp(rate * (t - 0.2)) - 1.0)
        volumes = [diag._volume(i, theta, implied if i == 0 else 0.0) for i in range(4)]
        pressures = params.gas_constant / np.array(volumes)
        diag.oil_residuals(
            Measurement(t, theta, 0.0, pressures), np.array([implied, 0, 0, 0]), flows
        )
    return [(e.type, e.target, e.estimate, e.detected_at) for e in diag.events], rate


@pytest.mark.parametrize("commands", ["steady", "varying"])
def test_a_stuck_valve_is_a_stuck_valve_whatever_the_commands(commands):
    ((kind, target, flow, _),), _ = _line_history("stuck", commands)
    assert (kind, target) == ("valve_stuck", "q11")
    assert flow == pytest.approx(-0.4 * 3e-5, rel=0.05)


def test_a_leak_under_varying_commands_is_declared_with_its_rate():
    ((kind, target, estimate, _),), rate = _line_history("leak", "varying")
    assert (kind, target) == ("gas_leak", "11")
    assert estimate == pytest.approx(rate, rel=0.1)


def test_a_leak_under_steady_commands_is_told_by_the_suspect_valves_command():
    """Steady commands: both hypotheses run straight, the data at detection cannot tell them
    apart. The valve is fixed in the model as a suspect and commanded at the flow its gauge
    showed; the line follows that step (a working valve), so the leak is declared, within
    `SUSPECT_TIME` of the suspicion and 0.1 s of the onset, with its rate, and nothing else
    (before: a stuck valve first, a false alarm, and the leak 80 ms later)."""
    ((kind, target, estimate, at),), rate = _line_history("leak", "steady")
    assert (kind, target) == ("gas_leak", "11")
    assert estimate == pytest.approx(rate, rel=0.1)
    assert 0.2 < at <= 0.3 + 1e-9


@pytest.mark.parametrize(
    ("fault", "kind", "target"),
    [
        ({"type": "encoder_glitch", "offset": 0.01}, "encoder_glitch", "encoder"),
        ({"type": "gauge_bias", "gauge": "P12", "bias": 6e4}, "gauge_bias", "P12"),
    ],
)
def test_small_faults_on_the_top_design_are_found_as_what_they_are(fault, kind, target):
    """A 10 mrad encoder jump (below the 15 mrad floor a wrong model needs: this run's model
    predicts θ to ~1e-4 rad, and the threshold follows its errors) and a 60 kPa bias on a
    gauge reading ~5.5 MPa (below the threshold at BIAS_MARGIN 3, where its step was read as
    a stuck valve)."""
    sim, case = run_on_top(fault, duration=1.3)
    (record,) = case.result.faults
    assert record["detected_at"] == pytest.approx(1.0)
    assert false_alarms(sim.faults, case.result.detections) == []
    (first,) = case.result.detections
    assert (first["type"], first["target"]) == (kind, target)
    value = fault.get("offset", fault.get("bias"))
    assert first["estimate"] == pytest.approx(value, rel=0.1)


@cache
def run_leak(accumulator: str, rate: float, time: float, noisy: bool, duration: float):
    """The paper-type scenario of `run` at Table I with a gas leak of `rate` on `accumulator`
    from `time` (a leak slower than the CUSUM's allowance)."""
    fault = {"type": "gas_leak", "accumulator": accumulator, "rate": rate, "time": time}
    return _paper_type_run("slow_leak", [fault], duration, noisy, None)


@pytest.mark.parametrize(
    ("accumulator", "rate", "noisy", "within"),
    [
        ("11", 0.1, False, 0.03),  # noise-free gauges: measured 25 ms (5 samples to classify)
        ("11", 0.1, True, 0.06),  # 5 kPa gauges: measured 45 ms
        ("21", 0.05, True, 0.1),  # measured 80 ms
        ("22", 0.05, True, 0.13),  # measured 120 ms: beyond 0.1 s, what the noise allows
    ],
)
def test_a_slow_leak_is_found_by_the_drift_test(accumulator, rate, noisy, within):
    """A leak whose drain λ V_gas (0.15–0.3 q_max at Table I) stays within the CUSUM's
    allowance (0.25 q_max), which the flow residual never found (0.1 /s) or took first for a
    stuck valve: the ramp of y − ∫q_cmd is found, as a leak of that accumulator, with its
    rate, and accommodated; nothing else flagged, no limit left."""
    sim, case = run_leak(accumulator, rate, 0.4, noisy, 0.9)
    (record,) = case.result.faults
    assert record["detected_at"] is not None
    assert record["detected_at"] - record["active_from"] <= within + 1e-9
    assert false_alarms(sim.faults, case.result.detections) == []
    first = case.result.detections[0]
    assert (first["type"], first["target"]) == ("gas_leak", accumulator)
    assert "accommodated" in first["action"]
    if noisy:  # the slope found as the noise lets it: within a factor 2.5 at detection
        assert rate / 2.5 <= first["estimate"] <= 2.5 * rate
    else:
        assert first["estimate"] == pytest.approx(rate, rel=0.05)
    assert case.verified
    assert np.nanmax(case.result.table["nmpc_safe_hold"]) == 0.0
    outside = {k: v["time_outside"] for k, v in case.limits.items() if k != "flow_max"}
    assert max(outside.values(), default=0.0) <= 0.05, outside


def test_a_model_with_its_own_drift_raises_no_slow_leak():
    """The robust plant of problems/nmpc_vs_paper.yaml (a gas with heat transfer, τ_th 1 s,
    C +10 %, 5 kPa gauges): its y − ∫q_cmd drifts by up to ~0.2 q_max with the motion, as a
    leak of 0.05 /s would. The drift test's allowance follows the run's own drift (2 × its
    decaying peak): nothing is flagged (3 × the RMS of its slopes over 2 s flagged leaks at
    4.3 and 5.3 s of the 10 s run)."""
    doc = {
        "name": "robust",
        "model": {"parameters": "lugo2019"},
        "plant": {
            "integrator": "cvodes",
            "tolerance": 1e-9,
            "gas_law": "thermal",
            "thermal_time_constant": 1.0,
            "scale": {"gas_constant": 1.1, "piston_mass": 0.8},
        },
        "sensors": {
            "encoder_resolution": 9.587e-5,
            "pressure_noise": 5000.0,
            "velocity": "difference",
            "seed": 7,
        },
        "scenario": {
            "duration": 6.0,
            "theta_ref": {
                "type": "sine",
                "offset": math.pi / 2,
                "amplitude": math.pi / 4,
                "frequency": 0.1,
            },
            "stiffness_ref": {"type": "sine", "offset": 50.0, "amplitude": 25.0, "frequency": 0.1},
            "tau_ext": {
                "type": "square",
                "baseline": 0.0,
                "amplitude": 0.5,
                "frequency": 0.1,
                "phase": 0.5,
            },
        },
        "controllers": [
            {
                "name": "nmpc",
                "type": "nmpc",
                "sample_time": 0.005,
                "nmpc": {"horizon": 20, "fault_diagnosis": True},
            }
        ],
    }
    path = Path(tempfile.mkdtemp(prefix="bmvsa_robust_")) / "robust.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    (sim,) = load_simulations(path)
    (ctrl,) = sim.controllers()
    case = run_controller(sim, ctrl)
    assert case.result.detections == []


def _drift_test(kind: str) -> tuple | None:
    """The slow drift test of line 11 on 40 samples of s = y − ∫q_cmd with 5 kPa-like noise
    (σ = 1.2e-7 m³ at Table I): a ramp of 0.2 q_max from sample 20 ("ramp"), or a step of
    the same final size at sample 20 ("step")."""
    from bmvsa_ocp.control.diagnosis import FaultDiagnosis
    from bmvsa_ocp.params import JointParameters

    dt, q_max, sigma = 0.005, 3e-5, 1.2e-7
    diag = FaultDiagnosis(JointParameters(), dt, q_max)
    diag._noise[0] = [sigma**2 * 1e3, 1e3]  # the noise measured: σ² after 1000 samples
    diag._model_drift[0] = 0.0  # an exact model
    rng = np.random.default_rng(3)
    drop = 0.2 * q_max * 20 * dt
    for k in range(40):
        after = max(k - 20, 0)
        level = -0.2 * q_max * after * dt if kind == "ramp" else -drop * (k >= 20)
        diag._drift_rows[0].append((k * dt, level + sigma * rng.standard_normal()))
    return diag._ramp(0)


def test_the_drift_test_finds_a_ramp_and_takes_no_step_for_one():
    """A bias is a step in the reading, a leak a ramp in the implied oil: of the same size
    (4 σ after 0.1 s) the ramp is found with its onset and slope, the step is not a ramp."""
    found = _drift_test("ramp")
    assert found is not None
    onset, slope = found
    assert onset == pytest.approx(0.1, abs=0.03)
    assert slope == pytest.approx(-0.2 * 3e-5, rel=0.4)
    assert _drift_test("step") is None


def test_a_leak_that_unloads_a_cable_fast_is_accommodated_in_time():
    """0.5 /s on accumulator 12 of the top design unloaded cable 1 within 40 ms of its onset,
    before the flow residual said anything (the declared hold then could not help). The
    drift test finds it in 25 ms; its drain (1.3 q_max) is accommodated, not held: the run
    goes to its end, no limit left, nothing else flagged."""
    sim, case = run_on_top({"type": "gas_leak", "accumulator": "12", "rate": 0.5}, duration=1.3)
    assert false_alarms(sim.faults, case.result.detections) == []
    (first,) = case.result.detections
    assert (first["type"], first["target"]) == ("gas_leak", "12")
    assert first["detected_at"] - 1.0 <= 0.04 + 1e-9
    assert "accommodated" in first["action"]
    assert first["estimate"] == pytest.approx(0.5, rel=0.1)
    assert case.result.table["t"][-1] == pytest.approx(1.3)
    outside = {k: v["time_outside"] for k, v in case.limits.items() if k != "flow_max"}
    assert max(outside.values(), default=0.0) == 0.0, outside


def test_a_leak_fast_enough_to_pass_for_a_bias_is_not_one():
    """2.5 /s on accumulator 21 of the top design: the first sample's fall (1.25 % of P,
    ~69 kPa) passes the bias test. A bias is a step: with its offset removed the next sample
    is quiet; this one falls on by as much, so the bias is revoked (before: a false bias of
    −69 kPa), and the leak is found in 20 ms: a drain of 6 q_max, the declared hold."""
    sim, case = run_on_top({"type": "gas_leak", "accumulator": "21", "rate": 2.5}, duration=1.3)
    assert false_alarms(sim.faults, case.result.detections) == []
    (first,) = case.result.detections
    assert (first["type"], first["target"]) == ("gas_leak", "21")
    assert first["detected_at"] - 1.0 <= 0.03 + 1e-9
    assert first["action"].startswith("safe hold")


@pytest.mark.skipif(not jit.compiler_available(), reason="needs gcc")
@pytest.mark.parametrize("name", ["gauge_bias", "valve_stuck"])
def test_a_diagnosing_nmpc_runs_compiled_until_its_model_changes(name):
    """The diagnosis screens each measurement once, before either path: the compiled step
    takes the screened measurement while no fault is accommodated in the model (a bias is
    removed from the reading), the Python path once one is (a stuck valve's fixed flow). The
    commands and detections are the Python step's (≤ 1e-8 of q_max)."""
    fault = [{**FAULTS[name], "time": FAULT_TIME}]
    runs = {}
    for compiled in (False, True):
        nmpc = {"fault_diagnosis": True, "compiled_step": compiled}
        runs[compiled] = _paper_type_run(name, fault, 0.6, True, nmpc, with_ctrl=True)
    (_, python, _), (_, fast, ctrl) = runs[False], runs[True]
    for ours, theirs in zip(fast.result.detections, python.result.detections, strict=True):
        assert {**ours, "estimate": 0} == {**theirs, "estimate": 0}
        assert ours["estimate"] == pytest.approx(theirs["estimate"], rel=1e-8)
    for column in ("q11_cmd", "q12_cmd", "q21_cmd", "q22_cmd"):
        gap = np.abs(fast.result.table[column] - python.result.table[column])
        assert np.nanmax(gap) <= 1e-8 * 3.34e-5
    samples = len(fast.result.table["t"])
    if name == "gauge_bias":  # screened, nothing in the model: every steady sample compiled
        assert ctrl.compiled_steps == samples - 1
    else:  # compiled until the valve is fixed in the model, 0.3 s and its detection on
        found = fast.result.detections[0]["detected_at"]
        assert FAULT_TIME / 0.005 <= ctrl.compiled_steps <= found / 0.005


@pytest.mark.parametrize(
    ("fault", "kind", "target"),
    [
        # 60 kPa at ~3.4 MPa: its one-sample jump (−40 kPa with the noise) is within the
        # one-sample test's threshold; the step of y − ∫q_cmd is found when the CUSUM fires
        ({"type": "gauge_bias", "gauge": "P21", "bias": -6e4}, "gauge_bias", "P21"),
        # its apparent flow beyond 1.05 q_max through the noise: an inflow, never a leak
        ({"type": "valve_stuck", "valve": "q11", "flow": 3.33e-5}, "valve_stuck", "q11"),
    ],
)
def test_noisy_faults_near_a_threshold_are_found_as_what_they_are(fault, kind, target):
    """5 kPa gauges at Table I: a bias below the one-sample test's threshold (before: a stuck
    valve) and a valve stuck fully open (before: a leak)."""
    sim, case = _paper_type_run(
        kind, [{**fault, "time": FAULT_TIME}], 0.6, True, {"fault_diagnosis": True}
    )
    (record,) = case.result.faults
    assert record["detected_at"] - record["active_from"] <= 0.1 + 1e-9
    assert false_alarms(sim.faults, case.result.detections) == []
    first = case.result.detections[0]
    assert (first["type"], first["target"]) == (kind, target)


def test_a_valve_stuck_from_the_first_sample_is_not_taken_for_a_leak_later():
    """5 kPa gauges: q11 stuck closed from t = 0 is found on a short history, its first flow
    estimate off; when the fixed flow fails to explain the line it is re-tested and fixed
    anew (before: declared a leak at 0.13 s)."""
    fault = {"type": "valve_stuck", "valve": "q11", "flow": 0.0, "time": 0.0}
    sim, case = _paper_type_run("from_start", [fault], 0.9, True, {"fault_diagnosis": True})
    (record,) = case.result.faults
    assert record["detected_at"] <= 0.1 + 1e-9
    assert false_alarms(sim.faults, case.result.detections) == []
