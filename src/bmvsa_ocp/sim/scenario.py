"""Closed-loop simulation files (`bmvsa-ocp simulate FILE`): schema and loading.

Sections: `model` (the controllers' nominal model, as in problem files), `plant` (the simulated
joint: mismatch by overrides or scale factors, gas law, integrator), `limits`, `scenario`
(references, external moment, initial state, duration, faults: `sim/faults.py`), `sensors`,
`controllers` (one case each, compared in the same figures), `output`. Errors are `SpecError`s
like problem files'.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from bmvsa_ocp.control.nmpc import DEFAULT_WEIGHTS, NmpcController, NmpcSettings
from bmvsa_ocp.control.paper import JointReference, PaperController
from bmvsa_ocp.control.passive import PassiveController
from bmvsa_ocp.control.screening import FaultScreen
from bmvsa_ocp.models.components import COMPONENT_PARAMETERS, ModelComponents
from bmvsa_ocp.models.joint import equilibrium_state, joint_model, least_preload
from bmvsa_ocp.models.leak import with_clock
from bmvsa_ocp.ocp.condensed import CONDENSED_QPSOLS, SLACK_MODES
from bmvsa_ocp.ocp.kinds import InitialState, Objective
from bmvsa_ocp.params import PARAMETER_NAMES, JointParameters, Limits, PaperGains
from bmvsa_ocp.signals import Signal
from bmvsa_ocp.sim.closed_loop import PlantSettings, SensorSettings
from bmvsa_ocp.sim.faults import Fault, fault_problems, gas_leaks
from bmvsa_ocp.sim.stiffness import StiffnessProbe
from bmvsa_ocp.spec import (
    BatchCase,
    FileHeader,
    OutputSpec,
    ParameterOverrides,
    PlantComponents,
    SpecError,
    _no_polytropic,
    _set_path,
    _validation_error,
    check_components,
    read_file,
)

_STRICT = ConfigDict(extra="forbid", frozen=True, validate_default=True)
_NMPC = NmpcSettings()  # the defaults of the file's nmpc section


class PlantSpec(PlantComponents):
    """The simulated joint. Defaults: the controllers' model, exactly (no mismatch)."""

    model_config = _STRICT
    overrides: ParameterOverrides = ParameterOverrides()
    scale: dict[str, float] = Field(
        default_factory=dict, description="parameter name -> factor on the model's value"
    )
    integrator: Literal["cvodes", "rk4"] = "cvodes"
    tolerance: float = Field(1e-9, gt=0, le=1e-3)
    substeps: int = Field(1, ge=1, le=1000)
    valve_saturation: bool = True
    cable_slack: Literal["stop", "flag"] = Field(
        "stop",
        description="when a cable would push (tension < 0, outside the rigid-cable model): "
        "`stop` the run there, or `flag` it and go on",
    )

    _gas_law_in_files = field_validator("gas_law", mode="before")(_no_polytropic)

    def components(self, model: ModelComponents) -> ModelComponents:
        """The plant's components: the model's, with those this section names replaced (the
        plant may carry more physics than the controllers' model)."""
        given = {k: getattr(self, k) for k in ModelComponents.model_fields}
        given = {k: v for k, v in given.items() if v is not None}
        if "gas_law" in given and given["gas_law"] != "thermal":
            given.setdefault("thermal_time_constant", None)
        merged = {**{k: getattr(model, k) for k in ModelComponents.model_fields}, **given}
        if merged["gas_law"] != "thermal":
            merged["thermal_time_constant"] = None
        return ModelComponents(**merged)

    @model_validator(mode="after")
    def _known_scales(self):
        for key, factor in self.scale.items():
            if key in COMPONENT_PARAMETERS:
                raise ValueError(f"{key} is a component's: give plant.{key}, not a scale")
            if key not in PARAMETER_NAMES:
                raise ValueError(f"unknown parameter {key!r} in scale; known: {PARAMETER_NAMES}")
            if factor <= 0:
                raise ValueError(f"scale factor of {key!r} must be > 0, got {factor}")
        return self


class ScenarioSpec(BaseModel):
    """What the joint is asked to do: references, external moment, initial state, duration."""

    model_config = _STRICT
    duration: float = Field(gt=0, le=3600, description="s")
    theta_ref: Signal
    stiffness_ref: Signal
    tau_ext: Signal = 0.0
    initial: InitialState = Field(default_factory=InitialState)
    stiffness_probe: StiffnessProbe | None = Field(
        None,
        description="a small multisine moment added to tau_ext; the run then reports the "
        "dynamic stiffness K_app(jω) (dynamic_stiffness.csv/.png)",
    )
    faults: list[Fault] = Field(
        default_factory=list,
        description="faults injected into the run, each `{type: valve_stuck | gauge_dropout | "
        "gauge_bias | gas_leak | encoder_glitch, time, …}` (docs/input-files.md#faults)",
    )


class SensorSpec(BaseModel):
    """What the controllers measure: encoder resolution, gauge noise, rate source, seed."""

    model_config = _STRICT
    encoder_resolution: float | None = Field(None, gt=0, description="rad per count")
    pressure_noise: float | None = Field(None, ge=0, description="σ of the gauges [Pa]")
    velocity: Literal["exact", "difference"] = "exact"
    seed: int = 0


class GainsSpec(BaseModel):
    """The gains of the paper's controller (Table I)."""

    model_config = _STRICT
    spring_gain: float = Field(2500.0, gt=0, description="K_E [N/m]")
    gamma: float = Field(-70.0, description="1/s; |γ| is used (Table I prints −70)")
    lam: float = Field(-100.0, description="1/s; |λ| is used (Table I prints −100)")


def _default_weights(i: int) -> str:
    return ", ".join(f"{w[i]:g} ({obj})" for obj, w in DEFAULT_WEIGHTS.items())


class NmpcWeights(BaseModel):
    """Weights of the NMPC's running cost; a weight left out is the objective's default
    (`control.nmpc.DEFAULT_WEIGHTS`)."""

    model_config = _STRICT
    theta: float | None = Field(
        None, ge=0, description=f"on (θ − θ_ref)² [1/rad²]; default {_default_weights(0)}"
    )
    stiffness: float | None = Field(
        None,
        ge=0,
        description=f"on (K_joint / K_joint_ref − 1)²; default {_default_weights(1)}",
    )
    flow: float | None = Field(
        None, ge=0, description=f"on Σ (q / 1e-5 m³/s)²; default {_default_weights(2)}"
    )
    rate: float | None = Field(
        None, ge=0, description=f"on θ̇² [s²/rad²] (damping); default {_default_weights(3)}"
    )
    co_contraction: float | None = Field(
        None,
        ge=0,
        description="on ((F1 + F2) / 2 / (S P0))², the mean piston force in precharge forces; "
        f"default {_default_weights(4)}",
    )

    def resolved(self, objective: str) -> tuple[float, float, float, float, float]:
        """(θ, stiffness, flow, rate, co-contraction), the defaults of `objective` where none
        is given."""
        given = (self.theta, self.stiffness, self.flow, self.rate, self.co_contraction)
        return tuple(
            d if g is None else g for g, d in zip(given, DEFAULT_WEIGHTS[objective], strict=True)
        )


class NmpcSpec(BaseModel):
    """The NMPC's horizon, transcription, weights and solver (control/nmpc.py); every default
    is `NmpcSettings`'s."""

    model_config = _STRICT
    horizon: int = Field(_NMPC.horizon, ge=2, le=400)
    horizon_duration: float | None = Field(
        _NMPC.horizon_duration,
        gt=0,
        description="the horizon's length [s] (null: horizon × sample_time); longer: the "
        "intervals grow geometrically from one sample time, so that a 1 kHz NMPC looks "
        "100 ms ahead with 20 intervals",
    )
    degree: int = Field(_NMPC.degree, ge=1, le=5)
    points: Literal["radau", "legendre"] = _NMPC.points
    path_points: Literal["all", "boundaries"] = Field(
        _NMPC.path_points, description="where gas-volume, stroke and tension rows are imposed"
    )
    weights: NmpcWeights = NmpcWeights()
    soft_weight: float = Field(
        _NMPC.soft_weight, gt=0, description="exact-penalty weight on slacks"
    )
    solver: Literal["ipopt", "fatrop", "sqp_rti", "rti_condensed", "rti_riccati"] = Field(
        _NMPC.solver,
        description="`sqp_rti` (one SQP iteration a sample, sparse QP), `rti_condensed` (one "
        "Gauss-Newton iteration condensed onto the flows, dense QP: ocp/condensed.py), "
        "`rti_riccati` (one Gauss-Newton iteration on the stage-wise QP, a Riccati interior "
        "point in C: ocp/riccati_rti.py), or `ipopt`/`fatrop` to convergence",
    )
    qpsol: Literal[
        "qrqp", "hpipm", "osqp", "highs", "qpoases", "proxqp", "daqp", "daqp+qpoases"
    ] = Field(
        _NMPC.qpsol,
        description="QP solver of sqp_rti (sparse) or rti_condensed (qpoases, daqp, "
        "daqp+qpoases: dense)",
    )
    condensed_slacks: Literal[SLACK_MODES] = Field(
        _NMPC.condensed_slacks,
        description="rti_condensed: one slack per soft row over the horizon (`row`, an L∞ "
        "exact penalty) or per row and point (`point`, as the NLP)",
    )
    sqp_iterations: int = Field(
        _NMPC.sqp_iterations, ge=1, le=50, description="SQP iterations per sample (sqp_rti)"
    )
    jit: bool = Field(_NMPC.jit, description="JIT-compile the solver (C, cached per machine)")
    compiled_step: bool = Field(
        _NMPC.compiled_step,
        description="run steady samples as one call of the compiled step (codegen/compiled.py; "
        "where the C step covers the controller, else the Python step)",
    )
    fallback_steps: int = Field(
        _NMPC.fallback_steps,
        ge=0,
        le=400,
        description="failed steps in a row that apply the shifted last plan; then valves closed",
    )
    disturbance: Literal["estimate", "preview"] = _NMPC.disturbance
    estimator: Literal["observer", "ekf"] = Field(
        _NMPC.estimator,
        description="`observer` (gas law, measured rate, momentum observer) or `ekf` (θ̇ and "
        "τ_ext from the encoder and the gauges, control/ekf.py)",
    )
    ekf_encoder_resolution: float = Field(
        _NMPC.ekf_encoder_resolution, gt=0, description="the EKF's encoder resolution [rad]"
    )
    ekf_gauge_noise: float = Field(
        _NMPC.ekf_gauge_noise, gt=0, description="the EKF's gauge σ [Pa]"
    )
    fault_diagnosis: bool | None = Field(
        _NMPC.fault_diagnosis,
        description="detect, isolate and accommodate faults from the residuals "
        "(control/diagnosis.py; ideal-component models); null: on when scenario.faults "
        "injects any",
    )
    observer_gain: float = Field(
        _NMPC.observer_gain, gt=0, description="moment observer bandwidth [1/s]"
    )
    oil_observer_gain: float | None = Field(
        _NMPC.oil_observer_gain,
        gt=0,
        description="rate [1/s] pulling the flow-predicted oil volumes to the gauges' "
        "(null: gauges as they are)",
    )
    moment_bound: float | None = Field(
        _NMPC.moment_bound,
        ge=0,
        description="largest |τ_ext| [N m] the joint is to meet: sizes the reference "
        "governor and the cables' reserve (null: the scenario's largest moment)",
    )
    governor: bool = Field(
        _NMPC.governor,
        description="clip θ_ref, K_ref into what the design holds under ±moment_bound",
    )
    tightening_memory: float | None = Field(
        _NMPC.tightening_memory,
        gt=0,
        description="s over which the measured one-step prediction error that tightens the "
        "soft limits is forgotten (null: no tightening)",
    )
    tension_margin: float = Field(
        _NMPC.tension_margin,
        ge=0,
        description="N kept above T_min on top of the derived reserve (soft)",
    )
    gas_volume_margin: float = Field(
        _NMPC.gas_volume_margin,
        ge=0,
        lt=0.25,
        description="fixed back-off off both gas-volume limits, fraction of v0, on top of "
        "the measured one",
    )

    @model_validator(mode="after")
    def _qp_solver_fits(self):
        dense = self.qpsol in CONDENSED_QPSOLS
        if self.solver == "rti_condensed" and not dense:
            raise ValueError(
                f"solver rti_condensed solves a dense QP: qpsol one of {list(CONDENSED_QPSOLS)}"
            )
        if self.solver != "rti_condensed" and self.qpsol == "daqp+qpoases":
            raise ValueError("qpsol daqp+qpoases is rti_condensed's (solver: rti_condensed)")
        if self.solver == "rti_riccati":
            for name in ("qpsol", "sqp_iterations"):
                if getattr(self, name) != getattr(_NMPC, name):
                    raise ValueError(
                        f"{name} is sqp_rti's: solver rti_riccati takes one iteration a sample "
                        "on its own stage QP (set solver: sqp_rti to choose them)"
                    )
        return self

    def settings(self, sample_time: float, objective: str) -> NmpcSettings:
        """These fields as the controller's `NmpcSettings`, for `objective`."""
        fields = self.model_dump(exclude={"weights"})
        return NmpcSettings(
            sample_time=sample_time,
            objective=objective,
            weights=self.weights.resolved(objective),
            **fields,
        )


class ControllerSpec(BaseModel):
    """One controller of a simulation file: its type, sample time and settings."""

    model_config = _STRICT
    name: str = Field(pattern=r"^[A-Za-z0-9_.=+-]+$")
    type: Literal["paper", "exact", "nmpc", "passive"]
    objective: Objective | None = Field(
        None,
        description="`equilibrium`: θ_d and K_d are the rest angle and stiffness, a moment "
        "deflects the joint by ≈ τ_ext/K_d; `position`: θ held on θ_d (the moment rejected, or "
        "met by the paper's fixed virtual spring); default: position for paper, equilibrium "
        "for exact, nmpc and passive",
    )
    sample_time: float | None = Field(
        None, gt=0, le=0.1, description="s; default 1 ms (paper, exact, passive), 5 ms (nmpc)"
    )
    gains: GainsSpec = GainsSpec()
    preload_force: float = Field(0.0, ge=0, description="RJC co-contraction F_pre [N]")
    fault_diagnosis: bool | None = Field(
        None,
        description="paper and exact: detect faults from the residuals and screen the "
        "measurement (control/screening.py); null: on when scenario.faults injects any and "
        "the model is the ideal one (an NMPC's is nmpc.fault_diagnosis)",
    )
    nmpc: NmpcSpec = NmpcSpec()

    @model_validator(mode="after")
    def _diagnosis_is_the_laws(self):
        if self.fault_diagnosis is not None and self.type not in ("paper", "exact"):
            where = "nmpc.fault_diagnosis" if self.type == "nmpc" else "not for a passive joint"
            raise ValueError(f"fault_diagnosis is the paper-type controllers' ({where})")
        return self

    @model_validator(mode="after")
    def _passive_rests(self):
        if self.type == "passive" and self.objective == "position":
            raise ValueError("a passive joint (valves closed) cannot hold a position")
        return self

    @model_validator(mode="after")
    def _horizon_spans_its_intervals(self):
        length = self.nmpc.horizon_duration
        if self.type == "nmpc" and length is not None and length < self.nmpc.horizon * self.dt:
            raise ValueError(
                f"nmpc.horizon_duration {length:g} s is shorter than nmpc.horizon × sample_time "
                f"({self.nmpc.horizon} × {self.dt:g} s): intervals shorter than a sample"
            )
        return self

    @property
    def resolved_objective(self) -> str:
        """The objective, or the type's default: `position` for the paper's controller as
        printed (the reproduction), `equilibrium` for the others (a joint that shows the world
        the stiffness it is asked for, docs/physics.md#felt-stiffness)."""
        if self.objective is not None:
            return self.objective
        return "position" if self.type == "paper" else "equilibrium"

    @property
    def dt(self) -> float:
        """The sample time [s]: given, or 1 ms (paper, exact, passive) / 5 ms (nmpc)."""
        if self.sample_time is not None:
            return self.sample_time
        return 5e-3 if self.type == "nmpc" else 1e-3


class SimulationCase(BatchCase):
    """A scenario variant: a name, dotted-path overrides and, optionally, the case it is
    compared with (`changes.csv` lists what this case changes against that one)."""

    baseline: str | None = Field(
        None, description="another case's name: changes.csv lists the differences from it"
    )


class SimulationFile(FileHeader):
    """A closed-loop simulation file (see the module docstring)."""

    plant: PlantSpec = PlantSpec()
    scenario: ScenarioSpec
    sensors: SensorSpec = SensorSpec()
    controllers: list[ControllerSpec] = Field(min_length=1)
    cases: list[SimulationCase] = Field(
        default_factory=list, description="scenario variants: name + dotted-path overrides"
    )
    output: OutputSpec = OutputSpec()

    @model_validator(mode="after")
    def _unique_names(self):
        names = [c.name for c in self.controllers]
        if len(set(names)) != len(names):
            raise ValueError(f"controller names must be unique, got {names}")
        return self

    @model_validator(mode="after")
    def _known_baselines(self):
        names = [c.name for c in self.cases]
        for c in self.cases:
            if c.baseline is not None and (c.baseline not in names or c.baseline == c.name):
                raise ValueError(
                    f"case {c.name!r}: baseline {c.baseline!r} must name another case, one of "
                    f"{names}"
                )
        return self

    @model_validator(mode="after")
    def _probe_fits(self):
        probe, duration = self.scenario.stiffness_probe, self.scenario.duration
        if probe is not None:
            for c in self.controllers:
                for err in probe.check(duration, c.dt):
                    raise ValueError(f"scenario.stiffness_probe: {err} (controller {c.name!r})")
        return self


@dataclass
class Simulation:
    """A loaded simulation file, resolved into library objects."""

    name: str
    source: Path
    spec: SimulationFile
    model_params: JointParameters
    model_components: ModelComponents
    plant: PlantSettings
    limits: Limits
    sensors: SensorSettings
    x_init: np.ndarray
    #: the case this one is compared with (`SimulationCase.baseline`), if any
    baseline: str | None = None

    @property
    def faults(self) -> tuple:
        """The scenario's faults (`sim/faults.py`); its gas leaks are also in `plant`."""
        return tuple(self.spec.scenario.faults)

    def reference(self, t) -> np.ndarray:
        """The references [θ_ref; K_joint_ref] at times `t`."""
        s = self.spec.scenario
        t = np.asarray(t, dtype=float)
        return np.vstack([s.theta_ref(t), s.stiffness_ref(t)])

    def tau_ext(self, t) -> np.ndarray:
        """The external moment applied to the plant [N m]: the scenario's, plus the stiffness
        probe if there is one."""
        s = self.spec.scenario
        tau = np.asarray(s.tau_ext(t), dtype=float)
        return tau if s.stiffness_probe is None else tau + s.stiffness_probe(t)

    def moment_bound(self) -> float:
        """The largest |τ_ext| [N m] the scenario applies (sampled every millisecond)."""
        t = np.linspace(
            0.0, self.spec.scenario.duration, int(self.spec.scenario.duration / 1e-3) + 2
        )
        return float(np.max(np.abs(self.tau_ext(t))))

    def controllers(self) -> list:
        """The file's controllers, built (solvers included) in the order given."""
        return [self.controller(c) for c in self.spec.controllers]

    def controller(self, c: ControllerSpec):
        """Build one controller of the file (an NMPC builds its solver here)."""
        s = self.spec.scenario
        ref = JointReference(s.theta_ref, s.stiffness_ref)
        if c.type == "passive":
            return PassiveController(c.dt, c.name)
        if c.type == "nmpc":
            settings = c.nmpc.settings(c.dt, c.resolved_objective)
            if settings.moment_bound is None:  # the task's load: the scenario's largest moment
                settings = replace(settings, moment_bound=self.moment_bound())
            if settings.fault_diagnosis is None:  # on where the scenario injects faults
                settings = replace(settings, fault_diagnosis=bool(self.faults))
            return NmpcController(
                ref,
                self.model_params,
                self.limits,
                settings,
                self.tau_ext,
                c.name,
                self.model_components,
            )
        gains = PaperGains(c.gains.spring_gain, c.gains.gamma, c.gains.lam)
        # on by default where faults are injected and the file's model is the ideal one the
        # law and the diagnosis assume (as the NMPC's)
        default = bool(self.faults) and self.model_components.ideal
        diagnoses = default if c.fault_diagnosis is None else c.fault_diagnosis
        limits = self.limits.resolved(self.model_params, self.model_components)
        screen = (
            FaultScreen(self.model_params, c.dt, limits, self.moment_bound()) if diagnoses else None
        )
        return PaperController(
            ref,
            self.model_params,
            gains,
            variant=c.type,
            sample_time=c.dt,
            preload_force=c.preload_force,
            name=c.name,
            objective=c.resolved_objective,
            screen=screen,
        )


def _plant_parameters(spec: SimulationFile, nominal: JointParameters) -> JointParameters:
    params = nominal.with_values(**spec.plant.overrides.model_dump(exclude_none=True))
    scaled = {k: getattr(params, k) * f for k, f in spec.plant.scale.items()}
    return params.with_values(**scaled)


def load_simulations(
    path: str | Path, duration: float | None = None, model_overrides: dict | None = None
) -> list[Simulation]:
    """Read and validate a simulation file: one `Simulation` per case (just one without
    `cases`), all validated before anything runs. Raises `SpecError`. `duration` [s], if
    given, replaces `scenario.duration` in every case (a shortened run of the same file);
    `model_overrides` (parameter → SI value) are set in `model.overrides` of every case after
    its own settings — a design of a study, which the plant then shares."""
    path = Path(path)
    raw, top = read_file(path, SimulationFile)
    if duration is not None or model_overrides:
        raw = copy.deepcopy(raw)
        if duration is not None:
            raw.setdefault("scenario", {})["duration"] = duration
        _merge_overrides(raw, model_overrides)
        top = _validate(path, raw, "--duration: " if duration is not None else "design: ")
    if not top.cases:
        return [_resolve(path, top, top.name or path.stem, "--duration: " if duration else "")]
    sims = []
    for case in top.cases:
        data = copy.deepcopy(raw)
        data.pop("cases")
        prefix = f"case {case.name!r}: "
        for key, value in case.set.items():
            if duration is not None and key == "scenario.duration":
                continue
            _set_path(data, key, value, path, prefix + key)
        _merge_overrides(data, model_overrides)
        sim = _resolve(path, _validate(path, data, prefix), case.name, prefix)
        sim.baseline = case.baseline
        sims.append(sim)
    return sims


def _merge_overrides(data: dict, overrides: dict | None) -> None:
    """Set `overrides` in data's `model.overrides` (in place)."""
    if overrides:
        model = data.setdefault("model", {})
        model["overrides"] = {**(model.get("overrides") or {}), **overrides}


def load_simulation(path: str | Path) -> Simulation:
    """A simulation file without cases (see `load_simulations`)."""
    sims = load_simulations(path)
    if len(sims) != 1:
        raise SpecError(path, "cases", "expected a file without cases here")
    return sims[0]


def _validate(path: Path, raw: dict, prefix: str) -> SimulationFile:
    try:
        return SimulationFile.model_validate(raw)
    except ValidationError as exc:
        raise _validation_error(path, exc, raw, prefix) from None


def _resolve(path: Path, spec: SimulationFile, name: str, prefix: str = "") -> Simulation:
    nominal = spec.model.joint_parameters()
    model_components = spec.model.components()
    check_components(path, "model", model_components, nominal)
    try:
        plant_components = spec.plant.components(model_components)
    except ValidationError as exc:
        raise SpecError(path, "plant", str(exc.errors()[0]["msg"])) from None
    plant_params = plant_components.into_parameters(_plant_parameters(spec, nominal))
    check_components(path, "plant", plant_components, plant_params)
    limits = spec.limits.limits()
    resolved = limits.resolved(plant_params, plant_components)
    for err in resolved.check():
        raise SpecError(path, f"limits.{err.split(' ')[0]}", err)
    faults = spec.scenario.faults
    for where, err in fault_problems(faults, spec.scenario.duration, resolved.flow_max):
        raise SpecError(path, f"{prefix}scenario.faults{where}", err)
    x_init = _initial_state(path, spec, plant_params, plant_components)
    if gas_leaks(faults):  # the leaking plant's clock starts with the run
        x_init = with_clock(x_init, 0.0)
    s = spec.sensors
    return Simulation(
        name=name,
        source=path,
        spec=spec,
        model_params=nominal,
        model_components=model_components,
        plant=PlantSettings(
            params=plant_params,
            components=plant_components,
            integrator=spec.plant.integrator,
            tolerance=spec.plant.tolerance,
            substeps=spec.plant.substeps,
            valve_saturation=spec.plant.valve_saturation,
            cable_slack=spec.plant.cable_slack,
            gas_leaks=gas_leaks(faults),
        ),
        limits=limits,
        sensors=SensorSettings(s.encoder_resolution, s.pressure_noise, s.velocity, s.seed),
        x_init=x_init,
    )


def _initial_preload(path: Path, sc, params: JointParameters, moment: float, lim) -> float:
    """The initial co-contraction [N]: as given, or what the moment at t = 0 needs
    (`least_preload`: both cables above T_min); a given one that leaves a cable below T_min
    is refused (the plant would start with a cable slack or pushing)."""
    given = sc.initial.preload_force
    if given is None:
        return least_preload(params, moment, lim.tension_min)
    need = least_preload(params, moment, lim.tension_min, margin=0.0)
    if given < need:
        raise SpecError(
            path,
            "scenario.initial.preload_force",
            f"{given:g} N leaves a cable below T_min = {lim.tension_min:g} N under the "
            f"moment at t = 0 ({moment:.4g} N m with gravity): at least {need:.4g} N",
        )
    return given


def _initial_state(path: Path, spec: SimulationFile, params: JointParameters, law):
    """The plant starts at rest in the static equilibrium of the references at t = 0, both
    cables taut (at T_min or more) under the moment there."""
    sc = spec.scenario
    theta = sc.initial.theta if sc.initial.theta is not None else float(sc.theta_ref(0.0))
    stiffness = sc.initial.stiffness or float(sc.stiffness_ref(0.0))
    lim = spec.limits.limits().resolved(params)
    tau0 = float(sc.tau_ext(0.0))
    preload = _initial_preload(path, sc, params, tau0 + params.gravity_moment(theta), lim)
    try:
        x0 = equilibrium_state(params, theta, stiffness, preload, tau0, law)
    except (ValueError, RuntimeError) as exc:
        raise SpecError(path, "scenario.initial", f"no equilibrium state: {exc}") from None
    model = joint_model(law)
    y = model.output_function(("v11", "v12", "v21", "v22", "x1", "x2"))
    out = np.array(y(x0, np.zeros(model.nu), [float(sc.tau_ext(0.0))], params.vector())).ravel()
    v, x = out[:4], out[4:]
    if min(v) < lim.gas_volume_min * (1 - 1e-9) or max(v) > lim.gas_volume_max * (1 + 1e-9):
        raise SpecError(
            path,
            "scenario.initial",
            f"initial gas volumes {np.round(v, 9)} m³ are "
            f"outside [{lim.gas_volume_min:.4g}, {lim.gas_volume_max:.4g}] m³",
        )
    if not (lim.stroke_min <= x.min() and x.max() <= lim.stroke_max):
        raise SpecError(path, "scenario.theta_ref", "the initial angle is outside the stroke")
    return x0
