"""Design search (`designs.search`, issue 14 item 5): NSGA-II over continuous ranges, on the
study executors, resumable like a sweep."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp.spec import SpecError
from bmvsa_ocp.studies import study as study_mod

OBJECTIVES = {"total_hpa_volume": "min", "joint_stiffness_max": "max"}


def search_file(tmp_path: Path, **search) -> Path:
    doc = {
        "name": "search",
        "model": {"parameters": "lugo2019"},
        "designs": {
            "search": {
                "ranges": {
                    "hpa_volume": {"min": 7.5e-5, "max": 5.0e-4},
                    "precharge_pressure": {"min": 1.0e6, "max": 4.0e6},
                },
                "objectives": OBJECTIVES,
                "population": 6,
                "generations": 3,
                "seed": 1,
                **search,
            }
        },
        "static": {"deflections": [0.3]},
    }
    path = tmp_path / "search.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def rows(out: Path) -> list[dict]:
    with open(out / "summary.csv") as handle:
        return list(csv.DictReader(handle))


def test_search_stays_in_its_ranges_and_marks_the_non_dominated_front(tmp_path):
    path = search_file(tmp_path)
    study_mod.run_study(path, tmp_path / "out", "serial", log=lambda m: None)
    table = rows(tmp_path / "out")
    assert len(table) == 18 and {r["generation"] for r in table} == {"0", "1", "2"}
    v0 = np.array([float(r["hpa_volume"]) for r in table])
    p0 = np.array([float(r["precharge_pressure"]) for r in table])
    assert v0.min() >= 7.5e-5 and v0.max() <= 5.0e-4
    assert p0.min() >= 1.0e6 and p0.max() <= 4.0e6
    F = np.array([[float(r["total_hpa_volume"]), -float(r["joint_stiffness_max"])] for r in table])
    front = np.array([r["pareto"] == "True" for r in table])
    assert front.any()
    for i in range(len(F)):  # front: dominated by nobody; the others: by someone on it
        dominated = np.all(F[i] >= F, axis=1) & np.any(F[i] > F, axis=1)
        assert dominated.any() != front[i]
    assert (tmp_path / "out" / "front.png").stat().st_size > 0


def test_search_is_deterministic_and_resumes_without_evaluating_again(tmp_path, monkeypatch):
    path = search_file(tmp_path)
    study_mod.run_study(path, tmp_path / "a", "serial", log=lambda m: None)
    study_mod.run_study(path, tmp_path / "b", "serial", log=lambda m: None)
    assert rows(tmp_path / "a") == rows(tmp_path / "b")
    calls = []
    original = study_mod._safe_evaluate

    def counted(*args, **kwargs):
        calls.append(args[1])
        return original(*args, **kwargs)

    monkeypatch.setattr(study_mod, "_safe_evaluate", counted)
    study_mod.run_study(path, tmp_path / "a", "serial", log=lambda m: None)
    assert calls == []  # every proposal found under its provenance key
    assert rows(tmp_path / "a") == rows(tmp_path / "b")


def test_search_on_a_pool_and_on_dask_gives_the_serial_designs(tmp_path):
    path = search_file(tmp_path, generations=2)
    study_mod.run_study(path, tmp_path / "serial", "serial", log=lambda m: None)
    study_mod.run_study(path, tmp_path / "pool", "process", workers=2, log=lambda m: None)
    assert rows(tmp_path / "pool") == rows(tmp_path / "serial")
    pytest.importorskip("dask.distributed")
    study_mod.run_study(path, tmp_path / "dask", "dask", workers=2, log=lambda m: None)
    assert rows(tmp_path / "dask") == rows(tmp_path / "serial")


def test_an_unknown_objective_is_a_clear_error(tmp_path):
    path = search_file(tmp_path, objectives={"total_hpa_volume": "min", "speed": "max"})
    with pytest.raises(SpecError) as info:
        study_mod.load_study(path)
    assert info.value.path == "designs.search.objectives"
    assert "'speed'" in info.value.message


def test_a_heatmap_needs_a_grid(tmp_path):
    path = search_file(tmp_path)
    doc = yaml.safe_load(path.read_text())
    doc["heatmap"] = {"x": "hpa_volume", "y": "precharge_pressure"}
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SpecError) as info:
        study_mod.load_study(path)
    assert info.value.path == "heatmap"
