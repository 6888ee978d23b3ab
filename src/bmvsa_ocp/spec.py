"""Problem files: schema (pydantic), safe YAML loading, batch expansion, and clear errors.

A problem file has the sections `model`, `limits`, `transcription`, `problem` and optionally
`batch` and `codesign` (design fields as decision variables, `ocp/codesign.py`; see
docs/input-files.md). Every error — unreadable or malformed YAML, an unknown
key, a wrong type, a missing field, an impossible value, an initial state outside the limits —
becomes one `SpecError` naming the file, the key path and what was expected. All cases of a
batch are validated before anything is solved or written.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    create_model,
    field_validator,
)

from bmvsa_ocp.models.components import VALVE_TYPES, ModelComponents
from bmvsa_ocp.models.gas import GAS_LAWS, gas_pressure
from bmvsa_ocp.models.joint import stiffness_range
from bmvsa_ocp.ocp.codesign import CodesignSettings
from bmvsa_ocp.ocp.kinds import KIND_NAMES, Phases, PointToPoint, ProblemKind, Tracking
from bmvsa_ocp.ocp.phases import make_ocp
from bmvsa_ocp.ocp.problems import JointOcp, TranscriptionSettings
from bmvsa_ocp.params import PARAMETER_SETS, JointParameters, Limits
from bmvsa_ocp.sim.faults import FAULT_TYPES

_STRICT = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class SpecError(Exception):
    """A problem file that cannot be used; `str()` is the message for the user."""

    def __init__(self, file: str | Path, path: str, message: str) -> None:
        self.file, self.path, self.message = str(file), path, message
        where = f"{self.file}: {path}" if path else self.file
        super().__init__(f"{where}: {message}")


class ParameterOverrides(BaseModel):
    """Any field of `JointParameters`, SI units; positivity where physics needs it. Not τ_th:
    a file gives it as `model.thermal_time_constant`, with the gas law that reads it."""

    model_config = _STRICT
    pulley_radius: float | None = Field(None, gt=0)
    piston_mass: float | None = Field(None, gt=0)
    viscous_damping: float | None = Field(None, ge=0)
    piston_area: float | None = Field(None, gt=0)
    gas_constant: float | None = Field(None, gt=0)
    hpa_volume: float | None = Field(None, gt=0)
    polytropic_exponent: float | None = Field(None, ge=1.0, le=1.67)
    cable_pretension: float | None = Field(None, ge=0)
    link_inertia: float | None = Field(None, ge=0)
    link_mass: float | None = Field(None, ge=0)
    link_com_distance: float | None = Field(None, ge=0)
    gravity: float | None = Field(None, ge=0)
    mid_stroke: float | None = Field(None, gt=0)
    theta_mid: float | None = None
    link_length: float | None = Field(None, gt=0)


#: Why `gas_law: polytropic` is not accepted in input files.
POLYTROPIC_RETIRED = (
    "gas_law: polytropic is retired in input files: its law P = P0 (v0/v)^n, referenced to the "
    "precharge, treats slow charging through the valves as adiabatic (at v0/4 it gives 4^n P0 "
    "instead of 4 P0); expected isothermal, or thermal with thermal_time_constant [s] (fast "
    "motion adiabatic, slow charging isothermal)"
)


def _no_polytropic(value):
    if value == "polytropic":
        raise ValueError(POLYTROPIC_RETIRED)
    return value


class ModelSpec(ModelComponents):
    """The model section: a named parameter set, overrides, and the physics components
    (`models.components.ModelComponents`: gas_law, thermal_time_constant, valve, friction,
    line, cable)."""

    model_config = _STRICT
    parameters: str = Field("lugo2019", description="a named parameter set")
    overrides: ParameterOverrides = ParameterOverrides()
    gas_law: Literal["isothermal", "thermal"] = Field(
        "isothermal",
        description="isothermal (eq. 2), or thermal (gas temperature states, "
        "`thermal_time_constant`); polytropic is retired",
    )

    _gas_law_in_files = field_validator("gas_law", mode="before")(_no_polytropic)

    def components(self) -> ModelComponents:
        """The physics components of this section."""
        return ModelComponents(**{k: getattr(self, k) for k in ModelComponents.model_fields})

    @field_validator("parameters")
    @classmethod
    def _known_set(cls, v: str) -> str:
        if v not in PARAMETER_SETS:
            raise ValueError(f"unknown parameter set {v!r}; known: {sorted(PARAMETER_SETS)}")
        return v

    def joint_parameters(self) -> JointParameters:
        """The parameter set with the overrides applied, and the components' numbers that
        are parameters (τ_th of a thermal gas, `ModelComponents.into_parameters`)."""
        base = PARAMETER_SETS[self.parameters]
        return self.into_parameters(
            base.with_values(**self.overrides.model_dump(exclude_none=True))
        )


class LimitsSpec(BaseModel):
    """The limits section (docs/physics.md#limits); unset gas-volume and pressure limits follow from
    the parameters."""

    model_config = _STRICT
    gas_volume_min: float | None = Field(None, gt=0, description="m³, default v0/4")
    gas_volume_max: float | None = Field(None, gt=0, description="m³, default v0")
    stroke_min: float = 0.0
    stroke_max: float = Field(0.15, gt=0)
    flow_max: float = Field(Limits().flow_max, gt=0, description="m³/s")
    tension_min: float = Field(0.0, ge=0)
    pressure_max: float | None = Field(None, gt=0, description="Pa, default implied by v_min")
    gas_pressure_min_ratio: float | None = Field(
        None,
        ge=1,
        le=4,
        description="bladder bound in operation: P ≥ ratio × P0 (typically 1.1), i.e. "
        "v ≤ v0 ratio^(−1/n); null: none",
    )

    def limits(self) -> Limits:
        """These limits as a `Limits` object (defaults unresolved)."""
        return Limits(**self.model_dump())


class OutputSpec(BaseModel):
    """What is written besides the tables."""

    model_config = _STRICT
    plots: bool = True


_KEY_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def _key_paths(v: dict) -> dict:
    for key in v:
        if not _KEY_PATH.match(key):
            raise ValueError(
                f"{key!r} is not a dotted key path (expected e.g. 'problem.stiffness')"
            )
    return v


class BatchCase(BaseModel):
    """One explicit case of a batch: a name and dotted-path overrides."""

    model_config = _STRICT
    name: str = Field(pattern=r"^[A-Za-z0-9_.=+-]+$", min_length=1)
    set: dict[str, Any] = Field(default_factory=dict, description="dotted key path -> value")

    @field_validator("set")
    @classmethod
    def _dotted(cls, v):
        return _key_paths(v)


class BatchSpec(BaseModel):
    """How a file expands into cases: a cartesian sweep and/or explicit cases."""

    model_config = _STRICT
    sweep: dict[str, list[Any]] = Field(default_factory=dict)
    cases: list[BatchCase] = Field(default_factory=list)

    @field_validator("sweep")
    @classmethod
    def _non_empty(cls, v):
        for key, values in v.items():
            if not values:
                raise ValueError(f"sweep over {key!r} has no values")
        return _key_paths(v)


class FileHeader(BaseModel):
    """What every input file has: a name, a description, the model and the limits."""

    model_config = _STRICT
    name: str | None = Field(None, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    model: ModelSpec = ModelSpec()
    limits: LimitsSpec = LimitsSpec()


class ProblemFile(FileHeader):
    """The whole file (one case; `batch` expands it into several)."""

    transcription: TranscriptionSettings = TranscriptionSettings()
    problem: ProblemKind
    batch: BatchSpec | None = None
    codesign: CodesignSettings | None = Field(
        None, description="design fields as decision variables (co-design); default: none"
    )
    output: OutputSpec = OutputSpec()


@dataclass
class Case:
    """One resolved, validated case of a problem file."""

    name: str
    spec: ProblemFile
    ocp: JointOcp
    overrides: dict[str, Any]


@dataclass
class Batch:
    """A loaded problem file: its name, source and cases in solve order."""

    name: str
    source: Path
    spec: ProblemFile
    raw: dict
    cases: list[Case]


# ---------------------------------------------------------------------------- loading
def _read_yaml(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(path, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(path, "", f"cannot read file ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise SpecError(path, where, f"malformed YAML: {problem}") from None
    except RecursionError:
        raise SpecError(path, "", "malformed YAML: nested too deeply") from None
    if not isinstance(data, dict):
        raise SpecError(path, "", f"expected a mapping of sections at the top, got {_kind(data)}")
    return data


_FLOAT_MAX = float(np.finfo(float).max)  # a Python float: compares with any int exactly


def _check_finite(file: Path, node, loc: tuple = ()) -> None:
    """No `.inf` / `.nan` anywhere: every number of a problem file is a finite quantity."""
    if isinstance(node, float) and not math.isfinite(node):
        raise SpecError(file, _format_loc(loc), f"expected a finite number, got {node}")
    if isinstance(node, int) and abs(node) > _FLOAT_MAX:
        raise SpecError(file, _format_loc(loc), "expected a finite number, got a huge integer")
    if isinstance(node, dict):
        for key, value in node.items():
            _check_finite(file, value, (*loc, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            _check_finite(file, value, (*loc, i))


def _kind(value) -> str:
    return "nothing" if value is None else type(value).__name__


def _format_loc(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            key = str(part) if str(part).strip() == str(part) != "" else repr(part)  # '', ' x'
            out += ("." if out else "") + key
    return out


_UNION_TAGS = frozenset(
    set(KIND_NAMES)
    | {"constant", "step", "ramp", "sine", "square", "table"}
    | set(FAULT_TYPES)
    | set(VALVE_TYPES)
)


_EXPECTED_TAGS = {
    "kind": ", ".join(repr(k) for k in KIND_NAMES),
    "type": "'constant', 'step', 'ramp', 'sine', 'square', 'table'",
}
#: ... and where a union that is not a signal has no tag, its tags, by the field holding it
_EXPECTED_TAGS_OF_FIELD = {"faults": ", ".join(repr(k) for k in FAULT_TYPES)}


def _expected_tags(what: str, loc: tuple) -> str:
    """The tags a union at `loc` without a (known) tag expects."""
    keys = [part for part in loc if isinstance(part, str)]
    if keys and keys[-1] in _EXPECTED_TAGS_OF_FIELD:
        return _EXPECTED_TAGS_OF_FIELD[keys[-1]]
    return _EXPECTED_TAGS.get(what, "?")


def _is_union_tag(node, part) -> bool:
    """Whether `part` is the tag pydantic inserted for the tagged union `node` (the input there)."""
    if not isinstance(part, str) or part not in _UNION_TAGS:
        return False
    if isinstance(node, dict):
        return part in (node.get("kind"), node.get("type"))
    return part == "constant" and isinstance(node, int | float) and not isinstance(node, bool)


def _clean_loc(loc: tuple, data) -> tuple:
    """Drop pydantic's union tags (e.g. 'point_to_point', 'constant') and validator names from a
    location, walking the input `data` alongside: a real key of the same name as a tag (e.g.
    `transcription.step`) is kept."""
    out: list = []
    node, tag_dropped = data, False
    for part in loc:
        if isinstance(part, str) and "(" in part:
            continue  # e.g. 'function-before[_coerce(), tagged-union[...]]', never a key
        if part == "[key]":
            continue  # pydantic's mark of an error in a mapping's key: the key names it
        if not tag_dropped and _is_union_tag(node, part):
            tag_dropped = True
            continue
        out.append(part)
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            node = None
        tag_dropped = False
    return tuple(out)


def _validation_error(path: Path, exc: ValidationError, data, prefix: str = "") -> SpecError:
    err = exc.errors()[0]
    clean = _clean_loc(tuple(err["loc"]), data)
    loc = prefix + _format_loc(clean)
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] == "missing":
        msg = "required field is missing"
    elif err["type"] in ("union_tag_invalid", "union_tag_not_found"):
        # the location is the union's mapping; name its `kind` / `type` key itself
        ctx = err.get("ctx", {})
        what = str(ctx.get("discriminator", "type")).strip("'")
        loc += f".{what}" if loc and not loc.endswith(" ") else what
        expected = ctx.get("expected_tags") or _expected_tags(what, clean)
        if err["type"] == "union_tag_invalid":
            msg = f"unknown {what} {ctx.get('tag')!r}; expected one of {expected}"
        else:
            msg = f"required field is missing; expected one of {expected}"
    if "input" in err and err["type"] not in (
        "missing",
        "extra_forbidden",
        "union_tag_invalid",
        "union_tag_not_found",
    ):
        msg += f" (got {err['input']!r})"[:200]
    return SpecError(path, loc, msg)


def _set_path(data: dict, dotted: str, value, file: Path, where: str) -> None:
    keys = dotted.split(".")
    node = data
    for key in keys[:-1]:
        child = node.get(key)
        if child is None:
            child = node[key] = {}
        if not isinstance(child, dict):
            raise SpecError(file, where, f"{key!r} in {dotted!r} is not a section")
        node = child
    node[keys[-1]] = value


def _case_label(overrides: dict) -> str:
    parts = []
    for key, value in overrides.items():
        leaf = key.split(".")[-1]
        text = f"{value:g}" if isinstance(value, float) else str(value)
        parts.append(f"{leaf}={text}")
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "__".join(parts)) or "case"


def _expand(raw: dict, batch: BatchSpec | None) -> list[tuple[str, dict]]:
    if batch is None or (not batch.sweep and not batch.cases):
        return [("case", {})]
    variants: list[tuple[str, dict]] = []
    if batch.sweep:
        keys = list(batch.sweep)
        for combo in itertools.product(*(batch.sweep[k] for k in keys)):
            ov = dict(zip(keys, combo, strict=True))
            variants.append((_case_label(ov), ov))
    for case in batch.cases:
        variants.append((case.name, dict(case.set)))
    return variants


def _check_size(file: Path, prefix: str, spec: ProblemFile, ocp: JointOcp) -> None:
    """The NLP's size from the grid, before anything is built: above
    `transcription.max_variables`, a clear error naming the field that sets the grid."""
    t = spec.transcription
    n = ocp.intervals
    model = ocp.model
    count = t.variable_count(n, model.nx, model.nu)
    if count <= t.max_variables:
        return
    field = "step" if t.step is not None and not ocp.free_time else "intervals"
    given = f"step = {t.step:g} s over {ocp.duration:g} s" if field == "step" else f"N = {n}"
    memory = count * 8 * 60 / 1e9  # ~60 doubles of KKT and work per variable (measured order)
    raise SpecError(
        file,
        f"{prefix}transcription.{field}",
        f"{given} gives {n:,} intervals, an NLP of about {count:,.0f} variables "
        f"(~{memory:.3g} GB), above transcription.max_variables = {t.max_variables:,}; "
        "expected a coarser grid (or a larger max_variables)",
    )


def _check_physics(file: Path, prefix: str, spec: ProblemFile, ocp: JointOcp) -> None:
    """Cross-field checks pydantic cannot make on one field: limits and the initial state."""
    _check_size(file, prefix, spec, ocp)
    kind = spec.problem
    for key in ("stiffness", "stiffness_ref"):
        target = getattr(kind, key, None)
        if target is not None and target.minimum <= 0:
            raise SpecError(
                file,
                f"{prefix}problem.{key}",
                f"expected a joint stiffness target > 0 N m/rad at all times, "
                f"got one down to {target.minimum:.4g}",
            )
    params = ocp.params
    raw_limits = spec.limits.limits()
    resolved = raw_limits.resolved(params, ocp.components)
    for err in resolved.check():
        key = err.split(" ")[0]
        raise SpecError(file, f"{prefix}limits.{key}", err)
    if resolved.gas_volume_max > params.hpa_volume * (1 + 1e-12):
        raise SpecError(
            file,
            f"{prefix}limits.gas_volume_max",
            f"must not exceed the HPA volume v0 = {params.hpa_volume} m³",
        )
    p_floor = gas_pressure(
        resolved.gas_volume_max,
        params.gas_constant,
        params.hpa_volume,
        params.polytropic_exponent,
        ocp.components.static_gas_law,
    )
    if resolved.pressure_max < p_floor * (1 - 1e-9):
        raise SpecError(
            file,
            f"{prefix}limits.pressure_max",
            f"expected at least the gas pressure at gas_volume_max, {p_floor:.4g} Pa "
            f"(no state can respect a lower limit), got {resolved.pressure_max:.4g}",
        )
    if ocp.free_initial or spec.codesign is not None:
        return  # the solver chooses the initial equilibrium; if none exists, the solve says so
    try:
        x0 = ocp.initial_state()
    except (ValueError, RuntimeError) as exc:
        raise SpecError(file, f"{prefix}problem.initial", f"no equilibrium state: {exc}") from None
    if not np.all(np.isfinite(x0)):
        raise SpecError(file, f"{prefix}problem.initial", "no finite equilibrium state exists")
    model_out = _initial_outputs(ocp, x0)
    lo, hi = stiffness_range(params, raw_limits, components=ocp.components)
    k0 = kind.initial.stiffness
    if k0 is not None and not (lo * (1 - 1e-9) <= k0 <= hi * (1 + 1e-9)):
        raise SpecError(
            file,
            f"{prefix}problem.initial.stiffness",
            f"expected a joint stiffness within the reachable range {lo:.4g} to {hi:.4g} N m/rad "
            f"(all gas volumes within [{resolved.gas_volume_min:.4g}, "
            f"{resolved.gas_volume_max:.4g}] m³), got {k0:.4g}",
        )
    tol = 1e-9 * params.hpa_volume
    for name in ("v11", "v12", "v21", "v22"):
        v = model_out[name]
        if not (resolved.gas_volume_min - tol <= v <= resolved.gas_volume_max + tol):
            raise SpecError(
                file,
                f"{prefix}problem.initial",
                f"initial gas volume {name} = {v:.4g} m³ is outside "
                f"[{resolved.gas_volume_min:.4g}, {resolved.gas_volume_max:.4g}] m³ "
                f"(reachable joint stiffness {lo:.4g} to {hi:.4g} N m/rad)",
            )
    if kind.initial.theta is not None:
        theta_key = "problem.initial.theta"
    else:
        theta_key = {Tracking: "problem.theta_ref", Phases: "problem.initial.theta"}.get(
            type(kind), "problem.theta_start"
        )
    for name in ("x1", "x2"):
        x = model_out[name]
        if not (resolved.stroke_min <= x <= resolved.stroke_max):
            raise SpecError(
                file,
                f"{prefix}{theta_key}",
                f"initial piston position {name} = {x:.4g} m is outside the stroke "
                f"[{resolved.stroke_min}, {resolved.stroke_max}] m",
            )
    for name in ("P11", "P12", "P21", "P22"):
        if model_out[name] > resolved.pressure_max * (1 + 1e-9):
            raise SpecError(
                file,
                f"{prefix}problem.initial",
                f"initial gas pressure {name} = {model_out[name]:.4g} Pa is above "
                f"limits.pressure_max = {resolved.pressure_max:.4g} Pa; expected a softer "
                "initial state or a higher pressure_max",
            )
    for name in ("T1", "T2"):
        if model_out[name] < resolved.tension_min - 1e-9:
            raise SpecError(
                file,
                f"{prefix}problem.initial.preload_force",
                f"initial cable tension {name} = {model_out[name]:.4g} N is below "
                f"tension_min = {resolved.tension_min} N; add pre-load",
            )


def _check_codesign(file: Path, prefix: str, spec: ProblemFile) -> None:
    """What co-design cannot take: a free horizon, absolute gas-volume limits while v0 is
    designed, τ_th without a thermal gas, a fixed initial stiffness or pre-load (the design
    chooses its initial equilibrium)."""
    if not isinstance(spec.problem, Tracking | PointToPoint):
        raise SpecError(
            file,
            f"{prefix}problem.kind",
            "co-design needs a fixed horizon and an initial equilibrium of the design: "
            f"expected 'tracking' or 'point_to_point', got {spec.problem.kind!r}",
        )
    for key in ("gas_volume_min", "gas_volume_max"):
        if spec.codesign.hpa_volume is not None and getattr(spec.limits, key) is not None:
            raise SpecError(
                file,
                f"{prefix}limits.{key}",
                "under co-design the gas-volume limits follow the designed v0 (v0/4 and v0); "
                "expected it unset",
            )
    if spec.codesign.thermal_time_constant is not None and spec.model.gas_law != "thermal":
        raise SpecError(
            file,
            f"{prefix}codesign.thermal_time_constant",
            "τ_th is the time constant of the gas's heat exchange, which only gas_law: thermal "
            f"has: expected model.gas_law: thermal, got {spec.model.gas_law}",
        )
    for key in ("stiffness", "preload_force"):
        if getattr(spec.problem.initial, key) is not None:
            raise SpecError(
                file,
                f"{prefix}problem.initial.{key}",
                "under co-design the initial equilibrium is a decision (within all limits and "
                "the stiffness band); expected it unset",
            )


def _optional_components() -> dict:
    """Every component field of `ModelSpec` (as files spell it), optional: null = the model's."""
    fields = {}
    for name in ModelComponents.model_fields:
        info = ModelSpec.model_fields[name]
        ann = info.annotation
        if info.discriminator is not None:
            ann = Annotated[ann, Field(discriminator=info.discriminator)]
        ann = Annotated[(ann | None, *info.metadata)] if info.metadata else ann | None
        fields[name] = (ann, Field(None, description=f"the plant's `{name}`; null: the model's"))
    return fields


#: The components of a simulation's plant (`plant:`): the same keys as `model:`, each null by
#: default (the model's), derived from `ModelComponents` so that a new component is a plant key
#: without being listed again.
PlantComponents = create_model("PlantComponents", __config__=_STRICT, **_optional_components())


def check_components(file, where: str, components: ModelComponents, params) -> None:
    """What the components ask of the parameters: a polytropic exponent only where a law
    uses it, a link inertia under elastic cables (the link is its own degree of freedom)."""
    if params.polytropic_exponent != 1.0:
        raise SpecError(
            file,
            f"{where}.overrides.polytropic_exponent",
            "expected 1 (unset): no gas law of an input file uses it (" + POLYTROPIC_RETIRED + ")",
        )
    if components.cable is not None and params.link_inertia <= 0:
        raise SpecError(
            file,
            f"{where}.cable",
            "elastic cables make the link a degree of freedom of its own: expected "
            f"{where}.overrides.link_inertia > 0 kg m² (Table I lumps it into the pistons)",
        )


def _initial_outputs(ocp: JointOcp, x0) -> dict[str, float]:
    from bmvsa_ocp.models.joint import JointModel

    model = JointModel(ocp.components)
    d = ocp.disturbance(0.0)[:, 0]
    y = np.array(model.outputs(x0, np.zeros(model.nu), d, ocp.params.vector())).ravel()
    return {n: float(y[i]) for i, n in enumerate(model.output_names)}


def _make_case(file: Path, name: str, raw: dict, overrides: dict, prefix: str) -> Case:
    data = copy.deepcopy(raw)
    data.pop("batch", None)
    for key, value in overrides.items():
        _set_path(data, key, value, file, prefix + key)
    try:
        spec = ProblemFile.model_validate(data)
    except ValidationError as exc:
        raise _validation_error(file, exc, data, prefix) from None
    params = spec.model.joint_parameters()
    check_components(file, prefix + "model", spec.model.components(), params)
    if spec.codesign is not None:
        _check_codesign(file, prefix, spec)
    try:
        ocp = make_ocp(
            spec.problem,
            params,
            spec.limits.limits(),
            spec.transcription,
            spec.model.components(),
            spec.codesign,
        )
        # under co-design: the design guess, from which the solve starts, must be usable
        start = ocp if spec.codesign is None else ocp.at_design(ocp.design_guess())
        _check_physics(file, prefix, spec, start)
    except ArithmeticError as exc:  # overflow or division by zero: extreme magnitudes
        given = spec.model.overrides.model_dump(exclude_none=True)
        raise SpecError(
            file,
            f"{prefix}{'model.overrides' if given else 'limits'}",
            f"these parameters and limits are out of a computable range ({exc}); "
            "expected physically sized values in SI units (see model.overrides and limits)",
        ) from None
    return Case(name, spec, ocp, overrides)


def read_file(path: Path, schema: type[BaseModel]) -> tuple[dict, BaseModel]:
    """The raw mapping and the validated model of an input file of any kind (problem,
    simulation, study); every problem becomes a `SpecError`."""
    raw = _read_yaml(path)
    _check_finite(path, raw)
    try:
        return raw, schema.model_validate(raw)
    except ValidationError as exc:
        raise _validation_error(path, exc, raw) from None


def load(path: str | Path) -> Batch:
    """Read, validate and expand a problem file. Raises `SpecError` on any problem."""
    path = Path(path)
    raw, top = read_file(path, ProblemFile)
    cases = []
    seen = set()
    variants = _expand(raw, top.batch)
    n_swept = len(variants) - (len(top.batch.cases) if top.batch else 0)
    for i, (name, overrides) in enumerate(variants):
        if name in seen:
            where = "batch.sweep" if i < n_swept else f"batch.cases[{i - n_swept}].name"
            raise SpecError(path, where, f"duplicate case name {name!r}")
        seen.add(name)
        prefix = f"batch case {name!r}: " if overrides else ""
        cases.append(_make_case(path, name, raw, overrides, prefix))
    return Batch(top.name or path.stem, path, top, raw, cases)


__all__ = ["GAS_LAWS", "Batch", "Case", "ProblemFile", "SpecError", "load"]
