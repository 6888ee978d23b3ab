"""From a collocation solution to a reference table, its figures of merit and its verdict.

A case's status is one of
  optimal          solved, every limit holds, the re-simulation agrees, targets met
  target_missed    solved, valid and verified, but the stiffness target is not held within its
                   tolerance (the table is the best the joint can do; the miss is reported)
  solver_failed    the NLP solver did not converge
  limits_violated  solved, but a row leaves a limit beyond tolerance
  unverified       solved, but the independent re-simulation disagrees beyond tolerance
Only the first two are valid references.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bmvsa_ocp.excursions import limit_excursions, margin
from bmvsa_ocp.ocp.collocation import CollocationSolution, OcpData
from bmvsa_ocp.ocp.problems import JointOcp
from bmvsa_ocp.verify import (
    INPUT_COLUMNS,
    Tolerances,
    gas_volume_margin,
    limit_violations,
    limits_hold,
    resimulation_errors,
    resimulation_ok,
    stroke_margin,
)

VALID_STATUSES = ("optimal", "target_missed")

#: Units of the columns a table adds to its model's (`JointModel.column_units`).
TIME_AND_REFERENCE_UNITS = {"t": "s", "theta_ref": "rad", "K_joint_ref": "N m/rad"}


def column_units(model) -> dict[str, str]:
    """Unit of every column of a table of `model`, written into metadata.json."""
    return {**TIME_AND_REFERENCE_UNITS, **model.column_units()}


#: The columns that θ_ref and K_joint_ref refer to, per objective (`JointOcp.kind.objective`).
TRACKED_COLUMNS = {"position": ("theta", "K_joint"), "equilibrium": ("theta_eq", "K_joint_eq")}


def trajectory_table(ocp: JointOcp, model, sol: CollocationSolution) -> dict[str, np.ndarray]:
    """Columns of docs/outputs.md#trajectory-tables at the boundary times; the last row repeats the
    last input."""
    t = sol.times
    U = np.hstack([sol.inputs, sol.inputs[:, -1:]])
    D = ocp.disturbance(t)
    y = model.evaluate_outputs(sol.states, U, D, ocp.params.vector())
    table = {"t": t}
    table.update({n: sol.states[i] for i, n in enumerate(model.state_names)})
    table.update({n: U[i] for i, n in enumerate(model.input_names)})
    table.update({n: y[n] for n in model.table_outputs})
    ref = ocp.reference(t)
    table["theta_ref"], table["K_joint_ref"] = ref[0], ref[1]
    return table


def figures_of_merit(ocp: JointOcp, table: dict, sol: CollocationSolution) -> dict[str, float]:
    """Tracking errors, margins to every limit, effort: one summary row."""
    lim, v0 = ocp.limits, ocp.params.hpa_volume
    q = np.vstack([table[c] for c in INPUT_COLUMNS])
    angle, stiffness = TRACKED_COLUMNS[ocp.kind.objective]
    # stiffness is held along the path (tracking, point to point) or only reached (minimum time)
    k_err = table[stiffness] / table["K_joint_ref"] - 1
    if ocp.free_time:
        k_err = k_err[-1:]
    th_err = table[angle] - table["theta_ref"]
    h = np.diff(table["t"])
    return {
        "duration": float(sol.duration),
        "theta_final_error": float(abs(th_err[-1])),
        "theta_rms_error": float(np.sqrt(np.mean(th_err**2))),
        "theta_max_error": float(np.max(np.abs(th_err))),
        "stiffness_target_start": float(table["K_joint_ref"][0]),
        "stiffness_target_end": float(table["K_joint_ref"][-1]),
        "stiffness_rms_rel_error": float(np.sqrt(np.mean(k_err**2))),
        "stiffness_max_rel_error": float(np.max(np.abs(k_err))),
        "stiffness_min": float(table[stiffness].min()),
        "stiffness_max": float(table[stiffness].max()),
        "gas_volume_margin_min": gas_volume_margin(table, lim),
        "gas_volume_margin_rel": gas_volume_margin(table, lim) / v0,
        "stroke_margin_min": stroke_margin(table, lim),
        "tension_min": float(min(table["T1"].min(), table["T2"].min())),
        "pressure_peak": float(max(table[c].max() for c in ("P11", "P12", "P21", "P22"))),
        "flow_peak_ratio": float(np.abs(q).max() / lim.flow_max),
        "oil_moved": float(np.sum(np.abs(q[:, :-1]) * h)),
        "objective": sol.objective,
        "iterations": sol.iterations,
        "solve_time": sol.wall_time,
    }


#: Figures of the kinds beyond the paper (summary columns after `runner.SUMMARY_METRICS`).
KIND_METRICS = {
    "max_velocity": ("release_speed", "stiffness_level", "stiffness_eq_variation"),
    "periodic": ("periodicity_error", "stiffness_level", "stiffness_eq_variation"),
    "phases": ("release_speed",),
}


def kind_metrics(ocp: JointOcp, model, table: dict) -> dict[str, float]:
    """`KIND_METRICS` of the problem's kind: release_speed [rad/s] — θ̇(T) counted towards
    θ_release; stiffness_level [N m/rad] — K_joint_eq at t = 0; stiffness_eq_variation — the
    largest |K_joint_eq / K_joint_eq(0) − 1| over the table (≈ 0 under `constant`);
    periodicity_error — the largest |x(T) − x(0)| over the states, each over its scale."""
    names = KIND_METRICS.get(ocp.kind.kind, ())
    if not names:
        return {}
    k_eq = np.asarray(table["K_joint_eq"], dtype=float)
    X = np.vstack([table[c] for c in model.state_names])
    scale = np.asarray(model.state_scale, dtype=float)
    values = {
        "release_speed": lambda: float(getattr(ocp.kind, "direction", 1.0) * table["omega"][-1]),
        "stiffness_level": lambda: float(k_eq[0]),
        "stiffness_eq_variation": lambda: float(np.max(np.abs(k_eq / k_eq[0] - 1))),
        "periodicity_error": lambda: float(np.max(np.abs(X[:, -1] - X[:, 0]) / scale)),
    }
    return {n: values[n]() for n in names}


def active_limits(ocp: JointOcp, table: dict, rel: float = 1e-4) -> list[str]:
    """Limits that bind somewhere (margin below `rel` of the limit's scale; the flows applied,
    `excursions.limit_excursions`)."""
    lim, v0 = ocp.limits, ocp.params.hpa_volume
    gas, stroke = ("gas_volume_min", "gas_volume_max"), ("stroke_min", "stroke_max")
    exc = limit_excursions(table, lim, (*gas, *stroke, "flow_max", "tension_min"))
    checks = {
        "gas_volume_min": margin(exc, "gas_volume_min") < rel * v0,
        "gas_volume_max": margin(exc, "gas_volume_max") < rel * v0,
        "stroke": margin(exc, *stroke) < rel * 0.1,
        "flow_max": margin(exc, "flow_max") < rel * lim.flow_max,
        "tension_min": margin(exc, "tension_min") < rel * 10,
    }
    return [k for k, hit in checks.items() if hit]


@dataclass
class OcpResult:
    """A solved case: its table, figures, checks and verdict."""

    name: str
    ocp: JointOcp
    solution: CollocationSolution
    data: OcpData
    table: dict[str, np.ndarray]
    metrics: dict[str, float]
    violations: dict[str, float]
    resim_errors: dict[str, float]
    active: list[str]
    status: str
    reason: str
    tolerances: Tolerances = field(default_factory=Tolerances)
    warm_started: bool = False
    design: dict | None = None  # co-design only: the optimal design (`codesign.design_report`)
    refinement: object | None = None  # `refine.RefinementRecord` (the runner's solves)

    @property
    def valid(self) -> bool:
        """Whether the table is a valid reference (`optimal` or `target_missed`)."""
        return self.status in VALID_STATUSES


def evaluate(
    name: str,
    ocp: JointOcp,
    model,
    sol: CollocationSolution,
    data: OcpData,
    tol: Tolerances | None = None,
    warm_started: bool = False,
) -> OcpResult:
    """Table, metrics, limit check, re-simulation and the case's status."""
    tol = tol or Tolerances()
    table = trajectory_table(ocp, model, sol)
    metrics = {**figures_of_merit(ocp, table, sol), **kind_metrics(ocp, model, table)}
    violations = limit_violations(table, ocp.limits, ocp.params)
    resim = resimulation_errors(model, table, ocp.params, ocp.kind.tau_ext)
    status, reason = _verdict(ocp, sol, metrics, violations, resim, tol)
    return OcpResult(
        name,
        ocp,
        sol,
        data,
        table,
        metrics,
        violations,
        resim,
        active_limits(ocp, table),
        status,
        reason,
        tol,
        warm_started,
    )


def _verdict(ocp, sol, metrics, violations, resim, tol) -> tuple[str, str]:
    if not sol.success:
        return "solver_failed", f"solver status {sol.status} after {sol.iterations} iterations"
    if not limits_hold(violations, ocp.limits, ocp.params, tol):
        worst = {k: v for k, v in violations.items() if v > 0}
        return "limits_violated", f"limits exceeded: {worst}"
    if not resimulation_ok(resim, ocp.params, tol):
        return "unverified", f"re-simulation disagrees: {resim}"
    band = ocp.stiffness_tolerance()
    if band is not None and metrics["stiffness_max_rel_error"] > band * (1 + 1e-3) + 1e-6:
        miss = metrics["stiffness_max_rel_error"]
        return "target_missed", (
            f"stiffness held within {100 * miss:.3g} % of its target, tolerance {100 * band:.3g} %"
        )
    return "optimal", ""
