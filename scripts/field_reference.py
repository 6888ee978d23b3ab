"""The input-file reference (docs/field-reference.md), generated from the pydantic models that
read the files.

    python3 scripts/field_reference.py           # print the reference (Markdown)
    python3 scripts/field_reference.py --write   # replace it in the page, between the markers
    python3 scripts/field_reference.py --check   # exit 1 if the page differs (CI runs this)

Every field of every section of problem, simulation and study files is listed with its type,
its default and its unit/meaning. The meaning is the field's own `description` in the model;
NOTES supplies it for the fields that have none. tests/test_docs.py (and `--check`) fail when
the page differs from this output or a field has no meaning, so the reference cannot drift from the
schema: a new field shows up here, and asks for a description.
"""

from __future__ import annotations

import argparse
import re
import sys
import types
import typing
from pathlib import Path

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "field-reference.md"
BEGIN, END = "<!-- field-reference:begin -->", "<!-- field-reference:end -->"

#: Unit and meaning of the fields whose model gives no `description`, by "Model.field".
NOTES: dict[str, str] = {
    # shared header (spec.py)
    "FileHeader.name": "output folder `results/<name>/`; default: the file's stem",
    "FileHeader.description": "free text",
    "FileHeader.model": "the joint's parameters and gas law",
    "FileHeader.limits": "the limits every trajectory must respect ([physics](physics.md#limits))",
    "ModelSpec.overrides": "any `JointParameters` field, SI units (below)",
    "ModelSpec.gas_law": "`polytropic` needs `overrides.polytropic_exponent`",
    "LimitsSpec.stroke_min": "x_min [m]",
    "LimitsSpec.stroke_max": "x_max [m]",
    "LimitsSpec.tension_min": "T_min [N]; cables only pull",
    "OutputSpec.plots": "write figures beside the tables",
    "ProblemFile.transcription": "how the OCP is transcribed and solved",
    "ProblemFile.problem": "the problem kind and its data (tables below)",
    "ProblemFile.batch": "optional: expand the file into several cases",
    "ProblemFile.output": "what is written besides the tables",
    "BatchSpec.sweep": "dotted key path → list of values; the cartesian product",
    "BatchSpec.cases": "explicit cases, after the sweep's",
    "BatchCase.name": "case folder name",
    # parameter overrides (JointParameters, params.py)
    "ParameterOverrides.pulley_radius": "r [m]",
    "ParameterOverrides.piston_mass": "m [kg]",
    "ParameterOverrides.viscous_damping": "k_v [N s/m]",
    "ParameterOverrides.piston_area": "S [m²]",
    "ParameterOverrides.gas_constant": "C = P0 v0 [Pa m³]",
    "ParameterOverrides.hpa_volume": "v0, gas volume at precharge [m³]",
    "ParameterOverrides.polytropic_exponent": "n [1]; 1 = isothermal",
    "ParameterOverrides.cable_pretension": "T_pre [N]",
    "ParameterOverrides.link_inertia": "J_link about the pulley axis [kg m²]",
    "ParameterOverrides.link_mass": "[kg], for gravity; 0 = off (the paper)",
    "ParameterOverrides.link_com_distance": "pulley axis to the link's centre of mass [m]",
    "ParameterOverrides.gravity": "g [m/s²]",
    "ParameterOverrides.mid_stroke": "x0 [m]",
    "ParameterOverrides.theta_mid": "θ0, both pistons at mid-stroke [rad]",
    "ParameterOverrides.link_length": "pulley centre A to link end B [m] (geometry only)",
    # transcription (ocp/problems.py)
    "TranscriptionSettings.points": "collocation points",
    "TranscriptionSettings.degree": "collocation polynomial degree",
    "TranscriptionSettings.solver": "NLP solver",
    "TranscriptionSettings.max_iter": "solver iteration limit",
    "TranscriptionSettings.tol": "solver tolerance (scaled NLP error)",
    "TranscriptionSettings.print_level": "IPOPT output, 0 = silent",
    # problem kinds (ocp/kinds.py)
    "Tracking.kind": "selects the kind",
    "PointToPoint.kind": "selects the kind",
    "MinimumTime.kind": "selects the kind",
    "Tracking.theta_ref": "θ reference [rad]",
    "Tracking.stiffness_ref": "K_joint reference [N m/rad]",
    "Tracking.weights": "running-cost weights",
    "PointToPoint.weights": "running-cost weights",
    "MinimumTime.weights": "running-cost weights (besides T)",
    "MaxVelocity.kind": "selects the kind",
    "MaxVelocity.weights": "running-cost weights (besides −θ̇(T))",
    "MaxVelocity.stiffness_mode": "`variable` or `constant` (K_joint_eq held at one level)",
    "Periodic.kind": "selects the kind",
    "Phases.kind": "selects the kind",
    "Phases.initial": "the static equilibrium to start from",
    "Phase.weights": "this phase's running-cost weights",
    "Phase.stiffness_mode": "`variable` or `constant` (K_joint_eq held through the phase)",
    "Phase.limits": "limits of this phase that differ from the file's",
    "Phase.end": "what holds at the phase's end (unset: free)",
    "Periodic.theta_ref": "θ reference over one period [rad]",
    "Periodic.weights": "running-cost weights",
    "Periodic.stiffness_mode": "`variable` or `constant` (K_joint_eq held at one level)",
    "_Kind.initial": "the static equilibrium to start from",
    # simulation files (sim/scenario.py)
    "SimulationFile.plant": "the simulated joint (mismatch lives here)",
    "SimulationFile.scenario": "references, disturbance, initial state, duration",
    "SimulationFile.sensors": "what the controllers measure",
    "SimulationFile.controllers": "one closed-loop run each, compared in the same figures",
    "SimulationFile.output": "what is written besides the logs",
    "PlantSpec.overrides": "any parameter, SI units, on top of the model's",
    "PlantSpec.gas_law": "default: the model's",
    "PlantSpec.integrator": "CVODES (variable step) or fixed-step RK4",
    "PlantSpec.tolerance": "CVODES relative/absolute tolerance",
    "PlantSpec.substeps": "plant steps per controller sample",
    "PlantSpec.valve_saturation": "clip commanded flows at ±q_max",
    "ScenarioSpec.theta_ref": "θ reference [rad]",
    "ScenarioSpec.stiffness_ref": "K_joint reference [N m/rad]",
    "ScenarioSpec.tau_ext": "external moment on the link [N m]",
    "ScenarioSpec.initial": "start; default: at rest on the references at t = 0",
    "SensorSpec.velocity": "θ̇ measured exactly or differenced from the encoder",
    "SensorSpec.seed": "random seed of the gauge noise",
    "ControllerSpec.name": "the run's folder name",
    "ControllerSpec.type": "the paper's controller as printed, its exact variant, or NMPC",
    "ControllerSpec.gains": "paper/exact: Table I gains",
    "ControllerSpec.nmpc": "nmpc: horizon, transcription, weights, solver",
    "NmpcSpec.horizon": "N intervals of one sample each",
    "NmpcSpec.degree": "collocation degree",
    "NmpcSpec.points": "collocation points",
    "NmpcSpec.weights": "running-cost weights",
    "NmpcSpec.solver": "one SQP iteration per sample (sqp_rti), or converged",
    "NmpcSpec.qpsol": "QP solver of sqp_rti",
    "NmpcSpec.disturbance": "τ_ext estimated by a momentum observer, or known in advance",
    "NmpcWeights.theta": "on (θ − θ_ref)² [1/rad²]",
    "NmpcWeights.stiffness": "on (K_joint / K_joint_ref − 1)²",
    "NmpcWeights.flow": "on Σ (q / 1e-5 m³/s)²",
    # study files (studies/study.py)
    "StudyFile.designs": "the designs: a cartesian product of design fields",
    "StudyFile.static": "passive deflections [rad] at which to report the stiffness range",
    "StudyFile.requirement": "optional: mark each design feasible or not",
    "StudyFile.heatmap": "optional: a heatmap of one figure over two swept fields",
    "StudyFile.task": "optional: an OCP solved for every design",
    "StudyFile.closed_loop": "optional: a simulation file run in closed loop for every design",
    "Heatmap.x": "a swept field",
    "Heatmap.y": "a swept field",
    "Heatmap.metric": "a summary.csv column, e.g. `joint_stiffness_max@0.3rad`",
    # signals (signals.py); values are in the unit of the field the signal sets
    "Constant.type": "selects the signal (a bare number is a constant)",
    "Constant.value": "the value",
    "Step.type": "selects the signal",
    "Step.time": "switching time [s]",
    "Step.before": "value before `time`",
    "Step.after": "value from `time` on",
    "Ramp.type": "selects the signal",
    "Ramp.start_time": "[s]",
    "Ramp.end_time": "[s], after `start_time`",
    "Ramp.start": "value up to `start_time`",
    "Ramp.end": "value from `end_time` on (linear in between)",
    "Sine.type": "selects the signal",
    "Sine.offset": "mean value",
    "Sine.amplitude": "offset + amplitude sin(2π f t + phase)",
    "Square.type": "selects the signal",
    "Square.baseline": "low value",
    "Square.amplitude": "high value = baseline + amplitude",
    "Square.duty": "fraction of each period at the high value (its first part)",
    "Table.type": "selects the signal",
    "Table.times": "[s], strictly increasing",
    "Table.values": "one per time; piecewise linear, held outside",
}

SECTIONS = (
    ("Problem files (`bmvsa-ocp solve`, `validate`)", "bmvsa_ocp.spec", "ProblemFile"),
    ("Simulation files (`bmvsa-ocp simulate`)", "bmvsa_ocp.sim.scenario", "SimulationFile"),
    ("Study files (`bmvsa-ocp study`)", "bmvsa_ocp.studies.study", "StudyFile"),
)


def _model_classes(annotation) -> list[type[BaseModel]]:
    """The pydantic models inside an annotation (Optional, list, Annotated, unions)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    found: list[type[BaseModel]] = []
    for arg in typing.get_args(annotation):
        found += _model_classes(arg)
    return found


def _signal_classes() -> set:
    from bmvsa_ocp.signals import Constant, Ramp, Sine, Square, Step, Table

    return {Constant, Step, Ramp, Sine, Square, Table}


def _is_signal(annotation) -> bool:
    """A `signals.Signal` field (pydantic keeps only the union of the signal classes)."""
    return set(_model_classes(annotation)) == _signal_classes()


def _tagged_union(annotation) -> str | None:
    """`kind: a | b | c` for a union of models told apart by a literal `kind` field."""
    models = _model_classes(annotation)
    for tag in ("kind", "type"):
        if len(models) >= 2 and all(tag in m.model_fields for m in models):
            tags = [typing.get_args(m.model_fields[tag].annotation)[0] for m in models]
            return f"section by `{tag}`: " + " \\| ".join(f"`{t}`" for t in tags)
    return None


def type_name(annotation) -> str:
    """A short, readable type: `float`, `int ≥ 1`, `'radau' | 'legendre'`, `signal`, ..."""
    if _is_signal(annotation):
        return "signal"
    if typing.get_origin(annotation) is list:  # before the union: a list of tagged sections
        return f"list of {type_name(typing.get_args(annotation)[0])}"
    tagged = _tagged_union(annotation)
    if tagged:
        return tagged
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return " \\| ".join(f"`{a}`" for a in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        text = " \\| ".join(type_name(a) for a in args)
        return text + (" or null" if len(args) < len(typing.get_args(annotation)) else "")
    if origin is list:
        return f"list of {type_name(typing.get_args(annotation)[0])}"
    if origin is dict:
        k, v = typing.get_args(annotation)
        return f"map {type_name(k)} → {type_name(v)}"
    if origin is typing.Annotated:
        return type_name(typing.get_args(annotation)[0])
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "section"
    if annotation is typing.Any:
        return "any"
    return getattr(annotation, "__name__", str(annotation)).replace("typing.", "")


def _bounds(info) -> str:
    parts = []
    for meta in info.metadata:
        for attr, sym in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤")):
            value = getattr(meta, attr, None)
            if value is not None:
                parts.append(f"{sym} {value:g}" if isinstance(value, float) else f"{sym} {value}")
        if getattr(meta, "min_length", None):
            parts.append(f"at least {meta.min_length}")
    return ", ".join(parts)


def default_value(info, parent: BaseModel | None, name: str):
    """The field's default: the enclosing section's default instance decides when there is
    one (e.g. a problem kind's own default weights)."""
    if parent is not None:
        return getattr(parent, name)
    if info.is_required():
        return PydanticUndefined
    return info.get_default(call_default_factory=True)


def default_text(value) -> str:
    """The default as it would be written in YAML; 'required' when there is none."""
    if value is PydanticUndefined:
        return "required"
    if value == "":
        return '`""`'
    if value is None:
        return "null"
    if isinstance(value, BaseModel):
        dumped = value.model_dump(mode="json", exclude_defaults=False)
        if "type" in dumped and len(dumped) == 2:  # a constant signal
            return f"{dumped['value']:g}"
        return "see below" if dumped else "{}"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.6g}"
    if value in ({}, []):
        return "{}" if isinstance(value, dict) else "[]"
    return str(value)


def meaning(owner: type[BaseModel], name: str, info) -> str:
    """The field's description, else its NOTES entry (looked up along the model's bases)."""
    if info.description:
        return info.description
    for cls in owner.__mro__:
        note = NOTES.get(f"{cls.__name__}.{name}")
        if note:
            return note
    return ""


def walk(
    model: type[BaseModel],
    prefix: str = "",
    stop=(),
    seen: dict | None = None,
    parent: BaseModel | None = None,
    skip=(),
):
    """Rows (key path, type, default, meaning, owner) of a model and its nested sections; a
    section met again (e.g. `plant.overrides`) refers to its first listing. `parent` is the
    section's default instance, `skip` top-level fields listed elsewhere."""
    seen = {} if seen is None else seen
    names = sorted(model.model_fields, key=lambda n: n not in ("kind", "type"))
    for name in names:
        if name in skip:
            continue
        info = model.model_fields[name]
        path = f"{prefix}{name}"
        default = default_value(info, parent, name)
        annotation = info.annotation
        kind = type_name(annotation)
        bounds = _bounds(info)
        nested = [] if _is_signal(annotation) else _model_classes(annotation)
        nested = [m for m in nested if m not in stop]
        text = meaning(model, name, info)
        again = len(nested) == 1 and nested[0] in seen
        if again:
            text += f" (fields as `{seen[nested[0]]}.*`)"
        yield (
            path,
            f"{kind}, {bounds}" if bounds else kind,
            default_text(default),
            text.replace("|", "\\|"),
            f"{model.__name__}.{name}",
        )
        is_list = typing.get_origin(annotation) is list or any(
            typing.get_origin(a) is list for a in typing.get_args(annotation)
        )
        if len(nested) == 1 and not again:
            seen[nested[0]] = path
            child = default if isinstance(default, BaseModel) else None
            sub = f"{path}[]." if is_list else f"{path}."
            yield from walk(nested[0], sub, stop, seen, child)
        if len(nested) > 1 and all("type" in m.model_fields for m in nested):
            sub = f"{path}[]." if is_list else f"{path}."
            for member in nested:  # a section by `type` (valve, fault): each type's own fields
                tag = typing.get_args(member.model_fields["type"].annotation)[0]
                for row in walk(member, sub, stop, seen, None, skip=("type",)):
                    yield (row[0], row[1], row[2], f"(`type: {tag}`) {row[3]}", row[4])


def _table(rows) -> list[str]:
    lines = ["| key | type | default | unit / meaning |", "| --- | --- | --- | --- |"]
    for path, kind, default, text, _ in rows:
        lines.append(f"| `{path}` | {kind} | {default} | {text} |")
    return lines


def all_rows():
    """Every documented row, by table title: the three file kinds, the problem kinds, the
    signals (for the completeness test)."""
    import importlib

    from bmvsa_ocp.ocp import kinds
    from bmvsa_ocp.signals import Constant, Ramp, Sine, Square, Step, Table
    from bmvsa_ocp.spec import FileHeader

    kind_models = _model_classes(kinds.ProblemKind)  # every kind, in the union's order
    header = tuple(FileHeader.model_fields)
    tables = {"Every input file (problem, simulation, study)": list(walk(FileHeader))}
    for title, module, cls in SECTIONS:
        model = getattr(importlib.import_module(module), cls)
        tables[title] = list(walk(model, stop=kind_models, skip=header))
    for model in kind_models:
        literal = typing.get_args(model.model_fields["kind"].annotation)[0]
        tables[f"`problem.kind: {literal}`"] = list(walk(model, "problem."))
    for model in (Constant, Step, Ramp, Sine, Square, Table):
        literal = typing.get_args(model.model_fields["type"].annotation)[0]
        tables[f"signal `{{type: {literal}}}`"] = list(walk(model))
    return tables


def render() -> str:
    """The whole reference as Markdown (what sits between the page's markers)."""
    out = [
        BEGIN,
        "<!-- generated by scripts/field_reference.py from the pydantic models; "
        "edit the models (or its NOTES), then run it with --write -->",
    ]
    for title, rows in all_rows().items():
        out += ["", f"## {title}", "", *_table(rows)]
    out += ["", END]
    return "\n".join(out)


def replace_in(text: str, reference: str) -> str:
    """`text` with the part between the markers replaced by `reference`."""
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        raise ValueError(f"{PAGE.relative_to(ROOT)} has no {BEGIN} ... {END} markers")
    return pattern.sub(lambda _: reference, text)


def main(argv: list[str] | None = None) -> int:
    """Print the reference, write it into the page with --write, or check the page with --check."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    action = parser.add_mutually_exclusive_group()
    action.add_argument("--write", action="store_true", help="update the page in place")
    action.add_argument("--check", action="store_true", help="exit 1 if the page is not current")
    args = parser.parse_args(argv)
    reference = render()
    page = PAGE.read_text(encoding="utf-8")
    if args.write:
        PAGE.write_text(replace_in(page, reference), encoding="utf-8")
    elif args.check:
        if replace_in(page, reference) != page:
            print(
                f"{PAGE.relative_to(ROOT)} differs from the models: run "
                "`python3 scripts/field_reference.py --write`",
                file=sys.stderr,
            )
            return 1
        print(f"{PAGE.relative_to(ROOT)} is current")
    else:
        print(reference)
    return 0


if __name__ == "__main__":
    sys.exit(main())
