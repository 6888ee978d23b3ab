"""Run a simulation file: every controller in closed loop, checked, written, compared.

Per controller: the log table (trajectory.csv, docs/outputs.md#trajectory-tables columns +
controller timing and signals), metadata.json (scenario as resolved, plant and model parameters,
limit monitor, re-simulation errors, figures of merit, injected faults), written atomically like
OCP tables. Then the comparison figures and the reproduction report (`sim/report.py`).

metadata.json's `faults` lists every fault of `scenario.faults` with its spec, `time`, whether
the run reached it (`injected`), when it took effect (`active_from`: the first sample at or
after `time` for valves and sensors, `time` itself for a gas leak), and when the controller
detected it and what it did (`detected_at`, `action`; null for a controller without
detection, `control.diagnosis`); `false_alarms` lists its detections that match no fault.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bmvsa_ocp import __version__
from bmvsa_ocp.excursions import LIMITS_BY_NAME
from bmvsa_ocp.export import atomic_directory, atomic_file, write_json, write_table
from bmvsa_ocp.provenance import provenance_key
from bmvsa_ocp.sim.closed_loop import SimulationResult, simulate
from bmvsa_ocp.sim.faults import false_alarms
from bmvsa_ocp.sim.metrics import closed_loop_metrics
from bmvsa_ocp.sim.monitor import left, limit_report
from bmvsa_ocp.sim.scenario import Simulation
from bmvsa_ocp.sim.stiffness import dynamic_stiffness_rows
from bmvsa_ocp.verify import Tolerances, resimulation_errors, resimulation_ok, worst_interval


@dataclass
class ClosedLoopCase:
    """One controller's run and what was measured about it."""

    name: str
    controller_type: str
    objective: str
    result: SimulationResult
    limits: dict[str, dict]
    resim_errors: dict[str, float]
    verified: bool
    metrics: dict[str, float]


def run_loop(sim: Simulation, controller, duration: float | None = None, progress=None):
    """The closed loop of `controller` on the file's plant, initial state, moment,
    references, limits, sensors and faults, for `duration` [s] (default the scenario's): the
    `SimulationResult` of `closed_loop.simulate`, unchecked."""
    return simulate(
        controller,
        sim.plant,
        sim.x_init,
        sim.spec.scenario.duration if duration is None else duration,
        sim.tau_ext,
        sim.reference,
        sim.limits,
        sim.sensors,
        progress=progress,
        faults=sim.faults,
    )


def run_controller(sim: Simulation, controller, progress=None) -> ClosedLoopCase:
    """Simulate one controller in closed loop and check it: limit monitor, independent re-
    simulation, figures of merit. `progress(seconds)` is told the simulated time as it passes,
    the whole `scenario.duration` by the end (also when the run stops early)."""
    sc = sim.spec.scenario
    res = run_loop(sim, controller, progress=progress)
    if progress is not None:  # what a run that stopped early (a slack cable) did not simulate
        progress(max(sc.duration - float(res.table["t"][-1]), 0.0))
    model = sim.plant.model  # what the plant integrated: its components and its gas leaks
    # the verdict: each logged sample interval from its own logged state (`verify.resimulate`);
    # the whole-run open-loop replay is kept as a figure (`replay`), not as the verdict
    p, tol = sim.plant.params, Tolerances().per_interval()
    resim = resimulation_errors(model, res.table, p, sim.tau_ext, per_interval=True)
    verified = resimulation_ok(resim, p, tol)
    if not verified:
        resim["worst_interval"] = worst_interval(model, res.table, p, sim.tau_ext, tol)
    resim["replay"] = resimulation_errors(model, res.table, p, sim.tau_ext)
    limits = limit_report(res.table, sim.limits, sim.plant.params)
    metrics = closed_loop_metrics(res.table, sim)
    spec = next(c for c in sim.spec.controllers if c.name == controller.name)
    return ClosedLoopCase(
        controller.name, spec.type, spec.resolved_objective, res, limits, resim, verified, metrics
    )


def _metadata(sim: Simulation, case: ClosedLoopCase) -> dict:
    res = case.result
    t = res.table["controller_time"]
    return {
        "case": case.name,
        "simulation": sim.name,
        "source": str(sim.source),
        "package": {"name": "bmvsa-ocp", "version": __version__},
        "provenance": provenance_key(
            {"simulation": sim.spec.model_dump(mode="json"), "case": sim.name, "run": case.name}
        ),
        "controller": next(c.model_dump() for c in sim.spec.controllers if c.name == case.name),
        "scenario_resolved": sim.spec.model_dump(mode="json"),
        "model_parameters": sim.model_params.as_dict(),
        "plant_parameters": sim.plant.params.as_dict(),
        "model_components": sim.model_components.model_dump(mode="json"),
        "plant": {
            "gas_law": sim.plant.gas_law,
            "components": sim.plant.components.model_dump(mode="json"),
            "integrator": sim.plant.integrator,
            "tolerance": sim.plant.tolerance,
            "substeps": sim.plant.substeps,
            "valve_saturation": sim.plant.valve_saturation,
            "cable_slack": sim.plant.cable_slack,
        },
        "plant_validity": {
            "model": (
                "rigid cables: valid while both tensions are ≥ 0"
                if sim.plant.components.cable is None
                else "elastic pull-only cables: valid throughout (a slack cable is modelled)"
            ),
            "cable_slack": res.slack,
            "log_ends_at": float(res.table["t"][-1]),
            "valid_throughout": res.slack is None,
        },
        "limits": sim.limits.resolved(sim.plant.params).as_dict(),
        "limit_monitor": case.limits,
        "resimulation": {
            "integrator": "RK4, substeps of at most 50 µs (bmvsa_ocp.verify), every sample "
            "interval from its logged state; `replay`: the whole run open loop (informative)",
            "tolerances": {
                k: v for k, v in vars(Tolerances().per_interval()).items() if k.startswith("resim")
            },
            **case.resim_errors,
            "verified": case.verified,
        },
        "metrics": case.metrics,
        "controller_timing": {
            "median": float(np.median(t)),
            "p99": float(np.percentile(t, 99)),
            "max": float(t.max()),
            "sample_time": res.sample_time,
        },
        "controller_failures": res.failures,
        "faults": res.faults,
        "false_alarms": false_alarms(sim.faults, res.detections),
        "wall_time": res.wall_time,
        "valid": case.verified,
    }


def write_controller_case(out_dir: Path, sim: Simulation, case: ClosedLoopCase) -> None:
    """Write one controller's run atomically: trajectory.csv and metadata.json."""
    with atomic_directory(out_dir / case.name) as tmp:
        with atomic_file(tmp / "trajectory.csv") as handle:
            write_table(handle, case.result.table)
        with atomic_file(tmp / "metadata.json") as handle:
            write_json(handle, _metadata(sim, case))


def run_simulation(
    sim: Simulation, out_dir: Path, plots: bool = True, log=print, progress=None
) -> list:
    """Simulate every controller, write its case, then the figures and the report.
    `progress(seconds)` is told the simulated time as it passes: `scenario.duration` per
    controller in all (`bmvsa-ocp simulate` draws its progress bar from it)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cases = []
    for controller in sim.controllers():
        t0 = time.perf_counter()
        case = run_controller(sim, controller, progress)
        write_controller_case(out_dir, sim, case)
        slack = case.result.slack
        stopped = (
            ""
            if slack is None
            else f"; cable {slack['cable']} would push at t = {slack['time']:.4g} s "
            f"({'run stopped' if sim.plant.cable_slack == 'stop' else 'flagged'})"
        )
        log(
            f"{case.name}: simulated {case.result.table['t'][-1]:g} s in "
            f"{time.perf_counter() - t0:.1f} s, verified={case.verified}{stopped}"
        )
        cases.append(case)
    if sim.spec.scenario.stiffness_probe is not None:
        write_dynamic_stiffness(out_dir, sim, cases, plots)
    if plots:
        from bmvsa_ocp.sim.report import write_figures, write_report

        write_figures(sim, cases, out_dir)
        write_report(sim, cases, out_dir)
    return cases


def write_dynamic_stiffness(out_dir: Path, sim: Simulation, cases: list, plots: bool) -> list:
    """dynamic_stiffness.csv (and .png): K_app(jω) of every controller from the scenario's
    stiffness probe, beside the passive joint's closed form at K_d."""
    from bmvsa_ocp.export import write_summary

    rows = dynamic_stiffness_rows(sim, cases)
    if not rows:  # every run stopped before the analysis window ended
        return rows
    write_summary(out_dir / "dynamic_stiffness.csv", rows)
    if plots:
        from bmvsa_ocp.sim.stiffness_plots import plot_dynamic_stiffness

        plot_dynamic_stiffness(sim, rows, out_dir / "dynamic_stiffness.png")
    return rows


#: (column of comparison.csv, metric key, heading of comparison.md)
COMPARISON_COLUMNS = (
    ("theta_rms_error", "theta_rms_error", "θ RMS [rad]"),
    ("theta_eq_rms_error", "theta_eq_rms_error", "θ_eq RMS [rad]"),
    ("theta_max_error", "theta_max_error", "θ max [rad]"),
    ("stiffness_rms_error", "stiffness_rms_error", "K RMS [N m/rad]"),
    ("stiffness_max_error", "stiffness_max_error", "K max [N m/rad]"),
    ("K_d", "K_d_mean", "K_d [N m/rad]"),
    ("K_joint", "K_joint_mean", "K_joint (passive) [N m/rad]"),
    ("K_apparent", "K_apparent", "K_apparent (felt) [N m/rad]"),
    ("K_apparent_ratio", "K_apparent_ratio", "K_apparent / K_d"),
    ("gas_volume_margin_min", "gas_volume_margin_min", "min gas margin / v0"),
    ("tension_min", "tension_min", "min tension [N]"),
    ("stroke_margin_min", "stroke_margin_min", "min stroke margin [m]"),
    ("oil_moved", "oil_moved", "oil moved [m³]"),
    ("governor_clipped_time", "governor_clipped_time", "governor clipped [s]"),
)


def comparison_rows(results: list[tuple[str, list[ClosedLoopCase]]]) -> list[dict]:
    """One row per (scenario, controller): tracking, margins, violations, step time."""
    rows = []
    for scenario, cases in results:
        for c in cases:
            t = c.result.table["controller_time"]
            row = {
                "scenario": scenario,
                "controller": c.name,
                "type": c.controller_type,
                "objective": c.objective,
            }
            row.update({col: c.metrics.get(key) for col, key, _ in COMPARISON_COLUMNS})
            outside = {k: v for k, v in c.limits.items() if left(v)}
            row["violations"] = (
                ";".join(
                    f"{k} {v['time_outside']:.3g} s (worst {v['worst_excursion']:.3g} {v['unit']})"
                    for k, v in outside.items()
                )
                or "none"
            )
            slack = c.result.slack
            row["cable_slack_at"] = None if slack is None else slack["time"]
            row["log_ends_at"] = float(c.result.table["t"][-1])
            row["time_outside_total"] = sum(
                v["time_outside"] for k, v in outside.items() if k != "flow_max"
            )
            row.update(
                {
                    f"time_outside_{name}": c.limits[name]["time_outside"]
                    if name in c.limits
                    else None
                    for name in LIMITS_BY_NAME
                }
            )
            row.update(
                {
                    "step_median": float(np.median(t)),
                    "step_p99": float(np.percentile(t, 99)),
                    "step_max": float(t.max()),
                    "sample_time": c.result.sample_time,
                    "fallbacks": c.result.failures,
                    "verified": c.verified,
                }
            )
            rows.append(row)
    return rows


def _cell(value) -> str:
    return "—" if value is None else f"{value:.3g}"


def write_comparison(out_dir: Path, rows: list[dict]) -> None:
    """comparison.csv and comparison.md (the same table, for people)."""
    from bmvsa_ocp.export import write_summary

    write_summary(out_dir / "comparison.csv", rows)
    head = ["scenario", "controller", "objective"] + [label for *_, label in COMPARISON_COLUMNS]
    head += [
        "limit violations (time outside, worst)",
        "cable would push at [s] (rigid model left)",
        "step median / p99 [ms]",
        "fallbacks",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        cells = [r["scenario"], r["controller"], r["objective"]]
        cells += [_cell(r[col]) for col, *_ in COMPARISON_COLUMNS]
        cells += [
            r["violations"].replace(";", "; "),
            _cell(r["cable_slack_at"]),
            f"{1e3 * r['step_median']:.3g} / {1e3 * r['step_p99']:.3g}",
            str(r["fallbacks"]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    with atomic_file(out_dir / "comparison.md") as handle:
        handle.write("# Closed-loop comparison\n\n" + "\n".join(lines) + "\n")


#: What `changes.csv` compares between a case and its baseline, per controller: (column of
#: comparison.csv, heading); the difference is case − baseline.
CHANGE_COLUMNS = (
    ("theta_rms_error", "Δ θ RMS [rad]"),
    ("theta_eq_rms_error", "Δ θ_eq RMS [rad]"),
    ("stiffness_rms_error", "Δ K RMS [N m/rad]"),
    ("K_joint", "Δ K_joint [N m/rad]"),
    ("K_apparent", "Δ K_apparent [N m/rad]"),
    ("gas_volume_margin_min", "Δ min gas margin / v0"),
    ("tension_min", "Δ min tension [N]"),
    ("time_outside_total", "Δ time outside limits [s]"),
    ("oil_moved", "Δ oil moved [m³]"),
    ("step_median", "Δ step median [s]"),
)


def change_rows(sims: list[Simulation], rows: list[dict]) -> list[dict]:
    """For every case with a baseline and every controller run in both: the case's figures
    minus the baseline's (`CHANGE_COLUMNS`), beside the plant components that differ."""
    by_key = {(r["scenario"], r["controller"]): r for r in rows}
    plants = {s.name: s.plant.components for s in sims}
    out = []
    for sim in sims:
        if sim.baseline is None:
            continue
        base = plants[sim.baseline].model_dump(mode="json")
        own = sim.plant.components.model_dump(mode="json")
        differs = ";".join(k for k in own if own[k] != base[k]) or "none"
        for (case, controller), row in by_key.items():
            ref = by_key.get((sim.baseline, controller))
            if case != sim.name or ref is None:
                continue
            change = {"case": case, "baseline": sim.baseline, "controller": controller}
            change["plant_components_changed"] = differs
            change["log_ends_at"] = row.get("log_ends_at")
            change["baseline_log_ends_at"] = ref.get("log_ends_at")
            for col, _ in CHANGE_COLUMNS:
                a, b = row.get(col), ref.get(col)
                change[col] = None if a is None or b is None else float(a) - float(b)
            out.append(change)
    return out


def stiffness_range_rows(sims: list[Simulation]) -> list[dict]:
    """Per case: the static joint stiffness range of its plant (both actuators, zero net
    force, every limit and component bound), against the same plant without them: the ideal
    valves and rigid cables within v0/4 … v0 (Fig. 6)."""
    from bmvsa_ocp.models.joint import stiffness_range
    from bmvsa_ocp.params import Limits

    out = []
    for sim in sims:
        c, p = sim.plant.components, sim.plant.params
        lo, hi = stiffness_range(p, sim.limits, components=c)
        lo0, hi0 = stiffness_range(p, Limits(), components=c.static_gas_law)
        valve = c.orifice
        out.append(
            {
                "case": sim.name,
                "supply_pressure": None if valve is None else valve.supply_pressure,
                "gas_pressure_min_ratio": sim.limits.gas_pressure_min_ratio,
                "cable_stiffness": None if c.cable is None else c.cable.stiffness,
                "K_min": lo,
                "K_max": hi,
                "K_min_ideal": lo0,
                "K_max_ideal": hi0,
            }
        )
    return out


def write_case_tables(out_dir: Path, sims: list[Simulation], rows: list[dict]) -> None:
    """changes.csv/.md (cases against their baselines) and stiffness_ranges.csv/.md, for a
    file with cases."""
    from bmvsa_ocp.export import write_summary

    if len(sims) < 2:
        return
    ranges = stiffness_range_rows(sims)
    write_summary(out_dir / "stiffness_ranges.csv", ranges)
    head = ["case", "P_s [Pa]", "P ≥ ratio P0", "k_c [N/m]", "K_min", "K_max"]
    head += ["K_min ideal", "K_max ideal"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in ranges:
        cells = [r["case"]] + [_cell(r[k]) for k in list(r)[1:]]
        lines.append("| " + " | ".join(cells) + " |")
    text = "# Static stiffness range of each case's plant [N m/rad]\n\n" + "\n".join(lines)
    (out_dir / "stiffness_ranges.md").write_text(text + "\n", encoding="utf-8")
    changes = change_rows(sims, rows)
    if not changes:
        return
    write_summary(out_dir / "changes.csv", changes)
    head = ["case", "baseline", "controller", "plant components changed"]
    head += [label for _, label in CHANGE_COLUMNS] + ["log ends at (case / baseline) [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in changes:
        cells = [r["case"], r["baseline"], r["controller"], r["plant_components_changed"]]
        cells += [_cell(r[col]) for col, _ in CHANGE_COLUMNS]
        cells.append(f"{_cell(r['log_ends_at'])} / {_cell(r['baseline_log_ends_at'])}")
        lines.append("| " + " | ".join(cells).replace(";", ", ") + " |")
    text = "# What each case changes against its baseline (case − baseline)\n\n"
    (out_dir / "changes.md").write_text(text + "\n".join(lines) + "\n", encoding="utf-8")
