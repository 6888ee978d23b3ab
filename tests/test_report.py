"""The closed-loop report says only what its numbers show (sim/report.py, sim/metrics.py).

Short real runs of the paper's controllers (1–1.5 s) and fake NMPC cases (an existing case's log
under another name: building an NMPC solver takes longer than this whole module).
"""

from __future__ import annotations

import copy
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp.signals import make_signal
from bmvsa_ocp.sim.metrics import step_like
from bmvsa_ocp.sim.report import (
    PAPER_SIGNALS,
    is_paper_scenario,
    report_text,
    virtual_spring_prediction,
    write_report,
)
from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulations

ROOT = Path(__file__).resolve().parents[1]
PAPER_FILE = ROOT / "problems" / "paper_lugo2019.yaml"
PAPER_QUOTES = (
    "reproduction",
    "Paper:",
    "the paper",
    "minimum settling time",
    "always obtained",
    "never zero due to pre-tensioning",
    "Tracked but not reached",
    "Fig. 7",
    "Disagreements",
)
RAMP = {"type": "ramp", "start_time": 0.2, "end_time": 1.2, "start": 0.0, "end": 0.5}


def _simulation(tmp_path: Path, name: str, scenario: dict, controllers: list[dict]):
    doc = yaml.safe_load(PAPER_FILE.read_text())
    doc["name"] = name
    doc["scenario"].update(scenario)
    doc["controllers"] = controllers
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_simulations(path)[0]


def _fake(case, name: str, kind: str, **changes):
    """`case`'s log under another controller's name (limits and metrics copied, then changed)."""
    fields = {"name": name, "controller_type": kind, "limits": copy.deepcopy(case.limits)}
    fields["metrics"] = copy.deepcopy(case.metrics)
    return dataclasses.replace(case, **{**fields, **changes})


@pytest.fixture(scope="module")
def ramp(tmp_path_factory):
    """A non-paper scenario (references at 0.25 Hz, a ramp moment), 1.5 s: `paper` and `exact`
    run; `paper_stiff` (K_E doubled) and `nmpc` are fakes with their own specs in the file."""
    sim = _simulation(
        tmp_path_factory.mktemp("ramp"),
        "ramp_case",
        {
            "duration": 1.5,
            "theta_ref": {"type": "sine", "offset": 1.5707963, "amplitude": 0.3, "frequency": 0.25},
            "stiffness_ref": {"type": "sine", "offset": 60.0, "amplitude": 10.0, "frequency": 0.25},
            "tau_ext": RAMP,
        },
        [
            {"name": "paper", "type": "paper"},
            {"name": "exact", "type": "exact"},
            {"name": "paper_stiff", "type": "paper", "gains": {"spring_gain": 5000.0}},
            {"name": "nmpc", "type": "nmpc"},
        ],
    )
    real = [run_controller(sim, sim.controller(spec)) for spec in sim.spec.controllers[:2]]
    cases = [*real, _fake(real[0], "paper_stiff", "paper"), _fake(real[1], "nmpc", "nmpc")]
    return sim, cases


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """The paper's scenario, shortened to 1 s (still the paper's: duration is not compared)."""
    sim = _simulation(
        tmp_path_factory.mktemp("paper"),
        "paper_short",
        {"duration": 1.0},
        [{"name": "paper", "type": "paper"}, {"name": "exact", "type": "exact"}],
    )
    return sim, [run_controller(sim, sim.controller(spec)) for spec in sim.spec.controllers]


def _row(text: str, label: str) -> list[str] | None:
    """The cells of the numbers-table row starting with `label` (None if there is none)."""
    for line in text.splitlines():
        if line.startswith(f"| {label}"):
            return [cell.strip() for cell in line.strip("|").split("|")][1:]
    return None


def _bullet(text: str, marker: str) -> str:
    lines = [line for line in text.splitlines() if line.startswith("- ") and marker in line]
    assert len(lines) == 1, (marker, lines)
    return lines[0]


def _named(sentence: str) -> set[str]:
    return set(re.findall(r"`([A-Za-z0-9_.=+-]+)`", sentence))


def test_paper_scenario_is_recognised():
    """PAPER_SIGNALS are problems/paper_lugo2019.yaml's; the `paper` case of nmpc_vs_paper is
    the paper's scenario, `stress` (0.25 Hz, stiffer) and `robust` (plant mismatch) are not."""
    sim = load_simulations(PAPER_FILE)[0]
    for key, signal in PAPER_SIGNALS.items():
        assert getattr(sim.spec.scenario, key).model_dump() == signal.model_dump()
    assert is_paper_scenario(sim)
    cases = {s.name: s for s in load_simulations(ROOT / "problems" / "nmpc_vs_paper.yaml")}
    assert {name: is_paper_scenario(s) for name, s in cases.items()} == {
        "paper": True,
        "stress": False,
        "robust": False,
    }


def test_step_like_moments():
    t = np.arange(2001) * 1e-3
    assert step_like(make_signal(PAPER_SIGNALS["tau_ext"].model_dump()), t)
    assert step_like(make_signal({"type": "step", "time": 0.5, "after": 0.5}), t)
    jump = {"type": "table", "times": [0, 1, 1.001, 2], "values": [0, 0, 0.5, 0.5]}
    assert step_like(make_signal(jump), t)
    slope = {"type": "table", "times": [0, 1, 1.5, 2], "values": [0, 0, 0.5, 0.5]}
    assert not step_like(make_signal(slope), t)
    assert not step_like(make_signal(RAMP), t)
    assert not step_like(make_signal({"type": "sine", "amplitude": 0.5, "frequency": 1.0}), t)
    assert not step_like(make_signal(0.5), t)


def test_ramp_moment_has_no_settling(ramp, tmp_path):
    sim, cases = ramp
    assert all(c.metrics["settling_times"] is None for c in cases)
    write_report(sim, cases, tmp_path)
    text = (tmp_path / "README.md").read_text()
    assert "not settled" not in text
    assert "settling" not in text.lower()


def test_non_paper_report_is_neutral(ramp):
    sim, cases = ramp
    assert not is_paper_scenario(sim)
    text = report_text(sim, cases)
    assert text.splitlines()[0] == "# ramp_case: closed-loop report"
    for quote in PAPER_QUOTES:
        assert quote not in text, quote
    assert "## Figures" in text and "## Limit monitor" in text


def test_paper_report_compares_with_the_paper(paper):
    sim, cases = paper
    assert is_paper_scenario(sim)
    text = report_text(sim, cases)
    assert "reproduction of the paper's Section IV" in text.splitlines()[0]
    assert '"with a minimum settling time"' in text and "Paper:" in text
    # no moment step within the first second: no settling numbers, but no "not settled" either
    assert _row(text, "torque settling") is None and "not settled" not in text


def test_printed_frequencies_are_the_scenarios(ramp, paper):
    text = report_text(*ramp)
    assert "0.25 Hz" in text and "0.1 Hz" not in text
    assert "stiffness reference's 0.25 Hz" in text
    text = report_text(*paper)
    assert "0.1 Hz" in text and "0.25 Hz" not in text


@pytest.mark.parametrize("violators", [{"paper"}, {"exact", "nmpc"}, set()])
def test_q_max_sentence_names_exactly_the_violators(ramp, violators):
    sim, cases = ramp
    cases = [_fake(c, c.name, c.controller_type) for c in cases]
    for c in cases:
        rec = c.limits["flow_max"]
        rec.update(
            {"time_outside": 0.25, "first_time": 0.1}
            if c.name in violators
            else {"time_outside": 0.0, "first_time": None}
        )
    sentence = _bullet(report_text(sim, cases), "**Valve limit")
    if not violators:
        assert "No controller commands beyond q_max" in sentence
        return
    over, _, within = sentence.partition("Within q_max throughout")
    assert _named(over) == violators
    assert _named(within) == {c.name for c in cases} - violators
    assert _row(report_text(sim, cases), "time commanding beyond q_max") is not None


def test_cable_sentence_follows_the_limit_monitor(ramp):
    sim, cases = ramp
    cases = [_fake(c, c.name, c.controller_type) for c in cases]
    for c in cases:
        below = c.name == "exact"  # a consistent monitor record: time and first row
        c.limits["tension_min"].update(
            time_outside=0.1 if below else 0.0, first_time=0.2 if below else None
        )
    sentence = _bullet(report_text(sim, cases), "Cable tension")
    below, _, above = sentence.partition("At or above T_min throughout")
    assert _named(below.partition("Below T_min")[2]) == {"exact"}
    assert _named(above) == {"paper", "paper_stiff", "nmpc"}


def test_virtual_spring_prediction_per_controller(ramp):
    """Only paper-type controllers with the `position` objective, each with its own K_E; none
    for the NMPC (no virtual spring) or the `exact` variant (equilibrium objective)."""
    sim, cases = ramp
    by_name = {c.name: c for c in cases}
    r = sim.plant.params.pulley_radius
    tau = sim.spec.scenario.tau_ext(by_name["paper"].result.table["t"])
    expected = np.mean(tau[np.abs(tau) > 1e-12]) / (2 * 2500.0 * r**2)
    assert virtual_spring_prediction(sim, by_name["paper"]) == pytest.approx(expected)
    assert virtual_spring_prediction(sim, by_name["paper_stiff"]) == pytest.approx(expected / 2)
    assert virtual_spring_prediction(sim, by_name["nmpc"]) is None
    assert virtual_spring_prediction(sim, by_name["exact"]) is None
    text = report_text(sim, cases)
    cells = dict(zip([c.name for c in cases], _row(text, "virtual-spring prediction"), strict=True))
    assert cells["nmpc"] == "—" and cells["exact"] == "—"
    assert float(cells["paper"]) == pytest.approx(expected, rel=1e-2)
    offsets = _bullet(text, "Angle offset under the moment")
    nmpc_part = offsets.partition("`nmpc`")[2].split(";")[0]
    assert "virtual spring" not in nmpc_part


def test_felt_stiffness_only_where_present_and_finite(ramp):
    sim, cases = ramp
    cases = [_fake(c, c.name, c.controller_type) for c in cases]
    values = {"paper": 20.0, "exact": None, "paper_stiff": float("inf")}
    for c in cases:
        for key in ("K_apparent", "K_apparent_ratio", "K_joint_mean", "K_d_mean"):
            c.metrics.pop(key, None)
        if c.name in values:
            c.metrics.update({"K_apparent": values[c.name], "K_d_mean": 60.0})
    text = report_text(sim, cases)
    sentence = _bullet(text, "Felt stiffness")
    assert _named(sentence) == {"paper"} and "0.333 × K_joint,d" in sentence
    assert _row(text, "felt stiffness K_apparent") is not None
    assert _row(text, "K_apparent / K_joint,d") is None  # no case has the ratio
    for c in cases:
        c.metrics["K_apparent"] = None
    text = report_text(sim, cases)
    assert "Felt stiffness" not in text and _row(text, "felt stiffness K_apparent") is None
