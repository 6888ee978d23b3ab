"""Faults injected into closed-loop simulations (issue 14, item 1; `sim/faults.py`): each
fault does what it says in the log, a faulty log still re-simulates interval by interval, and
bad fault entries are refused with the field's path and exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.control.passive import PassiveController
from bmvsa_ocp.models.joint import joint_model
from bmvsa_ocp.models.leak import gas_factor
from bmvsa_ocp.params import Limits
from bmvsa_ocp.sim.closed_loop import PlantSettings, simulate
from bmvsa_ocp.sim.faults import GasLeakFault, gas_leaks
from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulations
from bmvsa_ocp.verify import Tolerances, resimulation_errors, resimulation_ok

PASSIVE = {"name": "passive", "type": "passive"}
PAPER = {"name": "paper", "type": "paper", "preload_force": 10.0}
ORIFICE = {"type": "orifice", "supply_pressure": 8.0e6, "rated_flow": 3.3e-5}


def _file(tmp_path: Path, faults: list, controller=PASSIVE, duration=0.3, **sections) -> Path:
    """A short simulation file at rest on 60 N m/rad with 10 N of co-contraction, a gentle
    angle sine (so that a controller commands flows), and these faults."""
    doc = {
        "name": "faults",
        "model": {"parameters": "lugo2019"},
        "scenario": {
            "duration": duration,
            "theta_ref": {"type": "sine", "offset": 1.5708, "amplitude": 0.05, "frequency": 2},
            "stiffness_ref": 60.0,
            "initial": {"preload_force": 10.0},
            "faults": faults,
        },
        "controllers": [controller],
        **sections,
    }
    path = tmp_path / "faults.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def _run(tmp_path: Path, faults: list, controller=PASSIVE, **sections):
    (sim,) = load_simulations(_file(tmp_path, faults, controller, **sections))
    (ctrl,) = sim.controllers()
    return sim, run_controller(sim, ctrl)


def _from(t, time):
    """The samples at or after `time`."""
    return t >= time - 1e-9


# ----------------------------------------------------------------- valve_stuck
def test_a_stuck_valve_delivers_its_flow_whatever_is_commanded_and_the_log_verifies(tmp_path):
    """Stuck at 0.1005 s (between samples): from the next sample, 0.101 s, the applied q11 is
    the stuck flow while the paper's controller (without its fault screen, which would
    detect it: tests/test_fault_screen.py) commands something else; the log re-simulates
    interval by interval."""
    flow = 1e-6
    fault = {"type": "valve_stuck", "valve": "q11", "time": 0.1005, "flow": flow}
    _, case = _run(tmp_path, [fault], {**PAPER, "fault_diagnosis": False})
    tab = case.result.table
    after = _from(tab["t"], 0.101)
    assert np.all(tab["q11"][after] == flow)
    assert np.abs(tab["q11_cmd"][after] - flow).max() > 1e-6  # the command differs
    assert np.allclose(tab["q11"][~after], tab["q11_cmd"][~after], rtol=0, atol=1e-15)
    assert case.verified, case.resim_errors
    (record,) = case.result.faults
    assert record["active_from"] == pytest.approx(0.101)
    assert record["detected_at"] is None and record["action"] is None


def test_a_stuck_orifice_valve_holds_the_spool_opening_that_passed_its_flow(tmp_path):
    """On orifice valves the input is a spool command: q12 sticks at the opening that passes
    3e-6 m³/s at the moment of sticking (then its flow follows the orifice law), q21 stuck
    closed passes nothing; the controller's valve driver commands otherwise."""
    faults = [
        {"type": "valve_stuck", "valve": "q12", "time": 0.1, "flow": 3e-6},
        {"type": "valve_stuck", "valve": "q21", "time": 0.1, "flow": 0.0},
    ]
    _, case = _run(tmp_path, faults, PAPER, plant={"valve": ORIFICE})
    tab = case.result.table
    after = _from(tab["t"], 0.1)
    held = case.result.faults[0]["held_spool_command"]
    assert 0 < held < 1
    assert np.all(tab["spool_cmd12"][after] == held)
    k = int(np.argmax(after))
    assert tab["q12"][k] == pytest.approx(3e-6, rel=1e-3)  # the flow at the moment of sticking
    assert np.all(tab["spool_cmd21"][after] == 0.0) and np.all(tab["q21"][after] == 0.0)
    assert np.abs(tab["q21_cmd"][after]).max() > 1e-6
    assert case.verified, case.resim_errors


# ----------------------------------------------------------------- gauges
class RecordingPassive(PassiveController):
    """The passive joint, keeping every measurement it is given."""

    def __init__(self, sample_time: float = 1e-3, name: str = "passive") -> None:
        super().__init__(sample_time, name)
        self.seen = []

    def step(self, measurement):
        """No flow; the measurement kept."""
        self.seen.append(measurement)
        return super().step(measurement)


def test_a_dropped_out_gauge_reads_nan_inside_its_window_only(tmp_path):
    fault = {"type": "gauge_dropout", "gauge": "P12", "time": 0.1, "duration": 0.05}
    (sim,) = load_simulations(_file(tmp_path, [fault]))
    ctrl = RecordingPassive()
    case = run_controller(sim, ctrl)
    t = np.array([m.t for m in ctrl.seen])
    P = np.array([m.pressures for m in ctrl.seen])
    window = _from(t, 0.1) & ~_from(t, 0.15)
    assert window.sum() == 50
    assert np.all(np.isnan(P[window, 1])) and np.all(np.isfinite(P[~window, 1]))
    assert np.all(np.isfinite(P[:, [0, 2, 3]]))
    logged = case.result.table["P12_measured"]
    assert np.array_equal(np.isnan(logged), window)


def test_a_controller_fed_nan_closes_its_valves_instead_of_crashing(tmp_path):
    """The paper's controller without its fault screen turns the NaN into NaN commands: the
    run goes on with those valves closed (the log keeps the NaN command) and verifies."""
    fault = {"type": "gauge_dropout", "gauge": "P11", "time": 0.1, "duration": 0.02}
    _, case = _run(tmp_path, [fault], {**PAPER, "fault_diagnosis": False})
    tab = case.result.table
    nan = np.isnan(tab["q11_cmd"])
    assert nan.any() and np.all(tab["q11"][nan] == 0.0)
    assert np.all(_from(tab["t"][nan], 0.1) & ~_from(tab["t"][nan], 0.12))
    assert float(tab["t"][-1]) == pytest.approx(0.3) and case.verified


def test_a_biased_gauge_reads_its_bias_too_much_from_its_time_on(tmp_path):
    bias = 2.0e5
    fault = {"type": "gauge_bias", "gauge": "P21", "time": 0.12, "bias": bias}
    _, case = _run(tmp_path, [fault])
    tab = case.result.table
    after = _from(tab["t"], 0.12)
    error = tab["P21_measured"] - tab["P21"]
    assert error[after] == pytest.approx(bias, abs=1e-6)
    assert np.all(error[~after] == 0.0)
    for gauge in ("P11", "P12", "P22"):
        assert np.array_equal(tab[f"{gauge}_measured"], tab[gauge])


# ----------------------------------------------------------------- gas_leak
def test_a_leaking_accumulator_loses_gas_as_the_closed_form_and_its_log_verifies(tmp_path):
    """Valves closed: the leaking chamber's P v follows C exp(−rate (t − time)) from the
    onset (0.1005 s, between samples: a leak is physics, exact in time), the other three
    keep P v = C; the plant's equations changed (the joint moves), and the log, re-simulated
    interval by interval with the same leak, verifies."""
    rate, onset = 0.05, 0.1005
    fault = {"type": "gas_leak", "accumulator": 22, "time": onset, "rate": rate}
    sim, case = _run(tmp_path, [fault])
    tab, C = case.result.table, sim.plant.params.gas_constant
    t = tab["t"]
    expected = C * np.exp(-rate * np.maximum(t - onset, 0.0))
    assert tab["P22"] * tab["v22"] == pytest.approx(expected, rel=1e-12)
    assert tab["P22"] == pytest.approx(expected / tab["v22"], rel=1e-12)
    assert tab["C22"] == pytest.approx(expected, rel=1e-12)
    assert expected[-1] < C * (1 - 0.009)
    for chamber in ("11", "12", "21"):
        assert tab[f"P{chamber}"] * tab[f"v{chamber}"] == pytest.approx(C, rel=1e-12)
    assert tab["fault_clock"] == pytest.approx(t, abs=1e-12)  # the clock is the time
    assert np.ptp(tab["theta"][t > onset]) > 1e-4  # the plant felt it
    assert np.ptp(tab["theta"][t <= onset]) < 1e-12
    assert case.verified, case.resim_errors
    assert gas_factor(sim.plant.gas_leaks, "22", t) == pytest.approx(expected / C, rel=1e-15)
    # not a post-hoc edit of the log: re-simulated without the leak, the log disagrees
    tight = Tolerances().per_interval()
    p = sim.plant.params
    without = resimulation_errors(joint_model(sim.plant.components), tab, p, sim.tau_ext, True)
    assert not resimulation_ok(without, p, tight)


def test_the_gas_leaks_of_the_faults_must_be_the_plants():
    """A leak is plant physics: `simulate` refuses faults whose leaks the plant lacks."""
    leak = GasLeakFault(type="gas_leak", accumulator="11", time=0.0, rate=1.0)
    assert gas_leaks([leak])[0].accumulator == "11"
    with pytest.raises(ValueError, match=r"PlantSettings\.gas_leaks"):
        simulate(
            PassiveController(), PlantSettings(), np.zeros(6), 0.01, lambda t: 0 * t,
            lambda t: np.zeros((2, np.size(t))), Limits(), faults=(leak,),
        )  # fmt: skip


# ----------------------------------------------------------------- encoder_glitch
def test_a_glitched_encoder_reads_its_offset_from_its_time_on(tmp_path):
    """Measured − true θ is the offset from the glitch on (0 before); a differenced rate sees
    the jump once."""
    offset = 0.01
    fault = {"type": "encoder_glitch", "time": 0.2, "offset": offset}
    _, case = _run(tmp_path, [fault], sensors={"velocity": "difference"})
    tab = case.result.table
    after = _from(tab["t"], 0.2)
    error = tab["theta_measured"] - tab["theta"]
    assert error[after] == pytest.approx(offset, abs=1e-12)
    assert np.all(error[~after] == 0.0)
    k = int(np.argmax(after))
    assert tab["omega_measured"][k] == pytest.approx(offset / 1e-3, rel=1e-2)


# ----------------------------------------------------------------- metadata
def test_simulate_writes_every_fault_into_the_metadata(tmp_path):
    faults = [
        {"type": "valve_stuck", "valve": "q22", "time": 0.05, "flow": 0.0},
        {"type": "gauge_dropout", "gauge": "P11", "time": 0.05, "duration": 0.05},
        {"type": "gauge_bias", "gauge": "P12", "time": 0.1, "bias": -1.0e5},
        {"type": "gas_leak", "accumulator": "11", "time": 0.1, "rate": 0.01},
        {"type": "encoder_glitch", "time": 0.2, "offset": 0.001},
    ]
    path, out = _file(tmp_path, faults, duration=0.2), tmp_path / "out"
    assert cli.main(["simulate", str(path), "--out", str(out), "--no-plots"]) == cli.EXIT_OK
    meta = json.loads((out / "passive" / "metadata.json").read_text(encoding="utf-8"))
    assert [r["spec"]["type"] for r in meta["faults"]] == [f["type"] for f in faults]
    assert [r["time"] for r in meta["faults"]] == [f["time"] for f in faults]
    assert all(r["detected_at"] is None and r["action"] is None for r in meta["faults"])
    assert all(r["injected"] for r in meta["faults"])
    assert meta["resimulation"]["verified"] and meta["valid"]


# ----------------------------------------------------------------- bad specs
STUCK = {"type": "valve_stuck", "valve": "q11", "time": 0.1, "flow": 0.0}
BAD = [
    ({**STUCK, "type": "valve_jammed"}, "faults[0].type", "unknown type 'valve_jammed'"),
    ({k: v for k, v in STUCK.items() if k != "type"}, "faults[0].type", "'valve_stuck'"),
    ({**STUCK, "valve": "q13"}, "faults[0].valve", "'q11', 'q12', 'q21' or 'q22'"),
    ({**STUCK, "time": -0.1}, "faults[0].time", "greater than or equal to 0"),
    ({**STUCK, "time": 0.5}, "faults[0].time", "within scenario.duration = 0.3 s"),
    ({**STUCK, "flow": 1.0}, "faults[0].flow", "the valve's largest flow"),
    ({**STUCK, "stuck": True}, "faults[0].stuck", "unknown key"),
    (
        {"type": "gauge_dropout", "gauge": "P31", "time": 0.1, "duration": 0.1},
        "faults[0].gauge",
        "'P11', 'P12', 'P21' or 'P22'",
    ),
    (
        {"type": "gauge_dropout", "gauge": "P11", "time": 0.1, "duration": -1.0},
        "faults[0].duration",
        "greater than 0",
    ),
    (
        {"type": "gauge_dropout", "gauge": "P11", "time": 0.2, "duration": 0.2},
        "faults[0].duration",
        "after scenario.duration",
    ),
    ({"type": "gauge_bias", "gauge": "P11", "time": 0.1}, "faults[0].bias", "required"),
    (
        {"type": "gas_leak", "accumulator": 13, "time": 0.1, "rate": 1.0},
        "faults[0].accumulator",
        "'11', '12', '21' or '22'",
    ),
    (
        {"type": "gas_leak", "accumulator": "11", "time": 0.1, "rate": 0.0},
        "faults[0].rate",
        "greater than 0",
    ),
    ({"type": "encoder_glitch", "time": 0.4, "offset": 0.1}, "faults[0].time", "within"),
]


@pytest.mark.parametrize(("fault", "where", "expected"), BAD, ids=lambda v: str(v)[:30])
def test_a_bad_fault_is_refused_with_its_field_path(tmp_path, capsys, fault, where, expected):
    path = _file(tmp_path, [fault])
    assert cli.main(["validate", str(path)]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert f"{path}: scenario.{where}: " in err and expected in err, err


def test_a_valve_sticks_once_and_a_case_says_which_case(tmp_path, capsys):
    path = _file(tmp_path, [STUCK, {**STUCK, "time": 0.2}])
    assert cli.main(["simulate", str(path), "--no-plots"]) == cli.EXIT_BAD_INPUT
    assert "scenario.faults[1].valve: valve q11 already sticks" in capsys.readouterr().err
    path = _file(tmp_path, [STUCK], cases=[{"name": "short", "set": {"scenario.duration": 0.05}}])
    assert cli.main(["validate", str(path)]) == cli.EXIT_BAD_INPUT
    assert "case 'short': scenario.faults[0].time: expected a time within" in (
        capsys.readouterr().err
    )
