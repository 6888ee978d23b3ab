"""Phased problems (`kind: phases`, issue 13 item 3): one horizon, phases in sequence.

* one phase with a release is the hammer (`max_velocity`) written another way: the same
  release speed from the same NLP shape;
* a phase cut in two with nothing asked at the cut is the same problem: the same optimum;
* what a phase asks holds: its end conditions, closed valves where its flow limit is 0, its
  free duration within bounds, the state continuous across; the table re-simulates;
* bad phase input is a clear error naming the field.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from bmvsa_ocp import spec
from bmvsa_ocp.ocp.kinds import MaxVelocity
from bmvsa_ocp.ocp.problems import JointOcp, TranscriptionSettings
from bmvsa_ocp.params import JointParameters
from bmvsa_ocp.runner import run_batch
from bmvsa_ocp.spec import SpecError

HALF_PI = math.pi / 2
HEAD = {"overrides": {"link_inertia": 0.02}}


def _run(tmp_path, problem: dict, name: str = "phased"):
    doc = {"name": name, "model": HEAD, "problem": problem, "output": {"plots": False}}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    report = run_batch(spec.load(path), tmp_path / name, plots=False)
    meta = json.loads((tmp_path / name / "case" / "metadata.json").read_text())
    return report.results[0], meta


def test_one_phase_with_a_release_is_the_hammer(tmp_path):
    """max_velocity from a free equilibrium start ≡ one phase with `release` and a free
    initial equilibrium: the same release speed and objective."""
    hammer = JointOcp(
        MaxVelocity(
            kind="max_velocity", theta_start=HALF_PI - 0.3, theta_release=HALF_PI, duration=0.3
        ),
        JointParameters(link_inertia=0.02),
        transcription=TranscriptionSettings(intervals=60),
    )
    sol, _ = hammer.solve(hammer.build())
    assert sol.success
    phased, meta = _run(
        tmp_path,
        {
            "kind": "phases",
            "initial": {"free": True, "theta": HALF_PI - 0.3},
            "phases": [
                {
                    "name": "throw",
                    "duration": 0.3,
                    "intervals": 60,
                    "end": {"theta": HALF_PI},
                    "release": "positive",
                    "weights": {"flow": 1e-6},
                }
            ],
        },
    )
    assert phased.status == "optimal", phased.reason
    assert phased.metrics["release_speed"] == pytest.approx(sol.states[1, -1], rel=1e-6)
    assert phased.solution.objective == pytest.approx(sol.objective, rel=1e-6)
    assert meta["phases"][0]["theta_end"] == pytest.approx(HALF_PI, abs=1e-9)


def test_a_cut_with_nothing_asked_changes_nothing(tmp_path):
    """The same tracking task as one phase of 0.4 s and as two of 0.2 s (the same grid)."""
    track = {
        "theta_ref": {"type": "sine", "offset": HALF_PI, "amplitude": 0.2, "frequency": 1.25},
        "weights": {"theta": 100.0, "flow": 1e-3},
    }
    # the second phase continues the sine on its own clock: a quarter period on
    second = dict(track, theta_ref=dict(track["theta_ref"], phase=HALF_PI))
    common = {"kind": "phases", "initial": {"theta": HALF_PI, "stiffness": 60.0}}
    one, _ = _run(
        tmp_path,
        {**common, "phases": [{"name": "all", "duration": 0.4, "intervals": 40, **track}]},
        "one",
    )
    two, meta = _run(
        tmp_path,
        {
            **common,
            "phases": [
                {"name": "first", "duration": 0.2, "intervals": 20, **track},
                {"name": "second", "duration": 0.2, "intervals": 20, **second},
            ],
        },
        "two",
    )
    assert one.valid and two.valid
    assert two.solution.objective == pytest.approx(one.solution.objective, rel=1e-6)
    np.testing.assert_allclose(two.solution.states, one.solution.states, atol=1e-6)
    assert [p["end"] for p in meta["phases"]] == pytest.approx([0.2, 0.4])


def test_what_each_phase_asks_holds(tmp_path):
    """Stiffen at rest → swing (free duration) → coast with the valves closed to θ_release:
    end conditions, closed valves, duration bounds, continuity, re-simulation."""
    res, meta = _run(
        tmp_path,
        {
            "kind": "phases",
            "initial": {"theta": HALF_PI - 0.3, "stiffness": 40.0},
            "phases": [
                {
                    "name": "stiffen",
                    "duration": 1.0,
                    "intervals": 100,
                    "end": {"at_rest": True, "theta": HALF_PI - 0.3, "stiffness": 60.0},
                },
                {
                    "name": "swing",
                    "duration_min": 0.1,
                    "duration_max": 0.4,
                    "intervals": 80,
                    "stiffness_mode": "constant",
                },
                {
                    "name": "coast",
                    "duration_min": 0.01,
                    "duration_max": 0.2,
                    "duration_guess": 0.05,
                    "intervals": 30,
                    "limits": {"flow_max": 0.0},
                    "end": {"theta": HALF_PI},
                    "release": "positive",
                },
            ],
        },
    )
    assert res.status == "optimal", res.reason
    stiffen, swing, coast = meta["phases"]
    assert stiffen["theta_end"] == pytest.approx(HALF_PI - 0.3, abs=1e-8)
    assert stiffen["omega_end"] == pytest.approx(0.0, abs=1e-8)
    assert stiffen["stiffness_eq_end"] == pytest.approx(60.0, rel=1e-8)
    assert 0.1 - 1e-8 <= swing["duration"] <= 0.4 + 1e-8
    assert 0.01 - 1e-8 <= coast["duration"] <= 0.2 + 1e-8
    assert coast["theta_end"] == pytest.approx(HALF_PI, abs=1e-8)
    assert swing["end"] == pytest.approx(coast["start"])
    table = res.table
    rows = np.flatnonzero(table["t"] >= coast["start"] - 1e-12)[:-1]  # the coast's intervals
    flows = np.vstack([table[q] for q in ("q11", "q12", "q21", "q22")])
    assert np.abs(flows[:, rows]).max() < 1e-9  # valves closed
    held = (table["t"] >= swing["start"] - 1e-12) & (table["t"] <= swing["end"] + 1e-12)
    k_eq = table["K_joint_eq"][held]
    assert np.abs(k_eq / k_eq[0] - 1).max() < 1e-8  # constant stiffness in the swing
    assert res.metrics["release_speed"] == pytest.approx(coast["omega_end"])
    assert res.metrics["release_speed"] > 1.0


@pytest.mark.parametrize(
    ("phase", "says"),
    [
        ({"duration": 0.3, "duration_max": 1.0}, "exactly one of duration"),
        ({"duration_max": 1.0, "duration_min": 2.0}, "below duration_max"),
        ({"duration": 0.3, "theta_ref": 1.5}, "theta_ref and weights.theta"),
        ({"duration": 0.3, "end": {"stiffness": -1.0}}, "greater than 0"),
    ],
)
def test_bad_phase_fields_are_clear_errors(tmp_path, phase, says):
    doc = {
        "name": "bad",
        "problem": {
            "kind": "phases",
            "initial": {"theta": HALF_PI},
            "phases": [{"name": "only", **phase}],
        },
    }
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SpecError) as info:
        spec.load(path)
    assert info.value.path.startswith("problem.phases")
    assert says in info.value.message


def test_release_before_the_last_phase_is_refused(tmp_path):
    doc = {
        "name": "bad",
        "problem": {
            "kind": "phases",
            "initial": {"theta": HALF_PI},
            "phases": [
                {"name": "a", "duration": 0.3, "release": "positive"},
                {"name": "b", "duration": 0.3},
            ],
        },
    }
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SpecError, match="only the last phase"):
        spec.load(path)
