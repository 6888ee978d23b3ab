"""Co-design (issue 5, part 2): the HPA gas volume v0 (and the precharge) as decision variables;
the piston area S and the pulley radius r too (issue 14, item 4).

Checked against a sweep over v0 of the same task, against the static closed forms, by the
independent re-simulation at the optimal design, and for clear errors on bad input.
"""

from __future__ import annotations

import copy
import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.models import JointModel
from bmvsa_ocp.ocp.codesign import CodesignSettings, static_forces, static_minimum_volume
from bmvsa_ocp.ocp.kinds import PointToPoint
from bmvsa_ocp.ocp.problems import JointOcp, TranscriptionSettings
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.runner import run_batch
from bmvsa_ocp.spec import SpecError, load
from bmvsa_ocp.studies.study import run_study
from bmvsa_ocp.verify import (
    Tolerances,
    limit_violations,
    limits_hold,
    resimulate,
    resimulation_errors,
    resimulation_ok,
)

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
P0 = JointParameters().precharge_pressure  # 2 MPa, kept under `fixed_pressure`

#: A loaded rest-to-rest move at 10 N m/rad (Table I reaches 17.3 only): problems/
#: hpa_codesign.yaml's middle case on a coarser grid (10 ms intervals), so the sweep is quick.
TASK = {
    "name": "codesign_task",
    "limits": {"flow_max": 3.3333333e-5},
    "transcription": {"step": 0.01},
    "problem": {
        "kind": "point_to_point",
        "duration": 0.6,
        "theta_start": float(np.pi / 2),
        "theta_end": float(3 * np.pi / 4),
        "stiffness": 10.0,
        "stiffness_tolerance": 0.01,
        "tau_ext": 0.3,
        "weights": {"stiffness": 10.0, "flow": 1e-3},
    },
    "codesign": {"hpa_volume": {"min": 5e-5, "max": 1e-3}},
}


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def codesign_case(tmp_path_factory):
    """The co-design of TASK, solved and exported once: (result, case directory, task file)."""
    tmp = tmp_path_factory.mktemp("codesign")
    task = _write(tmp / "task.yaml", TASK)
    report = run_batch(load(task), tmp / "out", plots=False)
    return report.results[0], tmp / "out" / "case", task


def test_codesign_equals_the_smallest_feasible_design_of_a_sweep(codesign_case, tmp_path):
    """(a) A study sweeps v0 over a grid around the optimum with the same task (each design
    from a free initial equilibrium); the co-design v0 lies between the largest grid point that
    misses the stiffness band and the smallest that holds it."""
    result, _, task = codesign_case
    v_opt = result.design["hpa_volume"]
    v_static = static_minimum_volume(JointParameters(), 10.0, "fixed_pressure", 0.01)
    grid = [float(v_static * f) for f in (0.98, 0.995, 1.002, 1.006, 1.01, 1.02)]
    met = _sweep(task, grid, tmp_path)
    feasible = [v for v in grid if met[v]]
    infeasible = [v for v in grid if not met[v]]
    assert feasible and infeasible, met
    assert max(infeasible) < min(feasible), f"feasibility is not monotone in v0: {met}"
    assert max(infeasible) < v_opt <= min(feasible), (v_opt, met)
    assert v_opt > v_static  # the move and the load cost more than holding still, unloaded


def _sweep(task: Path, grid: list[float], out: Path) -> dict[float, bool]:
    study = {
        "name": "codesign_sweep",
        "designs": {"sweep": {"hpa_volume": grid, "precharge_pressure": [P0]}},
        "task": {"file": str(task)},
    }
    rows = run_study(
        _write(out / "study.yaml", study), out / "study", "serial", log=lambda *_: None
    )
    return {r["design"]["hpa_volume"]: r["figures"]["task_targets_met"] for r in rows}


def test_codesign_is_the_minimum_to_two_parts_in_ten_thousand(codesign_case, tmp_path):
    """(a, tight) The same task at v0* (1 − 5e-4), v0* (1 − 2e-4) cannot hold the band; at
    v0* (1 + 2e-4), v0* (1 + 5e-4) it can: the co-design answer is the smallest feasible v0
    to 2e-4, far finer than any catalogue (the regularisation's pull is ~2e-6, codesign.py)."""
    result, _, task = codesign_case
    v_opt = result.design["hpa_volume"]
    grid = [float(v_opt * (1 + f)) for f in (-5e-4, -2e-4, 2e-4, 5e-4)]
    met = _sweep(task, grid, tmp_path)
    assert [met[v] for v in grid] == [False, False, True, True], met


def test_codesign_trajectory_holds_all_limits_when_resimulated(codesign_case):
    """(c) The exported table of the optimal design, re-simulated by the independent RK4 of
    verify.py with the optimal parameters, agrees, and every limit — resolved for the optimal
    v0 (v_max = v0 binds) — holds at every row."""
    result, case_dir, _ = codesign_case
    assert result.status == "optimal", result.reason
    meta = json.loads((case_dir / "metadata.json").read_text())
    assert meta["valid"] and meta["design"]["hpa_volume"] == pytest.approx(
        result.design["hpa_volume"], rel=1e-12
    )
    assert meta["initial_equilibrium"].startswith("free")
    assert meta["preload_force"] == pytest.approx(
        (result.table["F1"][0] + result.table["F2"][0]) / 2, rel=1e-12
    )
    params = JointParameters(**meta["parameters"])
    assert params.hpa_volume == pytest.approx(result.design["hpa_volume"], rel=1e-12)
    assert params.precharge_pressure == pytest.approx(P0, rel=1e-12)
    with open(case_dir / "trajectory.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    table = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    model, tol = JointModel(), Tolerances()
    errors = resimulation_errors(model, table, params, result.ocp.kind.tau_ext)
    assert resimulation_ok(errors, params, tol), errors
    states = resimulate(model, table, params, result.ocp.kind.tau_ext)
    resim = model.evaluate_outputs(
        states,
        np.vstack([table[c] for c in ("q11", "q12", "q21", "q22")]),
        np.atleast_2d(table["tau_ext"]),
        params.vector(),
    )
    for source in (table, {**table, **resim}):
        violations = limit_violations(source, Limits(flow_max=3.3333333e-5), params)
        assert limits_hold(violations, Limits(flow_max=3.3333333e-5), params, tol), violations
    gas = np.vstack([table[c] for c in ("v11", "v12", "v21", "v22")])
    assert gas.max() == pytest.approx(params.hpa_volume, rel=1e-6)  # the soft end binds
    k_err = table["K_joint"] / 10.0 - 1
    assert np.abs(k_err).max() <= 0.01 * (1 + 1e-6)


@pytest.mark.parametrize("precharge", ["fixed_pressure", "fixed_gas_constant"])
@pytest.mark.parametrize("tau_ext", [0.0, 0.5])
def test_static_hold_is_the_closed_form(precharge, tau_ext):
    """(b) Holding θ = 2.2 rad at 10 N m/rad: the softest state has the low-pressure chambers at
    v_max = v0, so v0* solves K_joint,min(v0) = K (1 + tol) with the actuator forces that
    balance τ_ext (codesign.py); checked for P0 kept and for C kept."""
    params = JointParameters()
    kind = PointToPoint(
        kind="point_to_point",
        duration=0.2,
        theta_start=2.2,
        theta_end=2.2,
        stiffness=10.0,
        tau_ext=tau_ext,
    )
    settings = CodesignSettings(hpa_volume={"min": 5e-5, "max": 1e-3}, precharge=precharge)
    ocp = JointOcp(kind, params, Limits(), TranscriptionSettings(intervals=10), codesign=settings)
    sol, _ = ocp.solve(ocp.build())
    assert sol.success, sol.status
    forces = static_forces(params, 2.2, tau_ext, tension_min=0.0)
    expected = static_minimum_volume(params, 10.0, precharge, 0.01, forces)
    assert sol.design[0] == pytest.approx(expected, rel=1e-6)
    if tau_ext:  # the load's force imbalance needs a larger accumulator than holding unloaded
        assert expected > static_minimum_volume(params, 10.0, precharge, 0.01) * 1.003


def test_free_precharge_goes_to_its_lower_bound():
    """With P0 a decision too, the softest state K = 4 r² P0 S² / v0 favours the lowest P0:
    the optimum is P0 = min and v0 the closed form at that P0."""
    params = JointParameters()
    kind = PointToPoint(
        kind="point_to_point", duration=0.2, theta_start=1.8, theta_end=1.8, stiffness=10.0
    )
    settings = CodesignSettings(
        hpa_volume={"min": 5e-5, "max": 1e-3}, precharge={"min": 1e6, "max": 4e6}
    )
    ocp = JointOcp(kind, params, Limits(), TranscriptionSettings(intervals=10), codesign=settings)
    sol, _ = ocp.solve(ocp.build())
    assert sol.success, sol.status
    v0, p0 = sol.design
    assert p0 == pytest.approx(1e6, rel=1e-6)
    at_min = params.with_values(gas_constant=1e6 * params.hpa_volume)
    assert v0 == pytest.approx(static_minimum_volume(at_min, 10.0, "fixed_pressure", 0.01), 1e-6)


def test_a_design_box_too_small_is_reported_failed_not_exported_valid(tmp_path, capsys):
    """No v0 up to 0.1 L holds 10 N m/rad (that needs 0.257 L): the solve fails, the case is
    written marked invalid (table, metadata, summary, figures), and the CLI exits 1."""
    data = copy.deepcopy(TASK)
    data["codesign"]["hpa_volume"] = {"min": 5e-5, "max": 1e-4}
    task = _write(tmp_path / "small.yaml", data)
    code = cli.main(["solve", str(task), "--out", str(tmp_path / "out")])
    assert code == cli.EXIT_FAILED_CASES
    assert (tmp_path / "out" / "codesign.png").stat().st_size > 0  # the failure marked there
    meta = json.loads((tmp_path / "out" / "case" / "metadata.json").read_text())
    assert meta["status"] == "solver_failed" and meta["valid"] is False
    with open(tmp_path / "out" / "summary.csv", newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    assert row["valid"] == "False" and row["status"] == "solver_failed"
    assert "not valid" in capsys.readouterr().err


def _bad(**changes) -> dict:
    data = copy.deepcopy(TASK)
    for dotted, value in changes.items():
        node = data
        *keys, last = dotted.split("__")
        for key in keys:
            node = node.setdefault(key, {})
        node[last] = value
    return data


@pytest.mark.parametrize(
    ("changes", "where", "says"),
    [
        (
            {"codesign__hpa_volume": {"min": 5e-4, "max": 1e-4}},
            "codesign.hpa_volume",
            "must be < max",
        ),
        (
            {"codesign__hpa_volume": {"min": 5e-5, "max": 1e-3, "guess": 2e-3}},
            "codesign.hpa_volume",
            "within [min, max]",
        ),
        (
            {"codesign__hpa_volume": {"min": -1.0, "max": 1e-3}},
            "codesign.hpa_volume.min",
            "greater than 0",
        ),
        ({"codesign__precharge": "fixed"}, "codesign.precharge", "fixed_pressure"),
        ({"codesign__weight": 2.0}, "codesign.weight", "unknown key"),
        (
            {"codesign": {"precharge": "fixed_pressure"}},
            "codesign",
            "at least one design variable",
        ),
        (
            {"codesign__pulley_radius": {"min": 0.06, "max": 0.03}},
            "codesign.pulley_radius",
            "must be < max",
        ),
        (
            {"codesign__piston_area": {"min": 0.0, "max": 5e-4}},
            "codesign.piston_area.min",
            "greater than 0",
        ),
        (
            {"codesign__piston_area": {"min": 2e-4, "max": 5e-4, "guess": 1e-4}},
            "codesign.piston_area",
            "within [min, max]",
        ),
        ({"codesign__pulley_radius": 0.04}, "codesign.pulley_radius", "valid dictionary"),
        ({"limits__gas_volume_min": 5e-5}, "limits.gas_volume_min", "follow the designed v0"),
        ({"problem__initial": {"stiffness": 10.0}}, "problem.initial.stiffness", "unset"),
        (
            {
                "problem": {
                    "kind": "minimum_time",
                    "theta_start": 1.6,
                    "theta_end": 2.0,
                    "stiffness_start": 10.0,
                    "stiffness_end": 10.0,
                }
            },
            "problem.kind",
            "fixed horizon",
        ),
    ],
)
def test_bad_codesign_input_is_a_clear_spec_error(tmp_path, changes, where, says):
    """(d) Each mistake names the file, the field and what was expected; the CLI exits 2
    and writes nothing."""
    path = _write(tmp_path / "bad.yaml", _bad(**changes))
    with pytest.raises(SpecError) as info:
        load(path)
    assert info.value.file == str(path)
    assert info.value.path == where, str(info.value)
    assert says in info.value.message, str(info.value)
    out = tmp_path / "out"
    assert cli.main(["solve", str(path), "--out", str(out)]) == cli.EXIT_BAD_INPUT
    assert not out.exists()


def test_a_free_initial_equilibrium_takes_no_fixed_stiffness(tmp_path):
    data = copy.deepcopy(TASK)
    del data["codesign"]
    data["problem"]["initial"] = {"free": True, "preload_force": 2.0}
    with pytest.raises(SpecError) as info:
        load(_write(tmp_path / "bad.yaml", data))
    assert info.value.path == "problem.initial"
    assert "takes no preload_force" in info.value.message


def test_problem_file_validates(capsys):
    assert cli.main(["validate", str(PROBLEMS / "hpa_codesign.yaml")]) == cli.EXIT_OK
    assert "co-design of hpa_volume" in capsys.readouterr().out
    batch = load(PROBLEMS / "hpa_codesign.yaml")
    assert [c.ocp.codesign.mode for c in batch.cases][-2:] == [
        "fixed_gas_constant",
        "free_pressure",
    ]
    assert all(c.ocp.free_initial for c in batch.cases)


#: Design variables beside v0 (issue 14, item 4): bounds, and a sweep that starts at the lower
#: bound (where the optimum lies, see the test) and ends at Table I's value.
EXTRA_DESIGNS = {
    "pulley_radius": ({"min": 0.03, "max": 0.06}, [0.03, 0.035, 0.04, 0.0477]),
    "piston_area": ({"min": 2e-4, "max": 5e-4}, [2e-4, 2.5e-4, 3e-4, 3.776e-4]),
}


def _point_to_point(**initial) -> PointToPoint:
    """TASK's move and stiffness hold (a 20 ms grid keeps the sweep quick)."""
    return PointToPoint(**TASK["problem"], initial=initial)


@pytest.mark.parametrize("name", sorted(EXTRA_DESIGNS))
def test_codesign_of_radius_or_area_matches_a_sweep(name):
    """v0 and r (or S) free against a sweep over fixed r (or S), each point the co-design of v0
    alone: the joint's stiffness grows with (r S)² (codesign.py), so the smallest HPA comes
    with the smallest lever and piston. The co-design's objective is no more than the best
    sweep point's, its r (S) lies between that point's neighbours (here: at the lower bound,
    the first point), and its v0 is the sweep's v0 there."""
    bounds, grid = EXTRA_DESIGNS[name]
    params, lim = JointParameters(), Limits(flow_max=3.3333333e-5)
    ts = TranscriptionSettings(step=0.02)
    v_box = TASK["codesign"]["hpa_volume"]

    def solve(p, settings):
        ocp = JointOcp(_point_to_point(), p, lim, ts, codesign=settings)
        sol, _ = ocp.solve(ocp.build())
        assert sol.success, (name, sol.status)
        return sol

    best = solve(params, CodesignSettings(hpa_volume=v_box, **{name: bounds}))
    v_opt, x_opt = best.design
    sweep = [
        solve(params.with_values(**{name: g}), CodesignSettings(hpa_volume=v_box)) for g in grid
    ]
    objective = [s.objective for s in sweep]
    i = int(np.argmin(objective))
    assert best.objective <= objective[i] * (1 + 1e-6), (best.objective, objective)
    assert grid[max(i - 1, 0)] * (1 - 1e-6) <= x_opt <= grid[min(i + 1, len(grid) - 1)], x_opt
    assert np.all(np.diff(objective) > 0), objective  # a smaller r (S) needs a smaller HPA
    assert x_opt == pytest.approx(bounds["min"], rel=1e-6)
    assert v_opt == pytest.approx(sweep[i].design[0], rel=1e-5)
    at = params.with_values(**{name: x_opt})
    assert v_opt > static_minimum_volume(at, 10.0, "fixed_pressure", 0.01)


def test_a_fixed_hpa_with_a_free_radius_is_exported_with_its_design(tmp_path):
    """v0 kept (no `hpa_volume`), r free: no volume cost, the design minimises the flow effort,
    and a smaller r moves less oil for the same swing: r goes to its lower bound. The case is
    valid (re-simulated) at that radius, and the summary row and metadata carry it; structures
    with different design variables do not share a solver."""
    data = copy.deepcopy(TASK)
    data["codesign"] = {"pulley_radius": {"min": 0.02, "max": 0.045}}
    report = run_batch(load(_write(tmp_path / "r.yaml", data)), tmp_path / "out", plots=False)
    (result,) = report.results
    assert result.status == "optimal" and result.valid, result.reason
    r_opt = result.design["pulley_radius"]
    assert r_opt == pytest.approx(0.02, rel=1e-6)
    assert result.design["at_bounds"] == ["pulley_radius_min"]
    assert result.design["variables"] == ["pulley_radius"]
    assert result.design["hpa_volume"] == JointParameters().hpa_volume
    meta = json.loads((tmp_path / "out" / "case" / "metadata.json").read_text())
    assert meta["parameters"]["pulley_radius"] == pytest.approx(r_opt, rel=1e-12)
    with open(tmp_path / "out" / "summary.csv", newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    assert float(row["design_pulley_radius"]) == pytest.approx(r_opt, rel=1e-6)
    # a sweep of fixed radii (ordinary problems from a free initial equilibrium) is best at the
    # same bound; its objectives are not compared with the co-design's: at a fixed design the
    # trajectory problem has local optima (which chambers hold the stiffness) some 4 % apart
    swept = []
    for r in (0.02, 0.025, 0.03):
        ocp = JointOcp(
            _point_to_point(free=True),
            JointParameters(pulley_radius=r),
            Limits(flow_max=3.3333333e-5),
            TranscriptionSettings(step=0.01),
        )
        sol, _ = ocp.solve(ocp.build())
        assert sol.success, (r, sol.status)
        swept.append(sol.objective)
    assert np.argmin(swept) == 0 and np.all(np.diff(swept) > 0), swept
    kind = _point_to_point()
    keys = {
        JointOcp(kind, codesign=CodesignSettings(**cd)).structure_key()
        for cd in (
            {"pulley_radius": {"min": 0.01, "max": 0.045}},
            {"piston_area": {"min": 2e-4, "max": 5e-4}},
            {"hpa_volume": {"min": 5e-5, "max": 1e-3}},
            {
                "hpa_volume": {"min": 5e-5, "max": 1e-3},
                "pulley_radius": {"min": 0.01, "max": 0.045},
            },
        )
    }
    assert len(keys) == 4
