"""Design studies: static figures against the paper and the model, executors, resuming."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.models import JointModel, equilibrium_state
from bmvsa_ocp.models.joint import stiffness_range
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.spec import SpecError
from bmvsa_ocp.studies import study as study_mod
from bmvsa_ocp.studies.static import static_figures, stiffness_curves

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def test_static_figures_are_the_papers_fig5_fig6():
    row = static_figures(JointParameters(), Limits())
    assert row["actuator_stiffness_min"] == pytest.approx(3802, abs=1)
    assert row["actuator_stiffness_max"] == pytest.approx(60835, abs=1)
    assert row["joint_stiffness_min"] == pytest.approx(17.3, abs=0.05)
    assert row["joint_stiffness_max"] == pytest.approx(276.8, abs=0.1)
    assert row["joint_one_actuator_min"] == pytest.approx(8.65, abs=0.01)
    assert row["joint_one_actuator_max"] == pytest.approx(138.4, abs=0.1)
    curves = stiffness_curves(JointParameters(), Limits())
    assert curves["compressed_volume"][-1] == pytest.approx(0.75 * 1.5e-4)
    assert curves["joint_stiffness_two"][-1] == pytest.approx(276.8, abs=0.1)
    assert np.all(np.diff(curves["actuator_stiffness"]) > 0)


@pytest.mark.parametrize("delta", [0.1, 0.3, 0.6])
def test_deflection_range_edges_touch_the_gas_limits(delta):
    """At the ends of the shrunk range, deflecting the joint by δ with the oil held brings one
    chamber exactly to v_min (stiff end) or v_max (soft end), checked on the CasADi model."""
    p, lim = JointParameters(), Limits().resolved(JointParameters())
    lo, hi = stiffness_range(p, lim, delta)
    model = JointModel()
    for k, bound in ((hi, lim.gas_volume_min), (lo, lim.gas_volume_max)):
        x = equilibrium_state(p, p.theta_mid, k)
        x[0] += delta  # passive: same oil, joint pushed
        y = dict(
            zip(
                model.output_names,
                np.array(model.outputs(x, np.zeros(4), [0.0], p.vector())).ravel(),
                strict=True,
            )
        )
        v = np.array([y[c] for c in ("v11", "v12", "v21", "v22")])
        assert np.min(np.abs(v - bound)) < 1e-9 * p.hpa_volume
        assert v.min() >= lim.gas_volume_min * (1 - 1e-9)
        assert v.max() <= lim.gas_volume_max * (1 + 1e-9)
    assert np.isnan(stiffness_range(p, lim, 3.5)[0])  # beyond 2 S r δ > v_max − v_min


def small_study(tmp_path: Path) -> Path:
    doc = {
        "name": "small",
        "designs": {
            "sweep": {"hpa_volume": [1.0e-4, 1.5e-4, 3.2e-4], "precharge_pressure": [1.0e6, 2.0e6]}
        },
        "static": {"deflections": [0.2]},
        "requirement": {"stiffness_min": 20.0, "stiffness_max": 200.0, "deflection": 0.3},
        "heatmap": {"x": "hpa_volume", "y": "precharge_pressure", "metric": "joint_stiffness_max"},
    }
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def read_rows(out: Path) -> list[dict]:
    with open(out / "summary.csv") as handle:
        return list(csv.DictReader(handle))


def test_process_pool_gives_the_serial_results(tmp_path):
    path = small_study(tmp_path)
    study_mod.run_study(path, tmp_path / "serial", "serial", log=lambda m: None)
    study_mod.run_study(path, tmp_path / "pool", "process", workers=2, log=lambda m: None)
    assert read_rows(tmp_path / "serial") == read_rows(tmp_path / "pool")
    assert (tmp_path / "pool" / "heatmap.png").exists()
    assert (tmp_path / "pool" / "pareto.png").exists()
    meta = json.loads((tmp_path / "pool" / "metadata.json").read_text())
    assert meta["units"]["joint_stiffness_max"] == "N m/rad"


def test_interrupted_study_resumes_without_loss_or_duplicates(tmp_path, monkeypatch):
    path = small_study(tmp_path)
    out = tmp_path / "out"
    real = study_mod._safe_evaluate
    calls = {"n": 0}

    def interrupt_after_two(spec_json, design, table_dir=None):
        calls["n"] += 1
        if calls["n"] > 2:
            raise KeyboardInterrupt
        return real(spec_json, design, table_dir)

    monkeypatch.setattr(study_mod, "_safe_evaluate", interrupt_after_two)
    with pytest.raises(KeyboardInterrupt):
        study_mod.run_study(path, out, "serial", log=lambda m: None)
    assert len(list((out / "designs").glob("*.json"))) == 2
    assert not list((out / "designs").glob(".*"))  # no half-written file
    assert not (out / "summary.csv").exists()  # no summary that looks complete
    monkeypatch.setattr(study_mod, "_safe_evaluate", real)
    messages = []
    study_mod.run_study(path, out, "serial", log=messages.append)
    assert "2 already done, 4 to run" in messages[0]
    assert len(list((out / "designs").glob("*.json"))) == 6
    assert len(read_rows(out)) == 6


def test_a_failing_design_is_reported_and_the_study_goes_on(tmp_path, monkeypatch, capsys):
    path = small_study(tmp_path)
    real = study_mod.evaluate_design

    def fail_one(spec_json, design, table_dir=None):
        if design["hpa_volume"] == 1.5e-4 and design["precharge_pressure"] == 2.0e6:
            raise RuntimeError("boom")
        return real(spec_json, design, table_dir)

    monkeypatch.setattr(study_mod, "evaluate_design", fail_one)
    out = tmp_path / "out"
    assert cli.main(["study", str(path), "--out", str(out), "--executor", "serial"]) == 1
    rows = read_rows(out)
    assert [r["status"] for r in rows].count("failed") == 1
    assert "boom" in next(r["error"] for r in rows if r["status"] == "failed")
    assert sum(r["status"] == "ok" for r in rows) == 5


def test_committed_study_files_run(tmp_path):
    out = tmp_path / "fig"
    assert (
        cli.main(
            [
                "study",
                str(PROBLEMS / "lugo2019_fig5_fig6.yaml"),
                "--out",
                str(out),
                "--executor",
                "serial",
            ]
        )
        == 0
    )
    with open(out / "curves.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert float(rows[0]["actuator_stiffness"]) == pytest.approx(3802, abs=1)
    assert float(rows[-1]["joint_stiffness_one"]) == pytest.approx(138.4, abs=0.1)
    _spec, designs = study_mod.load_study(PROBLEMS / "hpa_sizing.yaml")
    assert len(designs) == 45


def test_bad_study_field_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("designs: {sweep: {hpa_volum: [1.0e-4]}}\n")
    assert cli.main(["study", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "designs.sweep" in err and "hpa_volum" in err
    assert not (tmp_path / "o").exists()


def test_dask_local_cluster_gives_the_serial_results(tmp_path):
    """A real dask.distributed LocalCluster with two worker processes."""
    pytest.importorskip("dask.distributed")
    path = small_study(tmp_path)
    study_mod.run_study(path, tmp_path / "serial", "serial", log=lambda m: None)
    study_mod.run_study(path, tmp_path / "dask", "dask", workers=2, log=lambda m: None)
    assert read_rows(tmp_path / "serial") == read_rows(tmp_path / "dask")


def test_task_figures_and_per_design_tables(tmp_path):
    """The task (an OCP problem file) is solved for each design with the design's parameters:
    Table I does the move; tiny accumulators at a low precharge cannot reach the stiffness."""
    task = tmp_path / "task.yaml"
    task.write_text(
        yaml.safe_dump(
            {
                "transcription": {"intervals": 80},
                "problem": {
                    "kind": "point_to_point",
                    "duration": 0.5,
                    "theta_start": 1.5707963,
                    "theta_end": 1.8,
                    "stiffness": 150.0,
                    "stiffness_tolerance": 0.01,
                },
            }
        )
    )
    path = tmp_path / "study.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "designs": {
                    "sweep": {"hpa_volume": [1.5e-4, 6.0e-4], "precharge_pressure": [2.0e6]}
                },
                "task": {"file": "task.yaml"},
            }
        )
    )
    out = tmp_path / "out"
    results = study_mod.run_study(path, out, "serial", log=lambda m: None)
    by_v0 = {r["design"]["hpa_volume"]: r["figures"] for r in results}
    assert by_v0[1.5e-4]["task_feasible"] and by_v0[1.5e-4]["task_targets_met"]
    # 0.6 L at 2 MPa: joint range 4.3–69 N m/rad, so 150 is missed (but reported, valid)
    assert not by_v0[6.0e-4]["task_targets_met"]
    assert by_v0[6.0e-4]["task_stiffness_miss_max"] > 0.4
    for r in results:
        d = out / "designs" / study_mod.design_id(r["design"]) / "case"
        assert (d / "trajectory.csv").exists() and (d / "metadata.json").exists()


def test_heatmap_axes_are_the_design_grid(tmp_path, monkeypatch):
    """The design fields reach the plots as given, not recomputed (C/v0 carries round-off,
    which once made the heatmap show 9 precharge rows for a grid of 3)."""
    import bmvsa_ocp.studies.plots as plots_mod

    seen = {}
    monkeypatch.setattr(plots_mod, "heatmap", lambda rows, x, y, *a: seen.update(rows=rows))
    doc = yaml.safe_load(small_study(tmp_path).read_text())
    doc["designs"]["sweep"]["precharge_pressure"] = [1.1e6, 2.3e6, 3.7e6]
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(doc))
    study_mod.run_study(path, tmp_path / "out", "serial", log=lambda m: None)
    assert {r["precharge_pressure"] for r in seen["rows"]} == {1.1e6, 2.3e6, 3.7e6}
    assert {r["hpa_volume"] for r in seen["rows"]} == {1.0e-4, 1.5e-4, 3.2e-4}


# ------------------------------------------------------------------ closed-loop studies
def closed_loop_study(tmp_path: Path) -> Path:
    """Two designs, each run 0.4 s in closed loop with the NMPC and the paper's controller."""
    sim = {
        "name": "loop",
        "model": {"parameters": "lugo2019"},
        "scenario": {
            "duration": 2.0,
            "theta_ref": {"type": "sine", "offset": math.pi / 2, "amplitude": 0.2, "frequency": 1},
            "stiffness_ref": {"type": "sine", "offset": 60.0, "amplitude": 20.0, "frequency": 2},
            "tau_ext": {"type": "step", "time": 0.2, "before": 0.0, "after": 0.3},
        },
        "controllers": [
            {"name": "nmpc", "type": "nmpc", "sample_time": 0.005},
            {"name": "paper", "type": "paper", "sample_time": 0.001, "preload_force": 5.0},
            {"name": "passive", "type": "passive", "sample_time": 0.001},
        ],
        "output": {"plots": False},
    }
    (tmp_path / "loop.yaml").write_text(yaml.safe_dump(sim))
    doc = {
        "name": "cl_study",
        "designs": {"sweep": {"precharge_pressure": [1.5e6, 2.5e6]}},
        "closed_loop": {"file": "loop.yaml", "controllers": ["nmpc", "paper"], "duration": 0.4},
    }
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_closed_loop_study_scores_every_design_in_closed_loop(tmp_path):
    """Each design is simulated with the named controllers (not the others): the summary
    gets their tracking, felt stiffness, time outside the limits, oil and step time; the oil
    each design moves differs (K_joint depends on the gas volumes and C = P0 v0, so the
    precharge changes the oil a stiffness change takes; v0 alone would not); a pool of
    workers and a Dask cluster give the serial numbers but for the timings."""
    path = closed_loop_study(tmp_path)
    study_mod.run_study(path, tmp_path / "serial", "serial", log=lambda m: None)
    rows = read_rows(tmp_path / "serial")
    assert [r["status"] for r in rows] == ["ok", "ok"]
    for controller in ("nmpc", "paper"):
        for col in study_mod.CLOSED_LOOP_COLUMNS:
            assert f"cl_{controller}_{col}" in rows[0], col
    assert not any(k.startswith("cl_passive") for k in rows[0])
    assert all(r["cl_nmpc_verified"] == "True" for r in rows)
    oil = [float(r["cl_nmpc_oil_moved"]) for r in rows]
    assert oil[0] > 0 and abs(oil[1] / oil[0] - 1) > 0.01
    study_mod.run_study(path, tmp_path / "pool", "process", workers=2, log=lambda m: None)
    timing = ("step_median", "step_p99")

    def untimed(r):
        return {k: v for k, v in r.items() if not k.endswith(timing)}

    assert [untimed(r) for r in read_rows(tmp_path / "pool")] == [untimed(r) for r in rows]
    pytest.importorskip("dask.distributed")
    study_mod.run_study(path, tmp_path / "dask", "dask", workers=2, log=lambda m: None)
    assert [untimed(r) for r in read_rows(tmp_path / "dask")] == [untimed(r) for r in rows]


def test_closed_loop_study_names_a_missing_controller(tmp_path):
    path = closed_loop_study(tmp_path)
    doc = yaml.safe_load(path.read_text())
    doc["closed_loop"]["controllers"] = ["nmpc", "pid"]
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SpecError) as info:
        study_mod.load_study(path)
    assert info.value.path == "closed_loop.controllers"
    assert "'pid'" in info.value.message


def test_editing_the_closed_loop_file_recomputes_the_designs(tmp_path):
    """The simulation file is part of every design's provenance: a resumed study does not
    reuse designs after it changed."""
    path = closed_loop_study(tmp_path)
    spec, designs = study_mod.load_study(path)
    before = study_mod.design_key(spec, designs[0])
    loop = tmp_path / "loop.yaml"
    loop.write_text(loop.read_text().replace("after: 0.3", "after: 0.2"))
    spec, designs = study_mod.load_study(path)
    assert study_mod.design_key(spec, designs[0]) != before
