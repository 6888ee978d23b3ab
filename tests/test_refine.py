"""Mesh refinement (issue 13, item 4): a coarse grid that does not re-simulate is refined where
its error is, re-solved warm-started and verified; the variable mesh it runs on is the uniform
NLP when its fractions are equal; `refine: {max_rounds: 0}` is today's behaviour; the size
guard and a failed refined solve end the rounds with what happened, never a valid table."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydantic import TypeAdapter

from bmvsa_ocp.export import read_table
from bmvsa_ocp.models import equilibrium_state
from bmvsa_ocp.ocp import refine as refine_mod
from bmvsa_ocp.ocp.collocation import DirectCollocation
from bmvsa_ocp.ocp.kinds import ProblemKind
from bmvsa_ocp.ocp.problems import JointOcp
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.runner import Solver, run_batch
from bmvsa_ocp.spec import load
from bmvsa_ocp.verify import Tolerances, interval_errors, resimulation_ratio

#: A rest-to-rest move under a load on 20 Radau-3 intervals of 40 ms, the pistons' damping
#: raised (50 N s/m) so that what the start and the stop excite dies out within the move: its
#: re-simulation disagrees about 18 times its tolerance (θ̇) at both ends, and refined (one
#: round, 20 → ~40 intervals, about 2 s) it verifies with the middle of the move untouched.
COARSE = {
    "name": "coarse",
    "model": {"overrides": {"viscous_damping": 50.0}},
    "transcription": {"degree": 3, "intervals": 20},
    "problem": {
        "kind": "point_to_point",
        "duration": 0.8,
        "theta_start": math.pi / 2,
        "theta_end": math.pi / 2 + math.pi / 8,
        "stiffness": 100.0,
        "tau_ext": 0.3,
    },
    "output": {"plots": False},
}


def case_of(tmp_path: Path, **transcription):
    doc = {**COARSE, "transcription": {**COARSE["transcription"], **transcription}}
    path = tmp_path / "coarse.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return load(path).cases[0]


@pytest.fixture(scope="module")
def refined(tmp_path_factory):
    """The coarse move solved by the runner with the default refinement."""
    return Solver().solve(case_of(tmp_path_factory.mktemp("refined")))


@pytest.fixture(scope="module")
def unrefined(tmp_path_factory):
    """The same move with `refine: {max_rounds: 0}` (one solve, as before refinement)."""
    case = case_of(tmp_path_factory.mktemp("off"), refine={"max_rounds": 0})
    solver = Solver()
    return solver.solve(case), solver, case


def test_coarse_move_is_unverified_without_refinement(unrefined):
    result, _solver, _case = unrefined
    record = result.refinement.as_dict()
    assert result.status == "unverified" and not result.valid
    assert record["outcome"] == "off" and record["rounds"] == 0
    assert record["final"]["resim_error_ratio"] > 10  # far from verifying
    assert len(result.table["t"]) == 21


def test_refinement_verifies_the_coarse_move(refined):
    record = refined.refinement.as_dict()
    assert refined.status == "optimal" and refined.valid, refined.reason
    assert record["outcome"] == "verified"
    assert 1 <= record["rounds"] <= 3
    assert record["intervals"][0] == 20 and record["intervals"][-1] > 20
    assert record["final"]["verified"] and record["final"]["resim_error_ratio"] <= 1.0
    # the table on the refined mesh: one row per boundary, spanning the whole move
    t = refined.table["t"]
    assert len(t) == record["intervals"][-1] + 1
    assert t[0] == 0.0 and t[-1] == pytest.approx(0.8, abs=1e-12)
    ratio = resimulation_ratio(refined.resim_errors, refined.ocp.params, refined.tolerances)
    assert ratio == pytest.approx(record["final"]["resim_error_ratio"])


def test_refinement_splits_where_the_error_was(unrefined, refined):
    """The coarse solution errs at the start and the stop of the move: those intervals are
    split, the quiet middle keeps its 40 ms intervals."""
    coarse = unrefined[0]
    ocp = coarse.ocp
    errors = interval_errors(ocp.model, coarse.table, ocp.params, ocp.kind.tau_ext, Tolerances())
    t_coarse = coarse.table["t"]
    spans = refined.refinement.as_dict()["history"][1]["refined"]
    assert spans, "round 1 refined nothing"
    inside = [any(s["from"] <= t < s["to"] for s in spans) for t in t_coarse[:-1]]
    assert inside[int(np.argmax(errors))]  # the worst interval is split
    assert errors[inside].min() > errors[~np.asarray(inside)].max() / 10
    assert inside[0] and inside[-1] and not inside[10]  # the ends, not the middle
    t = refined.table["t"]
    h = np.diff(t)
    middle = (t[:-1] > 0.35) & (t[:-1] < 0.45)
    assert h[middle].min() == pytest.approx(0.04, rel=1e-9)  # untouched
    assert h[0] < 0.02 and h[-1] < 0.02  # split at the ends


def test_equal_fractions_are_the_uniform_nlp(unrefined):
    """A variable-mesh transcription with equal fractions (or none) solves exactly the NLP of
    the uniform one: same primal to the last bit (fixed horizon)."""
    _result, solver, case = unrefined
    ocp = case.ocp
    _key, uniform = solver.transcription(case)
    _key, variable = solver.transcription(case, intervals=uniform.N)
    assert variable is not uniform and variable.variable_mesh and not uniform.variable_mesh
    data = ocp.data()
    base = uniform.solve(data, ocp.guess(uniform, data))
    for fractions in (None, np.full(uniform.N, 0.37)):
        d = replace(data, interval_fractions=fractions)
        sol = variable.solve(d, ocp.guess(variable, d))
        assert sol.success
        np.testing.assert_array_equal(sol.primal, base.primal)
        np.testing.assert_array_equal(sol.times, base.times)


def test_a_variable_mesh_follows_its_fractions(unrefined):
    _result, solver, case = unrefined
    _key, dc = solver.transcription(case, intervals=20)
    f = np.repeat([1.0, 2.0, 4.0, 2.0, 1.0], 4)
    tb, tc = dc.times(0.8, f)
    np.testing.assert_allclose(np.diff(tb), 0.8 * f / f.sum(), rtol=1e-12)
    assert np.all((tc > tb[:-1, None]) & (tc <= tb[1:, None] + 1e-15))
    with pytest.raises(ValueError, match="20 positive numbers"):
        dc.times(0.8, f[:-1])
    _key, uniform = solver.transcription(case)
    with pytest.raises(ValueError, match="mesh='variable'"):
        uniform.times(0.8, f)
    data = replace(case.ocp.data(), interval_fractions=f)
    sol = dc.solve(data, case.ocp.guess(dc, data))
    assert sol.success
    np.testing.assert_allclose(np.diff(sol.times), 0.8 * f / f.sum(), rtol=1e-12)


def test_max_rounds_zero_is_the_solve_without_refinement(unrefined):
    """`max_rounds: 0`: the runner's result is the single solve on the file's grid."""
    result, solver, case = unrefined
    _key, dc = solver.transcription(case)
    sol, _data = case.ocp.solve(dc)
    np.testing.assert_array_equal(result.solution.primal, sol.primal)
    assert result.reason.startswith("re-simulation disagrees")


def test_the_size_guard_stops_refinement(tmp_path):
    """max_variables allows 21 intervals: refinement stops there and reports it."""
    case = case_of(tmp_path, max_variables=600)
    result = Solver().solve(case)
    record = result.refinement.as_dict()
    assert record["outcome"] == "size_limit"
    assert max(record["intervals"]) <= 21
    assert result.status == "unverified" and not result.valid
    assert "max_variables" in result.reason


def test_a_failed_refined_solve_is_reported_failed(tmp_path, monkeypatch):
    real = DirectCollocation.solve

    def failing(self, data, guess, *args, **kwargs):
        sol = real(self, data, guess, *args, **kwargs)
        if self.variable_mesh:
            sol.success, sol.status = False, "Forced_Failure"
        return sol

    monkeypatch.setattr(DirectCollocation, "solve", failing)
    result = Solver().solve(case_of(tmp_path))
    record = result.refinement.as_dict()
    assert result.status == "solver_failed" and not result.valid
    assert record["outcome"] == "solver_failed" and record["rounds"] == 1
    assert "mesh refinement" in result.reason and "Forced_Failure" in result.reason
    assert record["history"][1]["warm_start_failed"]["solver_status"] == "Forced_Failure"


def test_metadata_and_summary_report_the_refinement(tmp_path):
    path = tmp_path / "coarse.yaml"
    path.write_text(yaml.safe_dump(COARSE), encoding="utf-8")
    report = run_batch(load(path), tmp_path / "out", plots=False)
    assert report.all_valid
    meta = json.loads((tmp_path / "out" / "case" / "metadata.json").read_text())
    rec = meta["refinement"]
    assert rec["outcome"] == "verified" and rec["final"]["verified"]
    assert rec["intervals"][0] == 20 and meta["transcription"]["intervals"] == 20
    assert meta["transcription"]["intervals_solved"] == rec["intervals"][-1]
    assert meta["transcription"]["mesh"] == "refined"
    first = rec["history"][1]
    assert {"from", "to", "intervals_before", "intervals_after"} <= set(first["refined"][0])
    assert set(first["resim_errors"]) >= {"resim_theta_error", "resim_omega_error"}
    table = read_table(tmp_path / "out" / "case" / "trajectory.csv")
    assert len(table["t"]) == rec["intervals"][-1] + 1
    row = report.rows[0]
    assert row["refine_rounds"] == rec["rounds"] and row["intervals"] == rec["intervals"][-1]


def test_split_counts_follow_the_error_and_the_bounds():
    e = np.array([0.0, 1e-6, 0.5, 8.0, 0.5])
    n, limited = refine_mod.split_counts(e, order=3.0, target=0.25)
    assert not limited and n[0] == 1 and n[3] == n.max() and n[2] == n[4]
    assert np.sum(e * n ** (1.0 - 3.0)) <= 0.25
    n, limited = refine_mod.split_counts(e, order=3.0, target=1e-9, cap=4)
    assert n.max() == 4
    n, limited = refine_mod.split_counts(e, order=3.0, target=0.25, max_total=7)
    assert limited and n.sum() <= 7
    graded = refine_mod.graded(np.full(5, 0.2), np.array([1, 1, 8, 1, 1]))
    lengths = 0.2 / graded
    assert np.all(lengths[:-1] / lengths[1:] <= 2.0 + 1e-12)
    assert np.all(lengths[1:] / lengths[:-1] <= 2.0 + 1e-12)


def test_refined_counts_are_rounded_to_share_builds():
    f = np.full(40, 1 / 40)
    e = np.linspace(0.1, 5.0, 40)
    counts, _ = refine_mod.split_counts(e, order=3.0, target=0.5)
    n = refine_mod.rounded(f, counts, e, 3.0)
    assert np.all(n >= counts) and n.sum() % refine_mod.build_quantum(int(n.sum())) == 0
    assert n.sum() <= 1.125 * refine_mod.graded(f, counts).sum() + 1
    assert refine_mod.rounded(f, counts, e, 3.0, max_total=int(counts.sum()) + 1).sum() <= max(
        int(counts.sum()) + 1, refine_mod.graded(f, counts).sum()
    )


def test_interpolation_keeps_the_old_boundaries(refined, unrefined):
    """The warm start of a refined mesh passes through the old solution's boundary states."""
    coarse, solver, case = unrefined
    counts = np.array([1, 2, 3] + [1] * 16 + [2])
    sub = refine_mod.subdivide(np.full(20, 0.05), counts)
    _key, dc = solver.transcription(case, intervals=int(counts.sum()))
    guess = refine_mod.interpolate(coarse.solution, dc, sub)
    states = dc.unpack(
        guess, dc.parameters(replace(case.ocp.data(), interval_fractions=sub.fractions))
    )
    old = coarse.solution.states
    starts = np.concatenate([[0], np.cumsum(counts)])
    np.testing.assert_allclose(states["states"][:, starts], old, rtol=1e-12, atol=1e-14)


def test_free_time_on_a_variable_mesh_keeps_the_closed_form():
    """Minimum time on a graded, non-uniform mesh (the chained T copies, h_k = T f_k): the
    stiffness change at rest still takes T* = |Δva| / q_max, and the boundaries are where the
    fractions put them."""
    params, limits = JointParameters(), Limits().resolved(JointParameters())
    kind = {
        "kind": "minimum_time",
        "theta_start": math.pi / 2,
        "theta_end": math.pi / 2,
        "stiffness_start": 30.0,
        "stiffness_end": 200.0,
        "duration_guess": 2.0,
    }
    ocp = JointOcp(TypeAdapter(ProblemKind).validate_python(kind))
    dc = ocp.build(intervals=24)
    f = np.repeat([4.0, 2.0, 1.0, 1.0, 2.0, 4.0], 4)
    data = replace(ocp.data(), interval_fractions=f)
    sol = dc.solve(data, ocp.guess(dc, data))
    a = equilibrium_state(params, math.pi / 2, 30.0)
    b = equilibrium_state(params, math.pi / 2, 200.0)
    t_star = np.max(np.abs(b[2:] - a[2:])) / limits.flow_max
    assert sol.success, sol.status
    assert sol.duration == pytest.approx(t_star, rel=2e-3)
    np.testing.assert_allclose(np.diff(sol.times), sol.duration * f / f.sum(), rtol=1e-9)
