"""Cables only pull: the rigid-cable plant stops (or flags) the run at the first sample where a
tension would be negative, and the log, the comparison and the report say so."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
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
