"""results/ never drifts from the code: re-solving the committed problem files gives the
committed tables within the tolerances stated here.

What is re-solved, and how:
- `problems/stiffness_sweep.yaml`, every case, exactly as `bmvsa-ocp solve` runs it (the
  `sweep_dir` fixture of conftest.py: `runner.run_batch`, cases in file order, each warm-started
  from the previous case of the same grid). The whole batch and not only the cases whose
  `trajectory.csv` is committed, because a committed table is the end of that warm-start chain:
  solved alone (cold) the same case is an equally valid optimum that differs from the chain's by
  up to 1.3e-3 q_max in the flows, 2.2e-9 m³ in the oil volumes, 2.8e-5 rad in θ, 1.6e-3 rad/s
  in θ̇ and 1.2e-2 N in the piston forces (measured on stiffness=17.31__duration=1, where the
  gas-volume limit binds and the optimum is flat; the other committed cases agree 10-100 times
  closer). Every column of each committed `trajectory.csv` and every row of `summary.csv`.
- `problems/lugo2019_fig5_fig6.yaml` (the paper's Figs. 5–6): static, closed-form figures, so
  the summary and curves agree to the six significant digits `summary.csv` is written with.
- The static columns of `problems/hpa_sizing.yaml` for all 45 designs, and its task columns for
  the Table I design (one OCP, solved cold as the study does).

Tolerances (TABLE_TOLERANCES, SUMMARY_TOLERANCES) are at least three times that cold-versus-
warm spread (the cold solutions of the committed cases use at most 0.3 of any tolerance), so
they hold for any solver path that reaches the same optimum (another CasADi, MUMPS or BLAS
build); yet each of these changes exceeds them 4 to 400 times (measured on the four committed
cases): doubling the flow or the stiffness weight, +10 % viscous damping or piston mass, +1 %
gas constant, Legendre instead of Radau points, a 1.5 % instead of 1 % stiffness band.
Categorical columns (status, validity, active limits, names, swept values) must match exactly.
Not compared: solver iterations and wall times (solver-path details and timings, never
assertions), and the closed-loop results (their NMPC depends on per-step solver paths;
`bmvsa-ocp simulate` re-verifies each run itself).
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest

from bmvsa_ocp.export import read_table
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.studies import study as study_mod

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
P = JointParameters()
V0 = P.hpa_volume
Q_MAX = Limits().flow_max
_THETA, _OMEGA = 2e-4, 1e-2  # rad, rad/s
_FORCE = 5e-2  # N

#: (relative, absolute) tolerance on every column of trajectory.csv (SI units).
TABLE_TOLERANCES: dict[str, tuple[float, float]] = {
    "t": (1e-11, 1e-12),  # the same grid (12 significant digits are written)
    "theta": (0.0, _THETA),
    "theta_eq": (0.0, _THETA),
    "omega": (0.0, _OMEGA),
    **dict.fromkeys(("va11", "va12", "va21", "va22"), (0.0, 1e-4 * V0)),
    **dict.fromkeys(("q11", "q12", "q21", "q22"), (0.0, 5e-3 * Q_MAX)),
    **dict.fromkeys(("x1", "x2"), (0.0, P.pulley_radius * _THETA)),  # eq. 17
    **dict.fromkeys(("xd1", "xd2"), (0.0, P.pulley_radius * _OMEGA)),
    **dict.fromkeys(("v11", "v12", "v21", "v22"), (0.0, 1e-4 * V0)),
    **dict.fromkeys(("P11", "P12", "P21", "P22"), (1e-4, 0.0)),
    **dict.fromkeys(("F1", "F2", "T1", "T2"), (0.0, _FORCE)),
    "tau": (0.0, P.pulley_radius * _FORCE),  # pressure moment r (F1 − F2)
    "tau_cable": (0.0, P.pulley_radius * _FORCE),  # eq. 18, r (T1 − T2)
    "tau_ext": (1e-11, 1e-12),  # an input of the problem
    **dict.fromkeys(("K1", "K2", "K_joint", "K_joint_eq"), (1e-4, 0.0)),
    **dict.fromkeys(("theta_ref", "K_joint_ref"), (1e-11, 1e-12)),  # inputs
}

_EXACT = (0.0, 0.0)  # categorical, or an input of the problem
#: (relative, absolute) tolerance on every numeric column of a sweep's summary.csv; a column
#: missing here fails the test (new figures need a stated tolerance). None: not compared.
SUMMARY_TOLERANCES: dict[str, tuple[float, float] | None] = {
    "problem.stiffness": _EXACT,
    "problem.duration": _EXACT,
    "duration": _EXACT,
    "theta_final_error": (0.0, _THETA),
    "theta_rms_error": (0.0, _THETA),
    "stiffness_target_start": _EXACT,
    "stiffness_target_end": _EXACT,
    "stiffness_max_rel_error": (0.0, 1e-4),
    "stiffness_rms_rel_error": (0.0, 1e-4),
    "stiffness_min": (1e-4, 0.0),
    "stiffness_max": (1e-4, 0.0),
    "gas_volume_margin_min": (0.0, 1e-4 * V0),
    "gas_volume_margin_rel": (0.0, 1e-4),
    "stroke_margin_min": (0.0, P.pulley_radius * _THETA),
    "tension_min": (0.0, _FORCE),
    "pressure_peak": (1e-4, 0.0),
    "flow_peak_ratio": (0.0, 5e-3),
    "oil_moved": (0.0, 1e-4 * V0),
    "objective": (1e-3, 1e-9),
    "iterations": None,  # the solver's path
    "solve_time": None,  # a timing
    "violation_gas_volume_min": (0.0, 1e-4 * V0),
    "violation_gas_volume_max": (0.0, 1e-4 * V0),
    "violation_stroke_min": (0.0, P.pulley_radius * _THETA),
    "violation_stroke_max": (0.0, P.pulley_radius * _THETA),
    "violation_flow_max": (0.0, 5e-3 * Q_MAX),
    "violation_tension_min": (0.0, _FORCE),
    "violation_pressure_max": (1e-4, 10.0),  # Pa
    "resim_theta_error": (0.0, _THETA),
    "resim_omega_error": (0.0, _OMEGA),
    "resim_oil_error": (0.0, 1e-4 * V0),
    "intervals": _EXACT,  # the grid solved on (the file's, or a refined mesh)
    "refine_rounds": _EXACT,
}
CATEGORICAL = ("case", "status", "valid", "active_limits", "warm_started")
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def read_rows(path: Path) -> list[dict]:
    with open(path, encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))


def assert_close(new: float, ref: float, tol: tuple[float, float], what: str) -> None:
    rtol, atol = tol
    # summary.csv is written with 6 significant digits: allow its rounding on top
    bound = atol + max(rtol, 1e-6) * abs(ref)
    assert abs(new - ref) <= bound, f"{what}: {new!r} vs committed {ref!r} (tolerance {bound:.3g})"


def assert_reason_matches(new: str, ref: str, what: str) -> None:
    """Reasons are sentences with numbers (e.g. 'held within 15.6 %'): same words, numbers
    within 1 % (three significant digits are printed)."""
    assert _NUMBER.sub("#", new) == _NUMBER.sub("#", ref), what
    for a, b in zip(_NUMBER.findall(new), _NUMBER.findall(ref), strict=True):
        assert float(a) == pytest.approx(float(b), rel=1e-2, abs=1e-9), what


def compare_summaries(new_rows: list[dict], ref_rows: list[dict], tolerances: dict) -> None:
    assert [r["case"] for r in new_rows] == [r["case"] for r in ref_rows]
    assert set(new_rows[0]) == set(ref_rows[0]), "summary columns differ"
    for new, ref in zip(new_rows, ref_rows, strict=True):
        for key, value in ref.items():
            what = f"{ref['case']}: {key}"
            if key in CATEGORICAL:
                assert new[key] == value, what
            elif key == "reason":
                assert_reason_matches(new[key], value, what)
            else:
                assert key in tolerances, f"summary column {key!r} has no stated tolerance"
                if tolerances[key] is not None:
                    assert_close(float(new[key]), float(value), tolerances[key], what)


def committed_sweep_tables() -> list[Path]:
    paths = sorted((RESULTS / "stiffness_sweep").glob("*/trajectory.csv"))
    assert paths, "no committed trajectory.csv under results/stiffness_sweep/"
    return paths


@pytest.mark.slow
def test_sweep_tables_match_the_committed_ones(sweep_dir):
    for ref_path in committed_sweep_tables():
        case = ref_path.parent.name
        ref, new = read_table(ref_path), read_table(sweep_dir / case / "trajectory.csv")
        assert list(new) == list(ref), f"{case}: columns differ"
        for col, values in ref.items():
            assert col in TABLE_TOLERANCES, f"column {col!r} has no stated tolerance"
            rtol, atol = TABLE_TOLERANCES[col]
            np.testing.assert_allclose(new[col], values, rtol=rtol, atol=atol, err_msg=case)


@pytest.mark.slow
def test_sweep_summary_matches_the_committed_one(sweep_dir):
    new = read_rows(sweep_dir / "summary.csv")
    ref = read_rows(RESULTS / "stiffness_sweep" / "summary.csv")
    compare_summaries(new, ref, SUMMARY_TOLERANCES)
    # every committed case directory is a case of the problem file, and the reverse
    committed = {p.name for p in (RESULTS / "stiffness_sweep").iterdir() if p.is_dir()}
    assert committed == {r["case"] for r in new}


def static_rows_compare(new_rows: list[dict], ref_rows: list[dict], skip=()) -> None:
    """Closed-form study figures: equal to the digits written (rel 1e-5), booleans exactly."""
    assert [r["design"] for r in new_rows] == [r["design"] for r in ref_rows]
    for new, ref in zip(new_rows, ref_rows, strict=True):
        for key, value in ref.items():
            if key in skip:
                continue
            what = f"{ref['design']}: {key}"
            try:
                expected = float(value)
            except ValueError:
                expected = None
            if key in ("design", "status") or expected is None:  # ids like 7e41230013
                assert new[key] == value, what
            elif np.isnan(expected):
                assert np.isnan(float(new[key])), what
            else:
                assert_close(float(new[key]), expected, (1e-5, 1e-12), what)


def test_fig5_fig6_study_matches_the_committed_one(tmp_path):
    out = tmp_path / "fig5_fig6"
    study_mod.run_study(ROOT / "problems" / "lugo2019_fig5_fig6.yaml", out, "serial", log=str)
    ref_dir = RESULTS / "lugo2019_fig5_fig6"
    for name in ("summary.csv", "curves.csv"):
        new, ref = read_rows(out / name), read_rows(ref_dir / name)
        assert len(new) == len(ref) and set(new[0]) == set(ref[0]), name
        static_rows_compare(new, ref)
    committed = sorted(p.name for p in (ref_dir / "designs").glob("*.json"))
    assert committed == sorted(p.name for p in (out / "designs").glob("*.json"))


def test_hpa_sizing_study_matches_the_committed_one():
    """All designs' static figures; the task OCP for the Table I design only (one solve)."""
    spec, designs = study_mod.load_study(ROOT / "problems" / "hpa_sizing.yaml")
    ref_rows = read_rows(RESULTS / "hpa_sizing" / "summary.csv")
    static_spec = spec.model_copy(update={"task": None}).model_dump_json()
    task_columns = [k for k in ref_rows[0] if k.startswith("task_")]
    new_rows = []
    for design in designs:
        res = study_mod.evaluate_design(static_spec, design)
        row = {"design": study_mod.design_id(design), "status": res["status"], **design}
        new_rows.append({k: _cell(v) for k, v in {**row, **res["figures"]}.items()})
    static_rows_compare(new_rows, ref_rows, skip=task_columns)
    table_one = {"hpa_volume": P.hpa_volume, "precharge_pressure": 2.0e6, "piston_area": 3.776e-4}
    assert table_one in designs
    res = study_mod.evaluate_design(spec.model_dump_json(), table_one)
    ref = next(r for r in ref_rows if r["design"] == study_mod.design_id(table_one))
    task_tolerances = {
        "task_cases": _EXACT,
        "task_stiffness_miss_max": (0.0, 1e-4),
        "task_theta_rms_max": (0.0, _THETA),
        "task_pressure_peak": (1e-4, 0.0),
        "task_oil_moved": (0.0, 1e-4 * V0),
        "task_flow_peak_ratio": (0.0, 5e-3),
        "task_solve_time": None,
    }
    for key in task_columns:
        new = res["figures"][key]
        if isinstance(new, bool):
            assert str(new) == ref[key], key
        else:
            assert key in task_tolerances, f"task column {key!r} has no stated tolerance"
            if task_tolerances[key] is not None:
                assert_close(float(new), float(ref[key]), task_tolerances[key], key)


def _cell(value) -> str:
    """As `export.write_summary` writes a cell."""
    from bmvsa_ocp.export import _cell as cell

    return str(cell(value))
