"""Cables only pull: the rigid-cable plant stops (or flags) the run at the first sample where a
tension would be negative, and the log, the comparison and the report say so."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def _paper_file(tmp_path: Path, policy: str = "stop") -> Path:
    doc = yaml.safe_load((PROBLEMS / "paper_lugo2019.yaml").read_text())
    doc["scenario"]["duration"] = 6.0  # through the first moment step at 5 s
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] in ("paper", "exact_preload")]
    doc["plant"]["cable_slack"] = policy
    path = tmp_path / "paper.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_the_paper_controller_slackens_a_cable_and_the_run_stops_there(tmp_path):
    """The paper's controller as printed has no co-contraction: when the 0.5 N m moment steps
    on at 5 s, the unloading cable would push (−4.2 N). The run stops at that sample; the
    pre-loaded exact variant stays inside the model for the whole 6 s."""
    out = tmp_path / "out"
    assert cli.main(["simulate", str(_paper_file(tmp_path)), "--out", str(out)]) == 0
    meta = json.loads((out / "paper" / "metadata.json").read_text())
    slack = meta["plant_validity"]["cable_slack"]
    assert slack["time"] == meta["plant_validity"]["log_ends_at"]
    assert 5.0 <= slack["time"] < 5.01 and slack["tension"] < -1.0
    assert slack["cable"] in (1, 2)
    with open(out / "paper" / "trajectory.csv") as handle:
        rows = list(csv.DictReader(handle))
    tensions = np.array([[float(r["T1"]), float(r["T2"])] for r in rows])
    assert np.all(tensions[:-1] >= -1e-9) and tensions[-1].min() < 0  # ends at the first push
    other = json.loads((out / "exact_preload" / "metadata.json").read_text())
    assert other["plant_validity"]["valid_throughout"]
    assert other["plant_validity"]["log_ends_at"] == 6.0
    with open(out / "comparison.csv") as handle:
        comp = {r["controller"]: r for r in csv.DictReader(handle)}
    assert float(comp["paper"]["cable_slack_at"]) == slack["time"]
    assert comp["exact_preload"]["cable_slack_at"] == ""
    report = (out / "README.md").read_text()
    assert "**Rigid-cable model left.**" in report
    assert f"in `paper` cable {slack['cable']} would push at t = " in report
    assert "Inside the model throughout: `exact_preload`" in report


def test_flag_goes_on_and_marks_the_log(tmp_path):
    out = tmp_path / "out"
    path = _paper_file(tmp_path, "flag")
    assert cli.main(["simulate", str(path), "--out", str(out), "--no-plots"]) == 0
    meta = json.loads((out / "paper" / "metadata.json").read_text())
    assert meta["plant_validity"]["log_ends_at"] == 6.0
    assert not meta["plant_validity"]["valid_throughout"]
    assert 5.0 <= meta["plant_validity"]["cable_slack"]["time"] < 5.01


def _loaded_start_file(tmp_path: Path, initial: dict | None = None) -> Path:
    """A simulation that starts under a 0.6 N m moment on a 50 mm pulley: 6 N off one cable,
    more than its 1 N pre-tension (with no co-contraction it would start pushing)."""
    doc = {
        "model": {"overrides": {"pulley_radius": 0.05}},
        "limits": {"tension_min": 0.5},
        "scenario": {
            "duration": 0.05,
            "theta_ref": 1.5707963267948966,
            "stiffness_ref": 40.0,
            "tau_ext": -0.6,
            "initial": initial or {},
        },
        "controllers": [{"name": "held", "type": "passive"}],
    }
    path = tmp_path / "loaded_start.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_loaded_start_is_co_contracted_so_both_cables_pull(tmp_path):
    """By default the initial equilibrium co-contracts by what the moment at t = 0 needs:
    the lighter cable starts 1 N above T_min (`models.joint.least_preload`), and the run goes
    on (before: the plant stopped at its first row with a cable at −5 N)."""
    from bmvsa_ocp.sim.scenario import load_simulations

    path = _loaded_start_file(tmp_path)
    sim = load_simulations(path)[0]
    model = sim.plant.model
    tensions = model.output_function(("T1", "T2"))
    T = np.array(tensions(sim.x_init, np.zeros(model.nu), [-0.6], sim.plant.params.vector()))
    assert min(T.ravel()) == pytest.approx(0.5 + 1.0, abs=1e-9)
    assert max(T.ravel()) == pytest.approx(1.5 + 0.6 / 0.05, abs=1e-9)  # the other: +12 N
    out = tmp_path / "out"
    assert cli.main(["simulate", str(path), "--out", str(out), "--no-plots"]) == 0
    meta = json.loads((out / "held" / "metadata.json").read_text())
    assert meta["plant_validity"]["valid_throughout"]


def test_a_given_preload_too_small_for_the_start_is_refused(tmp_path, capsys):
    path = _loaded_start_file(tmp_path, {"preload_force": 2.0})
    assert cli.main(["validate", str(path)]) != 0
    err = capsys.readouterr().err
    assert "scenario.initial.preload_force" in err and str(path) in err
    assert "at least 5.5 N" in err  # 6 N − 1 N pre-tension + 0.5 N floor


def test_a_log_of_one_row_re_simulates_to_itself():
    """A run stopped at its first row has no interval to check (nothing to integrate)."""
    from bmvsa_ocp.models.joint import joint_model
    from bmvsa_ocp.params import JointParameters
    from bmvsa_ocp.verify import resimulation_errors

    model = joint_model()
    row = dict.fromkeys((*model.state_names, *model.input_names), np.zeros(1))
    row["t"] = np.zeros(1)
    errors = resimulation_errors(model, row, JointParameters(), lambda t: 0 * np.asarray(t))
    assert errors["resim_theta_error"] == 0.0
