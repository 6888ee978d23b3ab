"""The joint OCPs end to end: closed forms, verdicts, export rules and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydantic import TypeAdapter

from bmvsa_ocp import cli
from bmvsa_ocp.export import read_table
from bmvsa_ocp.models import JointModel, equilibrium_state
from bmvsa_ocp.ocp.kinds import ProblemKind
from bmvsa_ocp.ocp.problems import JointOcp, TranscriptionSettings
from bmvsa_ocp.ocp.result import evaluate
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.runner import Solver
from bmvsa_ocp.spec import load

KIND = TypeAdapter(ProblemKind)
PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def solve(kind: dict, intervals: int = 60, limits: Limits | None = None, **transcription):
    ocp = JointOcp(
        KIND.validate_python(kind),
        limits=limits or Limits(),
        transcription=TranscriptionSettings(intervals=intervals, **transcription),
    )
    dc = ocp.build()
    sol, data = ocp.solve(dc)
    return evaluate("case", ocp, JointModel(), sol, data), dc


def p2p(stiffness: float, duration: float = 0.4, **extra) -> dict:
    return {
        "kind": "point_to_point",
        "duration": duration,
        "theta_start": np.pi / 2,
        "theta_end": np.pi / 2 + np.pi / 8,
        "stiffness": stiffness,
        **extra,
    }


def test_minimum_time_stiffness_change_closed_form():
    """At rest, stiffening 30 → 200 N m/rad symmetrically is limited only by the valves:
    T* = |Δva| / q_max with the gas volumes of the two equilibria."""
    params, limits = JointParameters(), Limits().resolved(JointParameters())
    kind = {
        "kind": "minimum_time",
        "theta_start": np.pi / 2,
        "theta_end": np.pi / 2,
        "stiffness_start": 30.0,
        "stiffness_end": 200.0,
        "duration_guess": 2.0,
    }
    result, _ = solve(kind, intervals=40)
    a = equilibrium_state(params, np.pi / 2, 30.0)
    b = equilibrium_state(params, np.pi / 2, 200.0)
    t_star = np.max(np.abs(b[2:] - a[2:])) / limits.flow_max
    assert result.status == "optimal", result.reason
    assert result.solution.duration == pytest.approx(t_star, rel=2e-3)
    assert result.table["K_joint"][-1] == pytest.approx(200.0, rel=1e-6)
    assert result.metrics["flow_peak_ratio"] == pytest.approx(1.0, abs=1e-6)


def test_point_to_point_is_valid_and_verified():
    result, _ = solve(p2p(100.0), intervals=100)
    assert result.status == "optimal", result.reason
    t = result.table
    assert t["theta"][-1] == pytest.approx(np.pi / 2 + np.pi / 8, abs=1e-8)
    assert t["omega"][-1] == pytest.approx(0.0, abs=1e-8)
    assert result.metrics["stiffness_max_rel_error"] <= 0.01 + 1e-6
    assert result.resim_errors["resim_theta_error"] < 1e-4
    assert all(v <= 1e-9 for k, v in result.violations.items() if k != "tension_min")


def test_unreachable_stiffness_is_reported_with_its_miss():
    """300 N m/rad is above the reachable 276.8: the case is valid but `target_missed`, and the
    miss is at least the static gap (300 − 276.8)/300."""
    result, _ = solve(p2p(300.0), intervals=100)
    assert result.status == "target_missed"
    assert result.valid
    assert result.metrics["stiffness_max_rel_error"] >= (300 - 276.8) / 300 - 1e-3
    assert "stiffness held within" in result.reason
    assert "gas_volume_min" in result.active


def test_impossible_move_is_reported_as_failed():
    """A π/8 move in 40 ms at full stiffness cannot keep the cables taut with the valves: the
    solver fails and the case is not a valid reference."""
    result, _ = solve(
        p2p(276.0, duration=0.04, stiffness_tolerance=0.001), intervals=20, max_iter=150
    )
    assert result.status in ("solver_failed", "limits_violated", "unverified")
    assert not result.valid


def test_warm_start_reaches_the_same_optimum():
    ocp_a = JointOcp(
        KIND.validate_python(p2p(60.0)), transcription=TranscriptionSettings(intervals=60)
    )
    ocp_b = JointOcp(
        KIND.validate_python(p2p(70.0)), transcription=TranscriptionSettings(intervals=60)
    )
    dc = ocp_a.build()
    first, _ = ocp_a.solve(dc)
    cold, _ = ocp_b.solve(dc)
    warm, _ = ocp_b.solve(dc, first)
    assert cold.success and warm.success
    # the same local optimum, to the accuracy IPOPT's tol = 1e-8 (on scaled quantities) gives
    assert warm.objective == pytest.approx(cold.objective, rel=1e-4)
    np.testing.assert_allclose(warm.states[0], cold.states[0], atol=1e-5)


def test_limits_hold_at_interior_collocation_points():
    """Path constraints are imposed at every collocation point, not only at the grid."""
    result, dc = solve(p2p(276.0), intervals=60)
    sol = result.solution
    model = JointModel()
    ocp = result.ocp
    xc = sol.colloc_states.reshape(6, -1)
    u = np.repeat(sol.inputs, dc.scheme.degree, axis=1)
    y = model.evaluate_outputs(xc, u, np.zeros((1, xc.shape[1])), ocp.params.vector())
    v = np.vstack([y[c] for c in ("v11", "v12", "v21", "v22")])
    assert v.min() >= ocp.limits.gas_volume_min * (1 - 1e-6)
    assert v.max() <= ocp.limits.gas_volume_max * (1 + 1e-6)


def test_solver_cache_builds_once_per_structure():
    batch = load(PROBLEMS / "minimum_time_example.yaml")
    solver = Solver()
    keys = {solver.transcription(case)[0] for case in batch.cases}
    assert len(keys) == 1
    assert len(solver._built) == 1


# ------------------------------------------------------------------------ CLI and export
def write_problem(tmp_path: Path, doc: dict) -> Path:
    path = tmp_path / "problem.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def small_batch(stiffness_levels, duration=0.4) -> dict:
    return {
        "name": "small",
        "transcription": {"intervals": 100},
        "problem": p2p(50.0, duration=duration),
        "batch": {"sweep": {"problem.stiffness": stiffness_levels}},
    }


def test_cli_writes_tables_metadata_summary(tmp_path):
    out = tmp_path / "out"
    path = write_problem(tmp_path, small_batch([40.0, 300.0]))
    assert cli.main(["solve", str(path), "--out", str(out), "--no-plots"]) == 0
    summary = (out / "summary.csv").read_text().splitlines()
    assert len(summary) == 3
    assert "target_missed" in summary[2]
    for case in ("stiffness=40", "stiffness=300"):
        meta = json.loads((out / case / "metadata.json").read_text())
        table = read_table(out / case / "trajectory.csv")
        assert meta["valid"] is True
        assert meta["problem_resolved"]["problem"]["stiffness"]["value"] == float(
            case.split("=")[1]
        )
        assert meta["units"]["P11"] == "Pa"
        assert list(table)[:7] == ["t", "theta", "omega", "va11", "va12", "va21", "va22"]
        assert list(table)[-2:] == ["theta_ref", "K_joint_ref"]
        assert table["q11"][-1] == table["q11"][-2]  # last row repeats the last flow
    assert not list(out.glob(".*"))  # no temporary leftovers


def test_cli_failed_case_is_marked_and_exit_code_nonzero(tmp_path):
    out = tmp_path / "out"
    doc = small_batch([50.0, 276.0], duration=0.04)
    doc["transcription"] = {"intervals": 100, "max_iter": 150}
    doc["batch"]["cases"] = [{"name": "feasible", "set": {"problem.duration": 0.4}}]
    doc["problem"]["stiffness_tolerance"] = 0.001
    path = write_problem(tmp_path, doc)
    assert cli.main(["solve", str(path), "--out", str(out), "--no-plots"]) == 1
    meta = json.loads((out / "stiffness=276" / "metadata.json").read_text())
    assert meta["valid"] is False
    assert meta["status"] != "optimal"
    ok = json.loads((out / "feasible" / "metadata.json").read_text())
    assert ok["valid"] is True  # the other cases are still written


def test_interrupted_write_leaves_no_table(tmp_path, monkeypatch):
    """A crash while a case is being written leaves neither a table nor a temporary file."""
    import bmvsa_ocp.runner as runner

    def boom(handle, data):
        handle.write("{")
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "write_json", boom)
    out = tmp_path / "out"
    path = write_problem(tmp_path, small_batch([40.0]))
    assert cli.main(["solve", str(path), "--out", str(out), "--no-plots"]) == 130
    assert not (out / "stiffness=40").exists()
    assert not (out / "summary.csv").exists()
    assert not [p for p in out.rglob("*") if p.is_file()]


@pytest.mark.parametrize("name", sorted(p.name for p in PROBLEMS.glob("*.yaml")))
def test_committed_problem_files_validate(name):
    assert cli.main(["validate", str(PROBLEMS / name)]) == 0
