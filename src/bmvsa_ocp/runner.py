"""Solve every case of a loaded problem file and write its reference tables.

Cases with the same structure share one built solver; each is warm-started from the previous
case of that structure (its neighbour in the batch) and, should the warm start fail, solved
again from the forward-simulation guess. Every case is written — valid or not, marked so — and
the summary comes last. A co-design case (a `codesign` section) is verified at the design it
found: the table, the limits (v_min = v0/4 of that v0, …) and the re-simulation all use the
optimal parameters, and its summary row and metadata carry the design.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from bmvsa_ocp import __version__
from bmvsa_ocp.export import atomic_directory, atomic_file, write_json, write_summary, write_table
from bmvsa_ocp.ocp.codesign import design_report
from bmvsa_ocp.ocp.refine import refine
from bmvsa_ocp.ocp.result import KIND_METRICS, OcpResult, column_units, evaluate
from bmvsa_ocp.ocp.stiffness_modes import compare_modes, improves, worse_than_constant
from bmvsa_ocp.provenance import check_output_folder, provenance_key
from bmvsa_ocp.spec import Batch, Case

SUMMARY_METRICS = (
    "duration",
    "theta_final_error",
    "theta_rms_error",
    "stiffness_target_start",
    "stiffness_target_end",
    "stiffness_max_rel_error",
    "stiffness_rms_rel_error",
    "stiffness_min",
    "stiffness_max",
    "gas_volume_margin_min",
    "gas_volume_margin_rel",
    "stroke_margin_min",
    "tension_min",
    "pressure_peak",
    "flow_peak_ratio",
    "oil_moved",
    "objective",
    "iterations",
    "solve_time",
)
#: Co-design columns of the summary (prefixed `design_`); τ_th only where it is a decision
#: variable (`codesign.design_report`).
DESIGN_COLUMNS = (
    "hpa_volume",
    "precharge_pressure",
    "gas_constant",
    "piston_area",
    "pulley_radius",
    "thermal_time_constant",
    "total_hpa_volume",
    "at_bounds",
)


@dataclass
class BatchReport:
    """What a batch run produced."""

    out_dir: Path
    results: list[OcpResult]
    rows: list[dict]
    wall_time: float
    build_time: float = 0.0
    failures: list[str] = field(default_factory=list)

    @property
    def all_valid(self) -> bool:
        """Whether every case is a valid reference."""
        return not self.failures


class Solver:
    """Built transcriptions by structure, and the last solution of each (for warm starts)."""

    def __init__(self) -> None:
        self._built: dict = {}
        self._last: dict = {}
        self.build_time = 0.0

    def transcription(self, case: Case, intervals: int | None = None, ipopt: dict | None = None):
        """The built transcription for the case's structure (built on first use) and its key;
        with `intervals`, that of a variable mesh of so many intervals (mesh refinement), and
        `ipopt`, further solver options (the refined meshes' warm starts)."""
        key = case.ocp.structure_key(intervals) + tuple(sorted((ipopt or {}).items()))
        if key not in self._built:
            t0 = time.perf_counter()
            self._built[key] = case.ocp.build(ipopt, intervals=intervals)
            self.build_time += time.perf_counter() - t0
        return key, self._built[key]

    def solve(self, case: Case, warm_start: bool = True, start=None) -> OcpResult:
        """Solve one case, warm-started from the last solution of the same structure (again from the
        guess if that fails), evaluate it and, where the re-simulation disagrees, refine its mesh
        (`ocp/refine.py`, `transcription.refine`); `start`, a solution of another case on a grid
        of the same size, replaces the warm start (on a solver built with `WARM_START_IPOPT`)."""
        key, dc = self.transcription(case, ipopt=WARM_START_IPOPT if start is not None else None)
        warm = start if start is not None else (self._last.get(key) if warm_start else None)
        sol, data = case.ocp.solve(dc, warm)
        used_warm = warm is not None
        if used_warm and not sol.success:  # a bad neighbour: start again from the guess
            sol, data = case.ocp.solve(dc, None)
            used_warm = False
        if sol.success:
            self._last[key] = sol
        return refine(self, case, self.evaluate(case, sol, data, used_warm))

    def evaluate(self, case: Case, sol, data, warm_started: bool) -> OcpResult:
        """A solution of the case evaluated (`ocp.result.evaluate`): under co-design at the
        design it found, from the initial state it chose if that was free."""
        ocp = case.ocp.at_solution(sol)  # itself, or the fixed problem of the design found
        if case.ocp.free_initial:
            data = replace(data, x_init=sol.states[:, 0])  # the initial state it chose
        result = evaluate(case.name, ocp, case.ocp.model, sol, data, warm_started=warm_started)
        if case.ocp.codesign is not None:
            result.design = design_report(case.ocp.codesign, ocp.params)
        return result


def summary_row(result: OcpResult, case: Case) -> dict:
    """The case's row of summary.csv: status, swept values, figures of merit, limits, re-simulation
    errors."""
    row = {"case": result.name, "status": result.status, "valid": result.valid}
    row.update(case.overrides)
    if result.design is not None:
        row.update({f"design_{k}": result.design[k] for k in DESIGN_COLUMNS if k in result.design})
    row.update({k: result.metrics[k] for k in SUMMARY_METRICS})
    row.update({k: result.metrics[k] for k in KIND_METRICS.get(result.ocp.kind.kind, ())})
    row["active_limits"] = result.active
    row.update({f"violation_{k}": v for k, v in result.violations.items()})
    row.update(result.resim_errors)
    row["intervals"] = len(result.table["t"]) - 1
    row["refine_rounds"] = refine_rounds(result)
    row["warm_started"] = result.warm_started
    row["reason"] = result.reason
    return row


def refine_rounds(result: OcpResult) -> int:
    """Rounds of mesh refinement the case's table took (0: the file's grid)."""
    record = result.refinement
    return 0 if record is None else len(record.rounds) - 1


def case_key(case: Case) -> str:
    """The provenance key of a case: its resolved specification and this package."""
    spec = case.spec.model_dump(mode="json", exclude={"batch", "name", "description", "output"})
    return provenance_key({"case": case.name, "spec": spec})


def metadata(result: OcpResult, case: Case, batch: Batch) -> dict:
    """Everything needed to trust and reproduce one table (docs/outputs.md#metadata)."""
    sol, ocp = result.solution, result.ocp
    units = column_units(ocp.model)
    return {
        "case": result.name,
        "problem": batch.name,
        "source": str(batch.source),
        "package": {"name": "bmvsa-ocp", "version": __version__},
        "status": result.status,
        "valid": result.valid,
        "feasible": result.status not in ("solver_failed", "limits_violated"),
        "reason": result.reason,
        "overrides": case.overrides,
        "provenance": case_key(case),
        "problem_resolved": case.spec.model_dump(mode="json", exclude={"batch"}),
        "parameters": ocp.params.as_dict(),
        "gas_law": ocp.gas_law,
        "components": ocp.components.model_dump(mode="json"),
        "limits": ocp.limits.as_dict(),
        "initial_state": dict(zip(ocp.model.state_names, result.data.x_init.tolist(), strict=True)),
        "initial_equilibrium": "free (chosen by the solver)" if case.ocp.free_initial else "given",
        "preload_force": (
            float(result.table["F1"][0] + result.table["F2"][0]) / 2
            if case.ocp.free_initial
            else ocp.preload_force()
        ),
        "transcription": {
            **ocp.transcription.model_dump(),
            "controls": "piecewise constant: row k holds q on [t_k, t_k+1); the last row repeats",
            "intervals_solved": len(result.table["t"]) - 1,
            "mesh": "refined" if refine_rounds(result) else "uniform",
        },
        "solver": {
            "name": ocp.transcription.solver,
            "status": sol.status,
            "success": sol.success,
            "iterations": sol.iterations,
            "wall_time": sol.wall_time,
            "objective": sol.objective,
            "warm_started": result.warm_started,
        },
        **({"design": result.design} if result.design is not None else {}),
        **({"phases": ocp.phase_report(sol)} if hasattr(ocp, "phase_report") else {}),
        "metrics": result.metrics,
        "active_limits": result.active,
        "limit_violations": result.violations,
        "resimulation": {
            "integrator": "RK4, substeps of at most 50 µs (bmvsa_ocp.verify)",
            **result.resim_errors,
        },
        "refinement": None if result.refinement is None else result.refinement.as_dict(),
        "tolerances": result.tolerances.__dict__,
        "units": {k: units[k] for k in result.table},
    }


def write_case(out_dir: Path, result: OcpResult, case: Case, batch: Batch, plots: bool) -> None:
    """Write one case directory atomically: trajectory.csv, metadata.json and, optionally,
    plots.png."""
    with atomic_directory(out_dir / result.name) as tmp:
        with atomic_file(tmp / "trajectory.csv") as handle:
            write_table(handle, result.table)
        with atomic_file(tmp / "metadata.json") as handle:
            write_json(handle, metadata(result, case, batch))
        if plots:
            from bmvsa_ocp.plots import plot_case

            label = "VALID" if result.valid else "NOT A VALID REFERENCE"
            title = f"{batch.name} / {result.name}: {result.status} ({label}) {result.reason}"
            plot_case(result.table, result.ocp.limits, tmp / "plots.png", title[:160])


def progress_bar(console: Console, counter: str = "{task.completed}/{task.total}") -> Progress:
    """The progress bar of `solve` and `simulate`: description, bar, `counter`, time elapsed and
    ETA; shown only on a terminal (a log or a pipe gets none)."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn(counter),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
        disable=not console.is_terminal,
    )


#: IPOPT options of a solve started from another case's solution: start at that point (small
#: barrier, no push into the interior), so that the solve does not wander off to another
#: local optimum (measured on problems/vsa_hammer.yaml: 30.75 rad/s with the default options
#: from the 37.14 rad/s of the best fixed level, 37.14 with these).
WARM_START_IPOPT = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-6,
    "mu_strategy": "monotone",
    "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
}


def run_batch(
    batch: Batch,
    out_dir: Path,
    plots: bool = True,
    console: Console | None = None,
    warm_start: bool = True,
    force: bool = False,
) -> BatchReport:
    """Solve, verify and write every case; then the summary (and a sweep plot). The output
    folder is replaced as a whole when the batch is complete (`provenance`): no case of an
    earlier run is left beside the new ones, an interrupted run leaves the old folder as it
    was; a folder that is not a bmvsa-ocp output is refused unless `force`."""
    console = console or Console(stderr=True)
    out_dir = Path(out_dir)
    check_output_folder(out_dir, force)
    solver = Solver()
    results, rows, failures = [], [], []
    t0 = time.perf_counter()
    with atomic_directory(out_dir) as tmp, progress_bar(console) as progress:
        task = progress.add_task(batch.name, total=len(batch.cases))
        for case in batch.cases:
            results.append(solver.solve(case, warm_start))
            progress.advance(task)
        _no_worse_than_constant(solver, batch, results)
        for case, result, extra in zip(
            batch.cases, results, compare_modes(results, batch.cases), strict=True
        ):
            write_case(tmp, result, case, batch, plots)
            rows.append({**summary_row(result, case), **extra})
            if not result.valid:
                failures.append(case.name)
        write_summary(tmp / "summary.csv", rows)
        if plots and any(r.design is not None for r in results):
            _codesign_plot(batch, results, tmp)
        elif plots and batch.spec.batch is not None and batch.spec.batch.sweep:
            _sweep_plot(batch, rows, tmp)
    return BatchReport(
        out_dir, results, rows, time.perf_counter() - t0, solver.build_time, failures
    )


def _no_worse_than_constant(solver: Solver, batch: Batch, results: list[OcpResult]) -> None:
    """Solve again, from its group's best constant solution, every variable-stiffness case
    that came out worse (`stiffness_modes.worse_than_constant`); keep the better result."""
    for i, ref in worse_than_constant(results, batch.cases):
        again = solver.solve(batch.cases[i], start=ref.solution)
        if improves(batch.cases[i].ocp.kind.kind, again, results[i]):
            again.reason = (again.reason + f" (started from the {ref.name} solution)").strip()
            results[i] = again


def _sweep_plot(batch: Batch, rows: list[dict], out_dir: Path) -> None:
    from bmvsa_ocp.plots import plot_sweep_summary

    keys = list(batch.spec.batch.sweep)
    numeric = [k for k in keys if all(isinstance(r.get(k), int | float) for r in rows)]
    if not numeric:
        return
    x_key = numeric[0]
    group = next((k for k in keys if k != x_key), None)
    path = out_dir / "summary.png"
    plot_sweep_summary(rows, x_key, group, path, title=f"{batch.name}: {len(rows)} cases")


def _codesign_plot(batch: Batch, results: list[OcpResult], out_dir: Path) -> None:
    """codesign.png: each case's v0* against its lowest stiffness target, and the static
    closed form of every fixed-precharge mode over that range (`static_minimum_volume`)."""
    import numpy as np

    from bmvsa_ocp.ocp.codesign import static_minimum_volume
    from bmvsa_ocp.plots import plot_codesign_summary

    points, curves = [], {}
    k_all = [float(np.min(r.table["K_joint_ref"])) for r in results]
    k = np.linspace(0.8 * min(k_all), 1.25 * max(k_all), 100)
    for case, res in zip(batch.cases, results, strict=True):
        if res.design is None:  # a case of the batch that set `codesign: null`
            continue
        mode = res.design["precharge"]
        points.append(
            {
                "mode": mode,
                "stiffness": float(np.min(res.table["K_joint_ref"])),
                "hpa_volume": res.design["hpa_volume"],
                "precharge_pressure": res.design["precharge_pressure"],
                "valid": res.valid,
            }
        )
        # the closed form is over v0 at the model's S and r: only where v0 alone is designed
        alone = case.ocp.codesign.names == ("hpa_volume",)
        if alone and mode != "free_pressure" and mode not in curves:
            tol = case.ocp.stiffness_tolerance() or 0.0
            v0 = [static_minimum_volume(case.ocp.params, ki, mode, tol) for ki in k]
            curves[mode] = (k, v0)
    path = out_dir / "codesign.png"
    plot_codesign_summary(points, curves, path, title=f"{batch.name}: {len(results)} cases")
