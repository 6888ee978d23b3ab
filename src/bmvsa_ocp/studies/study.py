"""`bmvsa-ocp study FILE`: a sweep over design fields, each design scored, resumable.

A study file:

    name: hpa_sizing
    model: {parameters: lugo2019}
    limits: {...}
    designs:
      sweep:                        # cartesian product; fields of JointParameters, or
        hpa_volume: [7.5e-5, 1.6e-4, 3.2e-4, 5.0e-4]        # catalogue sizes [m³]
        precharge_pressure: [1.0e6, 2.0e6, 4.0e6]            # P0 [Pa]: C = P0 v0
    static: {deflections: [0.1, 0.3]}                        # rad
    requirement: {stiffness_min: 20, stiffness_max: 200, deflection: 0.3}
    heatmap: {x: hpa_volume, y: precharge_pressure, metric: stiffness_ratio}

The design fields (`DESIGN_UNITS`): the fields of JointParameters but the polytropic exponent
(read by no gas law of an input file), the precharge P0, and thermal_time_constant, τ_th [s] of
a task whose model has `gas_law: thermal` (the accumulator's heat exchange: it replaces that
model's τ_th; the static figures, at rest and at wall temperature, do not depend on it).

Every design is evaluated in a worker from plain data (no CasADi object crosses a process
boundary); its result is written atomically to `designs/<id>.json` with its provenance key
(`design_key`: the study as resolved except the sweep and the plots, the design, the task
file's content and the package, `bmvsa_ocp.provenance`). A re-run reuses a design only when it
is `ok` and its key matches (an interrupted study resumes, nothing is lost or done twice; an
edited file or code recomputes what it changes); designs that the study no longer has, or
whose key does not match, are removed before anything runs, so the folder never mixes two
studies. A failing design is recorded as failed without stopping the others.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import shutil
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from bmvsa_ocp.export import atomic_file, json_safe, write_json, write_summary
from bmvsa_ocp.provenance import check_output_folder, provenance_key
from bmvsa_ocp.spec import FileHeader, SpecError, read_file
from bmvsa_ocp.studies.fields import COMPONENT_DESIGN_UNITS, DESIGN_UNITS, DesignField
from bmvsa_ocp.studies.search import SearchSpec, non_dominated, objective_values, run_search
from bmvsa_ocp.studies.static import static_figures

_STRICT = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class DesignSweep(BaseModel):
    """The designs of a study: a cartesian product over design fields (`sweep`), or those a
    search proposes over ranges of them (`search`, `studies/search.py`); exactly one."""

    model_config = _STRICT
    sweep: dict[DesignField, list[float]] | None = Field(
        None,
        min_length=1,
        description="design field → values: the cartesian product; a parameter (not "
        "polytropic_exponent), precharge_pressure, or thermal_time_constant (with a thermal task)",
    )
    search: SearchSpec | None = Field(None, description="NSGA-II over ranges of design fields")

    @model_validator(mode="after")
    def _one(self):
        if (self.sweep is None) == (self.search is None):
            raise ValueError("give exactly one of sweep (a grid) and search (NSGA-II)")
        return self

    @field_validator("sweep")
    @classmethod
    def _fields(cls, v):
        for key, values in (v or {}).items():
            if not values or any(x <= 0 for x in values):
                raise ValueError(f"{key!r} needs a non-empty list of positive values")
        return v


class Requirement(BaseModel):
    """What the task needs: a stiffness span held over a passive deflection."""

    model_config = _STRICT
    stiffness_min: float = Field(gt=0, description="N m/rad")
    stiffness_max: float = Field(gt=0, description="N m/rad")
    deflection: float = Field(0.0, ge=0, description="rad")


class Heatmap(BaseModel):
    """Which figure to draw over which two swept fields."""

    model_config = _STRICT
    x: str
    y: str
    metric: str = "stiffness_ratio"


class TaskSpec(BaseModel):
    """An OCP problem file solved for every design (its own `model` section is replaced by
    the design's parameters; limits, transcription and problem are kept). A co-design file's
    task is solved as posed there, at each fixed design: from a free initial equilibrium (so
    that the sweep and the co-design answer the same question)."""

    model_config = _STRICT
    file: str = Field(description="problem file, relative to the study file")
    cases: list[str] | None = Field(None, description="case names (default: all)")


class ClosedLoopSpec(BaseModel):
    """A simulation file run in closed loop for every design (the design's parameters set in
    its `model.overrides`, which the plant shares; the plant's own overrides stay on top)."""

    model_config = _STRICT
    file: str = Field(description="simulation file, relative to the study file")
    controllers: list[str] = Field(min_length=1, description="controller names of that file")
    cases: list[str] | None = Field(None, description="case names (default: all)")
    duration: float | None = Field(
        None, gt=0, description="s; every case run this long instead of its scenario.duration"
    )


#: What a closed-loop design study adds to summary.csv per (case,) controller, prefixed
#: `cl_[<case>_]<controller>_` (`sim.runner.comparison_rows` columns).
CLOSED_LOOP_COLUMNS = (
    "theta_rms_error",
    "stiffness_rms_error",
    "K_apparent",
    "time_outside_total",
    "oil_moved",
    "step_median",
    "step_p99",
    "fallbacks",
    "verified",
)


class StudyFile(FileHeader):
    """A design-study file (see the module docstring)."""

    designs: DesignSweep
    static: dict[Literal["deflections"], list[float]] = Field(default_factory=dict)
    requirement: Requirement | None = None
    heatmap: Heatmap | None = None
    curves: bool = Field(False, description="write the Figs. 5–6 curves of every design")
    task: TaskSpec | None = None
    closed_loop: ClosedLoopSpec | None = None


def load_study(path: str | Path) -> tuple[StudyFile, list[dict]]:
    """The validated study and its designs (dicts of parameter overrides), in sweep order."""
    path = Path(path)
    _, spec = read_file(path, StudyFile)
    searching = spec.designs.search is not None
    keys = list(spec.designs.search.ranges if searching else spec.designs.sweep)
    if spec.heatmap is not None and searching:
        raise SpecError(path, "heatmap", "a heatmap needs a grid: expected designs.sweep")
    if spec.heatmap is not None:
        for axis in ("x", "y"):
            if getattr(spec.heatmap, axis) not in keys:
                raise SpecError(path, f"heatmap.{axis}", f"expected one of the swept fields {keys}")
    section = "designs.search.ranges" if searching else "designs.sweep"
    component_keys = [k for k in keys if k in COMPONENT_DESIGN_UNITS]
    for key in component_keys:
        if spec.task is None or spec.closed_loop is not None:
            raise SpecError(
                path,
                f"{section}.{key}",
                "a component of the gas model changes only the task's solves (the static "
                "figures are at rest, isothermal; closed-loop runs do not take it yet): "
                "expected a task and no closed_loop",
            )
    if spec.task is not None:
        task_file = (path.parent / spec.task.file).resolve()
        from bmvsa_ocp.spec import load

        batch = load(task_file)  # a bad task file is a SpecError naming it
        names = [c.name for c in batch.cases]
        for name in spec.task.cases or []:
            if name not in names:
                raise SpecError(
                    path, "task.cases", f"no case {name!r} in {task_file.name}: {names}"
                )
        used = [c for c in batch.cases if not spec.task.cases or c.name in spec.task.cases]
        for key, case in itertools.product(component_keys, used):
            if case.spec.model.gas_law != "thermal":
                raise SpecError(
                    path,
                    f"{section}.{key}",
                    f"τ_th is the time constant of gas_law: thermal; case {case.name!r} of "
                    f"{task_file.name} has gas_law: {case.spec.model.gas_law}: expected thermal",
                )
        spec = spec.model_copy(
            update={"task": spec.task.model_copy(update={"file": str(task_file)})}
        )
    if spec.closed_loop is not None:
        spec = spec.model_copy(update={"closed_loop": _checked_closed_loop(path, spec.closed_loop)})
    if searching:
        _check_objectives(path, spec)
        return spec, []  # proposed generation by generation (`search.run_search`)
    designs = [
        dict(zip(keys, combo, strict=True))
        for combo in itertools.product(*spec.designs.sweep.values())
    ]
    return spec, designs


def _check_objectives(path: Path, spec: StudyFile) -> None:
    """Every search objective is a figure this study produces (static, task or closed loop)."""
    params = spec.model.joint_parameters()
    known = set(static_figures(params, spec.limits.limits(), [], spec.model.components()))
    known |= {"meets_requirement"} if spec.requirement is not None else set()
    for name in spec.designs.search.objectives:
        if name in known or (name.startswith("task_") and spec.task is not None):
            continue
        if name.startswith("cl_") and spec.closed_loop is not None:
            continue
        raise SpecError(
            path,
            "designs.search.objectives",
            f"{name!r} is not a figure of this study: expected one of {sorted(known)}, "
            "task_* (with a task) or cl_<controller>_* (with a closed_loop)",
        )


def _checked_closed_loop(path: Path, cl: ClosedLoopSpec) -> ClosedLoopSpec:
    """The closed-loop section with its file resolved, its controllers and cases checked
    against that file (a bad one is a SpecError naming the field)."""
    from bmvsa_ocp.sim.scenario import load_simulations

    sim_file = (path.parent / cl.file).resolve()
    if not sim_file.is_file():
        raise SpecError(path, "closed_loop.file", f"expected a simulation file, no {sim_file}")
    sims = load_simulations(sim_file, cl.duration)  # a bad file is a SpecError naming it
    names = [c.name for c in sims[0].spec.controllers]
    for name in cl.controllers:
        if name not in names:
            raise SpecError(
                path,
                "closed_loop.controllers",
                f"no controller {name!r} in {sim_file.name}: {names}",
            )
    cases = [s.name for s in sims]
    for name in cl.cases or []:
        if name not in cases or not sims[0].spec.cases:
            raise SpecError(path, "closed_loop.cases", f"no case {name!r} in {sim_file.name}")
    return cl.model_copy(update={"file": str(sim_file)})


#: Study fields that only choose figures or names: they do not change a design's result.
_PRESENTATION = {"designs", "name", "description", "heatmap", "curves"}


def design_key(spec: StudyFile, design: dict) -> str:
    """The provenance key of one design's result (module docstring)."""
    study = spec.model_dump(mode="json", exclude=_PRESENTATION)
    files = tuple(section.file for section in (spec.task, spec.closed_loop) if section is not None)
    return provenance_key({"study": study, "design": design}, files)


def design_id(design: dict) -> str:
    """A stable name for a design: its fields and a short hash (file-system safe)."""
    text = json.dumps(design, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def evaluate_design(spec_json: str, design: dict, table_dir: str | None = None) -> dict:
    """Score one design (runs in a worker: rebuilds everything from plain data)."""
    spec = StudyFile.model_validate_json(spec_json)
    overrides = {k: v for k, v in design.items() if k not in COMPONENT_DESIGN_UNITS}
    component_values = {k: v for k, v in design.items() if k in COMPONENT_DESIGN_UNITS}
    base = spec.model.joint_parameters()
    if "precharge_pressure" in overrides:
        p0 = overrides.pop("precharge_pressure")
        v0 = overrides.get("hpa_volume", base.hpa_volume)
        overrides["gas_constant"] = p0 * v0
    params = base.with_values(**overrides, **component_values)  # τ_th: the task's components'
    limits = spec.limits.limits()  # unset v_min, v_max follow each design's v0 (v0/4, v0)
    deflections = list(spec.static.get("deflections", []))
    if spec.requirement is not None and spec.requirement.deflection not in deflections:
        deflections.append(spec.requirement.deflection)
    components = spec.model.components()
    row = static_figures(params, limits, deflections, components)
    req = spec.requirement
    if req is not None:
        from bmvsa_ocp.models.joint import stiffness_range

        lo, hi = stiffness_range(params, limits, req.deflection, components)
        row["meets_requirement"] = bool(
            np.isfinite(lo) and lo <= req.stiffness_min and hi >= req.stiffness_max
        )
    if spec.task is not None:
        row.update(_task_figures(spec.task, params, design, table_dir, component_values))
    if spec.closed_loop is not None:
        row.update(_closed_loop_figures(spec.closed_loop, overrides))
    return {"status": "ok", "design": design, "parameters": params.as_dict(), "figures": row}


def _closed_loop_figures(cl: ClosedLoopSpec, overrides: dict) -> dict:
    """Run the simulation file's cases and controllers at this design (`CLOSED_LOOP_COLUMNS`
    of each, prefixed `cl_[<case>_]<controller>_`)."""
    from bmvsa_ocp.sim.runner import comparison_rows, run_controller
    from bmvsa_ocp.sim.scenario import load_simulations

    sims = load_simulations(cl.file, cl.duration, model_overrides=overrides)
    several = len(sims) > 1 or bool(sims[0].spec.cases)
    out = {}
    for sim in sims:
        if cl.cases and sim.name not in cl.cases:
            continue
        built = [sim.controller(c) for c in sim.spec.controllers if c.name in cl.controllers]
        runs = [run_controller(sim, c) for c in built]
        for row in comparison_rows([(sim.name, runs)]):
            prefix = f"cl_{sim.name}_" if several else "cl_"
            out.update({f"{prefix}{row['controller']}_{k}": row[k] for k in CLOSED_LOOP_COLUMNS})
    return out


_WORKER_SOLVER = None


def _task_figures(
    task: TaskSpec, params, design: dict, table_dir: str | None, component_values: dict
) -> dict:
    """Solve the task's cases for this design (its parameters, and `component_values`, e.g.
    τ_th, replacing those of the task's model); aggregate feasibility and effort."""
    from bmvsa_ocp.ocp.problems import JointOcp
    from bmvsa_ocp.runner import Solver, write_case
    from bmvsa_ocp.spec import Case, load

    global _WORKER_SOLVER
    batch = load(task.file)
    if _WORKER_SOLVER is None:  # one per process: transcriptions are built once and reused
        _WORKER_SOLVER = Solver()
    solver = _WORKER_SOLVER
    results = []
    for case in batch.cases:
        if task.cases and case.name not in task.cases:
            continue
        sp = case.spec
        kind = sp.problem
        if sp.codesign is not None:
            initial = kind.initial.model_copy(update={"free": True})
            kind = kind.model_copy(update={"initial": initial})
        sp = sp.model_copy(update={"model": sp.model.model_copy(update=component_values)})
        ocp = JointOcp(kind, params, sp.limits.limits(), sp.transcription, sp.model.components())
        mine = Case(case.name, sp, ocp, case.overrides)
        res = solver.solve(mine, warm_start=False)  # deterministic whatever the order
        if table_dir is not None:
            write_case(Path(table_dir) / design_id(design), res, mine, batch, plots=False)
        results.append(res)
    m = [r.metrics for r in results]
    return {
        "task_cases": len(results),
        "task_feasible": all(r.valid for r in results),
        "task_targets_met": all(r.status == "optimal" for r in results),
        "task_stiffness_miss_max": max(x["stiffness_max_rel_error"] for x in m),
        "task_theta_rms_max": max(x["theta_rms_error"] for x in m),
        "task_pressure_peak": max(x["pressure_peak"] for x in m),
        "task_oil_moved": sum(x["oil_moved"] for x in m),
        "task_flow_peak_ratio": max(x["flow_peak_ratio"] for x in m),
        "task_solve_time": sum(x["solve_time"] for x in m),
    }


def run_study(
    path,
    out_dir: Path,
    executor: str = "process",
    workers: int | None = None,
    log=print,
    scheduler: str | None = None,
    force: bool = False,
) -> list[dict]:
    """Evaluate every design not yet done (with a matching key), then write the summary and
    the plots. A folder that is not a bmvsa-ocp output is refused unless `force`."""
    spec, designs = load_study(path)
    out_dir = Path(out_dir)
    check_output_folder(out_dir, force)
    (out_dir / "designs").mkdir(parents=True, exist_ok=True)
    for stale in ("summary.csv", "metadata.json"):  # no stale summary beside new designs
        (out_dir / stale).unlink(missing_ok=True)
    spec_json = spec.model_dump_json()
    fn = partial(_safe_evaluate, table_dir=str(out_dir / "designs") if spec.task else None)

    def evaluate(batch: list[dict], reuse: set) -> list[dict]:
        """Run the designs of `batch` not in `reuse`, write each; all their results."""
        todo = list({design_id(d): d for d in batch if design_id(d) not in reuse}.values())
        for design, result in _execute(fn, todo, spec_json, executor, workers, scheduler):
            result["provenance"] = design_key(spec, design)
            with atomic_file(out_dir / "designs" / f"{design_id(design)}.json") as handle:
                write_json(handle, result)
            reuse.add(design_id(design))
        return [
            json.loads((out_dir / "designs" / f"{design_id(d)}.json").read_text()) for d in batch
        ]

    if spec.designs.search is not None:
        reuse = _prune(out_dir / "designs", None, log, partial(design_key, spec))
        log(f"search: {len(reuse)} designs already done (reused under the same provenance key)")
        history = run_search(spec, lambda batch: evaluate(batch, reuse), log)
        results = _search_results(spec, history)
    else:
        keys = {design_id(d): design_key(spec, d) for d in designs}
        reuse = _prune(out_dir / "designs", keys, log)
        log(
            f"{len(designs)} designs, {len(reuse)} already done, "
            f"{len(designs) - len(reuse)} to run ({executor}; "
            "a result is reused only under the same provenance key)"
        )
        results = evaluate(designs, reuse)
    _write_outputs(spec, results, out_dir)
    return results


def _search_results(spec: StudyFile, history: list) -> list[dict]:
    """Every evaluation of a search, in order, with its generation and whether it is on the
    final non-dominated front of the valid designs (each design once, at its first
    evaluation)."""
    objectives = spec.designs.search.objectives
    seen, results = set(), []
    for generation, design, result in history:
        if design_id(design) in seen:
            continue
        seen.add(design_id(design))
        results.append({**result, "generation": generation})
    valid = [r for r in results if r["status"] == "ok"]
    front = non_dominated([objective_values(r, objectives) for r in valid]) if valid else []
    for r, on in zip(valid, front, strict=True):
        r["pareto"] = bool(on)
    return results


def _prune(folder: Path, keys: dict[str, str] | None, log, key_of=None) -> set[str]:
    """The ids of the designs in `folder` that can be reused (`ok`, key matching); every other
    design result there (and its tables) is removed, with a line saying why. A search knows
    no design list in advance (`keys` None): its designs are kept when `key_of(design)`, the
    key the study gives them now, is the one they were written under."""
    reuse, why = set(), {"not in the study": 0, "inputs or code changed": 0, "failed": 0}
    for path in folder.glob("*.json"):
        ident = path.stem
        try:
            result = json.loads(path.read_text())
        except (OSError, ValueError):
            result = {}
        expected = (
            keys.get(ident)
            if keys is not None
            else (key_of(result["design"]) if "design" in result else None)
        )
        if keys is not None and ident not in keys:
            reason = "not in the study"
        elif result.get("provenance") != expected:
            reason = "inputs or code changed"
        elif result.get("status") != "ok":
            reason = "failed"
        else:
            reuse.add(ident)
            continue
        why[reason] += 1
        path.unlink(missing_ok=True)
        shutil.rmtree(folder / ident, ignore_errors=True)
    stated = ", ".join(f"{n} {reason}" for reason, n in why.items() if n)
    if stated:
        log(f"removed earlier design results: {stated}")
    return reuse


def _safe_evaluate(spec_json: str, design: dict, table_dir: str | None = None) -> dict:
    try:
        return evaluate_design(spec_json, design, table_dir)
    except Exception as exc:  # one failing design is reported, the study goes on
        return {"status": "failed", "design": design, "error": f"{type(exc).__name__}: {exc}"}


def _execute(fn, todo: list[dict], spec_json: str, executor: str, workers, scheduler=None):
    """Yield (design, result) as they complete, with a progress bar (and its ETA)."""
    from rich.progress import track

    if executor == "dask":
        yield from _execute_dask(fn, todo, spec_json, workers, scheduler)
        return
    if executor == "serial" or len(todo) <= 1:
        for d in track(todo, description="designs", disable=not todo):
            yield d, fn(spec_json, d)
        return
    if executor != "process":
        raise ValueError(f"executor must be 'serial', 'process' or 'dask', got {executor!r}")
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(fn, spec_json, d): d for d in todo}
        for fut in track(as_completed(futures), total=len(futures), description="designs"):
            yield futures[fut], fut.result()


def _execute_dask(fn, todo: list[dict], spec_json: str, workers, scheduler: str | None):
    """On an existing Dask cluster (`scheduler` = tcp://HOST:PORT) or a local one with
    `workers` worker processes; only plain data crosses to the workers."""
    from dask.distributed import Client, LocalCluster
    from dask.distributed import as_completed as dask_completed
    from rich.progress import track

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers or 2, threads_per_worker=1, processes=True, dashboard_address=None
        )
    client = Client(scheduler or cluster)
    try:
        futures = [client.submit(fn, spec_json, d, pure=False) for d in todo]
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in track(dask_completed(futures), total=len(futures), description="designs"):
            yield todo[index[fut.key]], fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _write_outputs(spec: StudyFile, results: list[dict], out_dir: Path) -> None:
    rows = []
    for res in results:
        row = {"design": design_id(res["design"]), "status": res["status"], **res["design"]}
        if "generation" in res:  # a search's
            row.update(generation=res["generation"], pareto=res.get("pareto", False))
        # a design field given exactly wins over the same quantity recomputed among the
        # figures (C/v0 carries round-off: the heatmap would see spurious extra levels)
        row.update({k: v for k, v in res.get("figures", {}).items() if k not in res["design"]})
        if res["status"] != "ok":
            row["error"] = res.get("error", "")
        rows.append(row)
    write_summary(out_dir / "summary.csv", rows)
    units = {
        **DESIGN_UNITS,
        "actuator_stiffness_min": "N/m",
        "actuator_stiffness_max": "N/m",
        "joint_stiffness_min": "N m/rad",
        "joint_stiffness_max": "N m/rad",
        "stiffness_ratio": "1",
        "passive_deflection_max": "rad",
        "total_hpa_volume": "m^3",
        "pressure_peak": "Pa",
    }
    meta: dict[str, Any] = {
        "study": spec.model_dump(mode="json"),
        "units": units,
        "designs": len(results),
        "failed": [r["design"] for r in results if r["status"] != "ok"],
    }
    with atomic_file(out_dir / "metadata.json") as handle:
        write_json(handle, json_safe(meta))
    from bmvsa_ocp.studies.plots import heatmap, pareto

    ok = [r for r in rows if r["status"] == "ok"]
    if spec.curves:
        _write_curves(spec, [r for r in results if r["status"] == "ok"], out_dir)
    if spec.heatmap is not None and ok:
        heatmap(ok, spec.heatmap.x, spec.heatmap.y, spec.heatmap.metric, out_dir / "heatmap.png")
    if ok:
        req = spec.requirement
        pareto(ok, out_dir / "pareto.png", req.deflection if req else None)
    if ok and spec.designs.search is not None:
        from bmvsa_ocp.studies.plots import search_front

        search_front(ok, spec.designs.search.objectives, out_dir / "front.png")


def _write_curves(spec: StudyFile, results: list[dict], out_dir: Path) -> None:
    """Figs. 5–6 for every design: curves.csv and fig5_fig6.png."""
    from bmvsa_ocp.params import JointParameters
    from bmvsa_ocp.studies.plots import stiffness_curves_figure
    from bmvsa_ocp.studies.static import stiffness_curves

    table: dict[str, list] = {}
    curves = []
    for res in results:
        params = JointParameters(**res["parameters"])
        c = stiffness_curves(params, spec.limits.limits())
        curves.append((design_id(res["design"]), c))
        n = len(c["compressed_volume"])
        table.setdefault("design", []).extend([design_id(res["design"])] * n)
        for key, values in c.items():
            table.setdefault(key, []).extend(np.asarray(values).tolist())
    rows = [dict(zip(table, vals, strict=True)) for vals in zip(*table.values(), strict=True)]
    write_summary(out_dir / "curves.csv", rows)
    stiffness_curves_figure(curves, out_dir / "fig5_fig6.png")
