"""Results never stale or mixed: provenance keys, resumed studies after an edit, output
folders replaced as a whole, foreign folders refused, interrupted runs leave the old output."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from bmvsa_ocp import cli, provenance
from bmvsa_ocp.runner import Solver
from bmvsa_ocp.studies import study as study_mod

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def _study(tmp_path: Path, overrides: dict | None = None, task: bool = False) -> Path:
    doc = {
        "name": "prov",
        "model": {"parameters": "lugo2019", "overrides": overrides or {}},
        "designs": {"sweep": {"hpa_volume": [1.0e-4, 1.5e-4], "precharge_pressure": [2.0e6]}},
        "static": {"deflections": [0.2]},
    }
    if task:
        doc["task"] = {"file": "task.yaml"}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _rows(out: Path) -> list[dict]:
    with open(out / "summary.csv") as handle:
        return list(csv.DictReader(handle))


def test_a_resumed_study_recomputes_what_an_edit_changes(tmp_path):
    """The measured defect: an override added to the model section of a study, re-run into the
    same folder, used to keep every old design. Now the keys differ, every design is
    recomputed, and the summary equals a fresh run of the edited file."""
    out, messages = tmp_path / "out", []
    study_mod.run_study(_study(tmp_path), out, "serial", log=messages.append)
    assert "2 designs, 0 already done, 2 to run" in messages[-1]
    study_mod.run_study(_study(tmp_path), out, "serial", log=messages.append)
    assert "2 already done, 0 to run" in messages[-1]  # nothing changed: reused
    edited = _study(tmp_path, {"pulley_radius": 0.04})
    messages.clear()
    study_mod.run_study(edited, out, "serial", log=messages.append)
    assert "2 inputs or code changed" in messages[0]
    assert "0 already done, 2 to run" in messages[1]
    fresh = tmp_path / "fresh"
    study_mod.run_study(edited, fresh, "serial", log=lambda m: None)
    assert _rows(out) == _rows(fresh)
    keys = {json.loads(p.read_text())["provenance"] for p in (out / "designs").glob("*.json")}
    assert len(keys) == 2 and None not in keys


def test_an_edited_task_file_invalidates_the_designs(tmp_path):
    """The content of the files a design reads is part of its key."""
    task = yaml.safe_load((PROBLEMS / "point_to_point_example.yaml").read_text())
    (tmp_path / "task.yaml").write_text(yaml.safe_dump(task))
    spec, designs = study_mod.load_study(_study(tmp_path, task=True))
    before = study_mod.design_key(spec, designs[0])
    task["problem"]["duration"] = 2.0 * task["problem"]["duration"]
    (tmp_path / "task.yaml").write_text(yaml.safe_dump(task))
    spec, designs = study_mod.load_study(_study(tmp_path, task=True))
    assert study_mod.design_key(spec, designs[0]) != before
    assert study_mod.design_key(spec, designs[1]) != study_mod.design_key(spec, designs[0])


def test_designs_no_longer_in_the_study_are_removed(tmp_path):
    out = tmp_path / "out"
    study_mod.run_study(_study(tmp_path), out, "serial", log=lambda m: None)
    doc = yaml.safe_load((tmp_path / "study.yaml").read_text())
    doc["designs"]["sweep"]["hpa_volume"] = [1.0e-4]
    (tmp_path / "study.yaml").write_text(yaml.safe_dump(doc))
    messages = []
    study_mod.run_study(tmp_path / "study.yaml", out, "serial", log=messages.append)
    assert "1 not in the study" in messages[0]
    assert len(list((out / "designs").glob("*.json"))) == 1
    assert len(_rows(out)) == 1


def _p2p_file(tmp_path: Path, cases: int) -> Path:
    doc = yaml.safe_load((PROBLEMS / "point_to_point_example.yaml").read_text())
    doc["name"] = "p2p"
    doc["batch"] = {"sweep": {"problem.stiffness": [40.0, 60.0, 80.0][:cases]}}
    path = tmp_path / f"p2p{cases}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _case_dirs(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if p.is_dir())


def test_solving_into_an_existing_folder_leaves_only_the_new_batch(tmp_path):
    """The measured defect: 3 case folders of an earlier batch beside a 1-row summary."""
    out = tmp_path / "out"
    assert cli.main(["solve", str(_p2p_file(tmp_path, 3)), "--out", str(out), "--no-plots"]) == 0
    assert len(_case_dirs(out)) == 3
    assert cli.main(["solve", str(_p2p_file(tmp_path, 1)), "--out", str(out), "--no-plots"]) == 0
    assert _case_dirs(out) == ["stiffness=40"]
    assert len(_rows(out)) == 1
    meta = json.loads((out / "stiffness=40" / "metadata.json").read_text())
    assert len(meta["provenance"]) == 20
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries


def test_an_interrupted_solve_leaves_the_previous_output_as_it_was(tmp_path, monkeypatch):
    out = tmp_path / "out"
    assert cli.main(["solve", str(_p2p_file(tmp_path, 1)), "--out", str(out), "--no-plots"]) == 0
    before = {p.name: p.stat().st_mtime_ns for p in out.rglob("*")}
    real = Solver.solve
    calls = {"n": 0}

    def interrupt_second(self, case, warm_start=True):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(self, case, warm_start)

    monkeypatch.setattr(Solver, "solve", interrupt_second)
    code = cli.main(["solve", str(_p2p_file(tmp_path, 3)), "--out", str(out), "--no-plots"])
    assert code == cli.EXIT_INTERRUPTED
    assert {p.name: p.stat().st_mtime_ns for p in out.rglob("*")} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_foreign_folder_is_refused_unless_forced(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my own notes")
    path = str(_p2p_file(tmp_path, 1))
    assert cli.main(["solve", path, "--out", str(out), "--no-plots"]) == cli.EXIT_BAD_INPUT
    assert "does not look like a bmvsa-ocp output folder" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "my own notes"
    assert cli.main(["solve", path, "--out", str(out), "--no-plots", "--force"]) == 0
    assert not (out / "notes.txt").exists()
    assert (out / "summary.csv").exists()


def test_provenance_key_follows_payload_files_and_code(tmp_path, monkeypatch):
    f = tmp_path / "a.yaml"
    f.write_text("x: 1\n")
    key = provenance.provenance_key({"a": 1}, (f,))
    assert key == provenance.provenance_key({"a": 1}, (f,))
    assert key != provenance.provenance_key({"a": 2}, (f,))
    f.write_text("x: 2\n")
    assert key != provenance.provenance_key({"a": 1}, (f,))
    f.write_text("x: 1\n")
    monkeypatch.setattr(provenance, "package_fingerprint", lambda: "other code")
    assert key != provenance.provenance_key({"a": 1}, (f,))


@pytest.mark.parametrize("verb", ["solve", "simulate", "study"])
def test_every_verb_exits_130_on_interrupt(tmp_path, monkeypatch, verb):
    """Ctrl-C: exit code 130 and a line saying what was kept, for every verb that runs."""
    import bmvsa_ocp.runner as runner_mod
    import bmvsa_ocp.sim.runner as sim_runner

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    files = {
        "solve": _p2p_file(tmp_path, 1),
        "simulate": PROBLEMS / "paper_lugo2019.yaml",
        "study": _study(tmp_path),
    }
    monkeypatch.setattr(runner_mod.Solver, "solve", interrupt)
    monkeypatch.setattr(sim_runner, "simulate", interrupt)
    monkeypatch.setattr(study_mod, "_safe_evaluate", interrupt)
    out = tmp_path / "out"
    args = [verb, str(files[verb]), "--out", str(out)]
    if verb == "study":
        args += ["--executor", "serial"]
    assert cli.main(args) == cli.EXIT_INTERRUPTED
