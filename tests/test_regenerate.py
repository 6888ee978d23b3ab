"""scripts/regenerate_results.py: one command makes every folder of results/, and a failed job
leaves the previous results in place."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "regenerate_results.py"


def load_script():
    spec = importlib.util.spec_from_file_location("regenerate_results", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_results_folder_comes_from_one_job():
    regen = load_script()
    names = [name for name, _, _ in regen.JOBS]
    committed = sorted(p.name for p in (ROOT / "results").iterdir() if p.is_dir())
    assert sorted(names) == committed
    verbs = {"solve", "simulate", "study"}
    for name, verb, file in regen.JOBS:
        assert verb in verbs
        doc = yaml.safe_load((ROOT / file).read_text())
        assert doc.get("name", Path(file).stem) == name  # the CLI's default output folder


def test_a_job_replaces_its_folder_and_a_failed_one_keeps_it(tmp_path):
    regen = load_script()
    stale = tmp_path / "lugo2019_fig5_fig6" / "designs" / "stale.json"
    stale.parent.mkdir(parents=True)
    stale.write_text("{}")
    assert regen.run_job(
        "lugo2019_fig5_fig6", "study", "problems/lugo2019_fig5_fig6.yaml", tmp_path
    )
    out = tmp_path / "lugo2019_fig5_fig6"
    assert (out / "summary.csv").is_file() and (out / "fig5_fig6.png").is_file()
    assert not stale.exists()  # a fresh run, not resumed from what was there
    assert not regen.run_job("lugo2019_fig5_fig6", "solve", "problems/missing.yaml", tmp_path)
    assert (out / "summary.csv").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["lugo2019_fig5_fig6"]  # no leftovers


def test_dry_run_lists_every_command():
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--dry-run"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    ).stdout
    for _, verb, file in load_script().JOBS:
        assert f"bmvsa-ocp {verb} {file}" in out
