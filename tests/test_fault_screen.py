"""Fault diagnosis under the paper-type controllers (issue 14, item 2; `control.screening`).

The exact law with 5 N of co-contraction, sampled at 1 ms, on the paper-type task of
tests/paper_task.py (Table I, θ ± π/4 and K 50 ± 25 N m/rad at 0.5 Hz, a 0.5 N m square
moment at 1 Hz), one fault at 0.3 s. The screen runs the NMPC's tests on the law's
sensors and commands: each fault is found within 0.1 s as what it is, nothing else is flagged,
and without a fault the screen changes nothing.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import yaml

from bmvsa_ocp.sim.faults import false_alarms
from bmvsa_ocp.sim.scenario import load_simulations
from bmvsa_ocp.spec import SpecError
from paper_task import paper_task, run_task

FAULT_TIME = 0.3
FAULTS = {
    "valve_stuck": ({"type": "valve_stuck", "valve": "q12", "flow": -1.0e-5}, "q12"),
    "gauge_dropout": ({"type": "gauge_dropout", "gauge": "P21", "duration": 0.2}, "P21"),
    "gauge_bias": ({"type": "gauge_bias", "gauge": "P11", "bias": 2.0e5}, "P11"),
    "gas_leak": ({"type": "gas_leak", "accumulator": "22", "rate": 0.5}, "22"),
    "encoder_glitch": ({"type": "encoder_glitch", "offset": 0.02}, "encoder"),
}


def _document(faults: list, duration: float, diagnosis: bool | None, noisy: bool) -> dict:
    controller = {"name": "exact", "type": "exact", "sample_time": 0.001, "preload_force": 5.0}
    if diagnosis is not None:
        controller["fault_diagnosis"] = diagnosis
    return paper_task("screen", faults, duration, controller, noisy)


@cache
def run(name: str | None, diagnosis: bool | None = None, noisy: bool = False, duration=0.6):
    """One closed loop of the exact law with fault `name` (None: none) at 0.3 s."""
    faults = [] if name is None else [{**FAULTS[name][0], "time": FAULT_TIME}]
    sim, case, _ = run_task(_document(faults, duration, diagnosis, noisy))
    return sim, case


def test_without_a_fault_the_screen_changes_nothing():
    """The screen on (asked for) and off: the same commands, bit for bit, and no detection."""
    _, screened = run(None, diagnosis=True)
    _, plain = run(None, diagnosis=False)
    assert screened.result.detections == []
    for name in ("q11_cmd", "q12_cmd", "q21_cmd", "q22_cmd", "theta"):
        np.testing.assert_array_equal(screened.result.table[name], plain.result.table[name])


def test_noisy_sensors_raise_no_false_alarm_under_the_law():
    """5 kPa gauges and a rate differenced from a 16-bit encoder, 2 s at 1 kHz."""
    _, case = run(None, diagnosis=True, noisy=True, duration=2.0)
    assert case.result.detections == []


def test_the_screen_is_on_where_faults_are_injected():
    sim, case = run("gauge_dropout")
    assert case.result.detections, "a file with faults and no fault_diagnosis key screens"
    assert sim.controllers()[0].screen is not None
    sim, _ = run(None)
    assert sim.controllers()[0].screen is None


@pytest.mark.parametrize("name", list(FAULTS))
def test_each_fault_is_found_as_what_it_is_within_a_tenth_of_a_second(name):
    sim, case = run(name)
    (record,) = case.result.faults
    assert record["detected_at"] is not None, case.result.detections
    assert record["detected_at"] - record["active_from"] <= 0.1 + 1e-9
    assert false_alarms(sim.faults, case.result.detections) == []
    first = case.result.detections[0]
    assert (first["type"], first["target"]) == (name, FAULTS[name][1])
    assert case.result.table["t"][-1] == pytest.approx(0.6)


def test_a_dead_gauge_is_replaced_and_the_law_keeps_tracking():
    """Without the screen the law's flows are not numbers while P21 is out (its valves closed
    by the plant); with it they are, from P21's model estimate, and θ tracks as without the
    fault."""
    _, plain = run("gauge_dropout", diagnosis=False)
    _, screened = run("gauge_dropout")
    _, healthy = run(None)
    out = (plain.result.table["t"] >= FAULT_TIME) & (plain.result.table["t"] < FAULT_TIME + 0.2)
    assert np.isnan(plain.result.table["q21_cmd"][out]).all()
    for name in ("q11_cmd", "q12_cmd", "q21_cmd", "q22_cmd"):
        assert np.isfinite(screened.result.table[name][:-1]).all()
    rms = screened.metrics["theta_rms_error"]
    assert rms <= 1.05 * healthy.metrics["theta_rms_error"]
    assert rms < plain.metrics["theta_rms_error"]


def test_a_stuck_valve_is_reported_not_re_planned():
    _, case = run("valve_stuck")
    first = case.result.detections[0]
    assert "reported" in first["action"] and "not re-planned" in first["action"]
    assert first["estimate"] == pytest.approx(-1.0e-5, rel=0.1)


def test_fault_diagnosis_is_the_paper_type_controllers_key(tmp_path):
    doc = _document([], 0.1, None, False)
    doc["controllers"] = [
        {"name": "nmpc", "type": "nmpc", "sample_time": 0.005, "fault_diagnosis": True}
    ]
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    with pytest.raises(SpecError, match=r"controllers.*fault_diagnosis.*nmpc\.fault_diagnosis"):
        load_simulations(path)
