"""The problem kinds, as validated option objects (no files here: `spec.py` reads those).

tracking        track θ_ref(t) and K_joint_ref(t) over a fixed horizon, weighted least squares
point_to_point  rest-to-rest move θ_start → θ_end in a fixed time, holding a stiffness target
minimum_time    rest-to-rest move and/or stiffness change in the least time (free final time),
                limited by the valve flow
max_velocity    the "VSA hammer": from rest at θ_start, pass θ_release at t = T with the largest
                link speed (energy stored in the gas springs and released), T fixed or free
periodic        one period of a periodic reference, every state periodic, cost on tracking
                and on the oil moved through the valves
phases          phases in sequence (each its own duration, cost, limits, end conditions), e.g.
                stiffen at rest → swing → release (`ocp.phases`)

`stiffness_mode` (max_velocity, periodic): `variable` lets the oil change the stiffness freely;
`constant` holds the oil's equilibrium stiffness K_joint_eq at one level (chosen by the solver,
or `stiffness_level`), the oil still moving the equilibrium angle, as a motor moves the
spring's end in a series-elastic actuator: the constant-stiffness baseline of VSA studies.

Every cost also carries flow effort w_flow Σ (q / 1e-5 m³/s)².
Every kind takes `objective`: references on the angle θ (`position`, the default) or on the
equilibrium angle θ_eq of the oil (`equilibrium`, a compliant joint), see
`ocp.problems.angle_and_stiffness_errors`.
"""

from __future__ import annotations

from typing import Annotated, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

from bmvsa_ocp.signals import Signal

_STRICT = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class Weights(BaseModel):
    """Weights of the running cost (all ≥ 0, dimensionless: errors are normalised)."""

    model_config = _STRICT
    theta: float = Field(0.0, ge=0, description="on (θ − θ_ref)² [1/rad²]")
    stiffness: float = Field(0.0, ge=0, description="on (K_joint / K_joint_ref − 1)²")
    flow: float = Field(1e-3, ge=0, description="on Σ (q / 1e-5 m³/s)²")


class InitialState(BaseModel):
    """A static equilibrium to start from; `stiffness` defaults to the problem's first target.
    With `free`, any static equilibrium at θ within all limits (and the stiffness band) is
    allowed, its pre-load and oil split chosen by the solver (always so under co-design)."""

    model_config = _STRICT
    free: bool = Field(False, description="let the solver choose the initial equilibrium")
    theta: float | None = Field(None, description="rad; default: the reference at t = 0")
    stiffness: float | None = Field(None, gt=0, description="N m/rad")
    preload_force: float | None = Field(
        None,
        ge=0,
        description="co-contraction (F1 + F2)/2 [N]; default: enough for the largest τ_ext "
        "(of an OCP's horizon; in a simulation, τ_ext and gravity at t = 0)",
    )

    @model_validator(mode="after")
    def _free_is_free(self):
        for key in ("stiffness", "preload_force"):
            if self.free and getattr(self, key) is not None:
                raise ValueError(f"a free initial equilibrium takes no {key}")
        return self


#: What θ_ref and K_joint_ref refer to (`ocp.problems.angle_and_stiffness_errors`).
Objective = Literal["equilibrium", "position"]
OBJECTIVES: tuple[str, ...] = get_args(Objective)


class _Loaded(BaseModel):
    model_config = _STRICT
    tau_ext: Signal = Field(0.0, description="external moment on the link [N m]")


_OBJECTIVE_FIELD = Field(
    "position",
    description="`position`: references on θ and K_joint (an external moment is rejected); "
    "`equilibrium`: on the equilibrium angle θ_eq and K_joint there (the joint deflects "
    "by ≈ τ_ext/K_ref, the compliant VSA meaning)",
)


class _ChosenStart(_Loaded):
    """The kinds whose initial state the solver chooses (constrained by their own fields)."""

    @property
    def initial(self) -> InitialState:
        """The default `InitialState` (unused: `JointOcp.initial_row_names` says what holds)."""
        return InitialState()


class _Kind(_Loaded):
    initial: InitialState = Field(default_factory=InitialState)
    objective: Objective = _OBJECTIVE_FIELD


class Tracking(_Kind):
    """Track θ_ref(t) and K_joint_ref(t) over a fixed horizon by weighted least squares."""

    kind: Literal["tracking"]
    duration: float = Field(gt=0, description="s")
    theta_ref: Signal
    stiffness_ref: Signal
    weights: Weights = Weights(theta=100.0, stiffness=10.0, flow=1e-3)
    stiffness_tolerance: float | None = Field(
        None, gt=0, description="optional soft band |K/K_ref − 1| ≤ tol held at every point"
    )


class PointToPoint(_Kind):
    """Rest-to-rest move θ_start → θ_end in a fixed time, holding a stiffness target within a
    relative band."""

    kind: Literal["point_to_point"]
    duration: float = Field(gt=0, description="s")
    theta_start: float = Field(description="rad")
    theta_end: float = Field(description="rad")
    stiffness: Signal = Field(description="K_joint target held along the move [N m/rad]")
    stiffness_tolerance: float = Field(0.01, gt=0, description="relative band around the target")
    weights: Weights = Weights()


class MinimumTime(_Kind):
    """Rest-to-rest move and/or stiffness change in the least time, limited by the valve flow
    (constant τ_ext)."""

    kind: Literal["minimum_time"]
    theta_start: float = Field(description="rad")
    theta_end: float = Field(description="rad")
    stiffness_start: float = Field(gt=0, description="N m/rad")
    stiffness_end: float = Field(gt=0, description="N m/rad")
    duration_guess: float = Field(1.0, gt=0, description="s")
    duration_max: float = Field(20.0, gt=0, description="s")
    weights: Weights = Weights(flow=1e-6)

    @model_validator(mode="after")
    def _constant_moment(self):
        if not self.tau_ext.is_constant:
            raise ValueError("minimum_time needs a constant tau_ext (the horizon is free)")
        if self.duration_guess > self.duration_max:
            raise ValueError("duration_guess must not exceed duration_max")
        return self


#: How the oil may change the stiffness (max_velocity, periodic): see the module docstring.
StiffnessMode = Literal["variable", "constant"]
#: How a hammer starts: `latched` — the link held at rest at θ_start while the oil is set,
#: released at t = 0 (energy may be stored in the springs beforehand); `equilibrium` — at
#: rest at a static equilibrium there (every joule comes through the valves during the task).
StartMode = Literal["latched", "equilibrium"]


class MaxVelocity(_ChosenStart):
    """The VSA hammer: from rest at θ_start, reach θ_release at t = T with the largest link
    speed in the direction of θ_release − θ_start, under every limit. T is `duration`, or free
    up to `duration_max`."""

    kind: Literal["max_velocity"]
    theta_start: float = Field(description="rad")
    theta_release: float = Field(description="rad, where the speed counts (at t = T)")
    duration: float | None = Field(None, gt=0, description="s; fixed T (or give duration_max)")
    duration_max: float | None = Field(None, gt=0, description="s; free T up to this bound")
    duration_guess: float | None = Field(
        None, gt=0, description="s; free T only, default duration_max / 2"
    )
    start: StartMode = Field("equilibrium", description="`equilibrium` or `latched` (kinds.py)")
    stiffness_mode: StiffnessMode = "variable"
    stiffness_level: float | None = Field(
        None,
        gt=0,
        description="K_joint_eq of the oil at t = 0 [N m/rad] (under `constant`, the level "
        "held); default: chosen by the solver",
    )
    weights: Weights = Weights(flow=1e-6)

    @property
    def objective(self) -> str:
        """The hammer is about the link itself: `position`."""
        return "position"

    @model_validator(mode="after")
    def _horizon(self):
        if self.weights.theta or self.weights.stiffness:
            raise ValueError("max_velocity tracks no reference: expected weights.flow only")
        if (self.duration is None) == (self.duration_max is None):
            raise ValueError("give exactly one of duration (fixed T) and duration_max (free T)")
        if self.duration_guess is not None and self.duration is not None:
            raise ValueError("duration_guess is for a free T (duration_max); expected none")
        if self.duration_max is not None and (self.duration_guess or 0) > self.duration_max:
            raise ValueError("duration_guess must not exceed duration_max")
        if self.theta_release == self.theta_start:
            raise ValueError("theta_release must differ from theta_start (it sets the direction)")
        if self.free_time and not self.tau_ext.is_constant:
            raise ValueError("a free T needs a constant tau_ext")
        return self

    @property
    def free_time(self) -> bool:
        """Whether T is a decision (duration_max given)."""
        return self.duration is None

    @property
    def direction(self) -> float:
        """+1 or −1: the sign of θ_release − θ_start, in which the speed is counted."""
        return 1.0 if self.theta_release > self.theta_start else -1.0


class Periodic(_ChosenStart):
    """One period of a periodic reference with every state periodic, x(T) = x(0); the cost is
    on tracking (θ_ref, and K_joint_ref if given) and on the flow through the valves."""

    kind: Literal["periodic"]
    period: float = Field(gt=0, description="s; the horizon T")
    theta_ref: Signal
    stiffness_ref: Signal | None = Field(
        None, description="N m/rad; optional (its weight must then be > 0)"
    )
    stiffness_mode: StiffnessMode = "variable"
    stiffness_level: float | None = Field(
        None, gt=0, description="under `constant`: the level held [N m/rad]; default chosen"
    )
    weights: Weights = Weights(theta=100.0, flow=1e-3)
    objective: Objective = _OBJECTIVE_FIELD

    @model_validator(mode="after")
    def _consistent(self):
        if (self.stiffness_ref is None) != (self.weights.stiffness == 0):
            raise ValueError(
                "a stiffness_ref needs weights.stiffness > 0, and weights.stiffness > 0 a "
                "stiffness_ref"
            )
        if self.stiffness_level is not None and self.stiffness_mode != "constant":
            raise ValueError("stiffness_level is the level held under stiffness_mode: constant")
        return self


class PhaseEnd(BaseModel):
    """What holds at the end of a phase; each field unset = free there."""

    model_config = _STRICT
    theta: float | None = Field(None, description="θ at the phase's end [rad]")
    omega: float | None = Field(None, description="θ̇ there [rad/s]")
    at_rest: bool = Field(False, description="θ̇ = θ̈ = 0 there (a static equilibrium)")
    stiffness: float | None = Field(None, gt=0, description="K_joint_eq of the oil there [N m/rad]")

    @model_validator(mode="after")
    def _rest(self):
        if self.at_rest and self.omega not in (None, 0.0):
            raise ValueError("at_rest means omega = 0: expected no other omega")
        return self


class PhaseLimits(BaseModel):
    """Limits of one phase that differ from the file's `limits` (unset: the file's)."""

    model_config = _STRICT
    flow_max: float | None = Field(
        None, ge=0, description="q_max in this phase [m³/s]; 0 closes the valves"
    )
    tension_min: float | None = Field(None, ge=0, description="T_min in this phase [N]")


#: Which way a release speed counts: θ̇ (`positive`) or −θ̇ (`negative`).
ReleaseDirection = Literal["positive", "negative"]


class Phase(BaseModel):
    """One phase of a phased problem: its duration (fixed, or free within bounds), what it
    tracks (signals in the phase's own time, from 0 at its start), its cost weights, how the
    stiffness may change, its limits and what holds at its end."""

    model_config = _STRICT
    name: str = Field(min_length=1, description="names the phase in reports")
    duration: float | None = Field(None, gt=0, description="s; fixed (or give duration_max)")
    duration_min: float | None = Field(None, gt=0, description="s; free duration, lower bound")
    duration_max: float | None = Field(None, gt=0, description="s; free duration, upper bound")
    duration_guess: float | None = Field(
        None,
        gt=0,
        description="s; free only, default the middle of the bounds (the grid the "
        "phase's signals are sampled on)",
    )
    intervals: int | None = Field(
        None,
        ge=1,
        description="collocation intervals; default: transcription.intervals shared by duration",
    )
    theta_ref: Signal | None = Field(None, description="θ reference [rad] (needs weights.theta)")
    stiffness_ref: Signal | None = Field(
        None, description="K_joint reference [N m/rad] (needs weights.stiffness)"
    )
    weights: Weights = Weights()
    stiffness_mode: StiffnessMode = "variable"
    limits: PhaseLimits = Field(default_factory=PhaseLimits)
    end: PhaseEnd = Field(default_factory=PhaseEnd)
    release: ReleaseDirection | None = Field(
        None, description="last phase only: maximise θ̇ (positive) or −θ̇ (negative) at its end"
    )

    @model_validator(mode="after")
    def _consistent(self):
        if (self.duration is None) == (self.duration_max is None):
            raise ValueError("give exactly one of duration (fixed) and duration_max (free)")
        if self.duration is not None and (self.duration_min or self.duration_guess):
            raise ValueError("a fixed duration takes no duration_min or duration_guess")
        lo, hi = self.duration_bounds
        if not lo < hi and self.duration is None:
            raise ValueError("duration_min must be below duration_max")
        if not lo <= self.guess_duration <= hi:
            raise ValueError("duration_guess must lie within [duration_min, duration_max]")
        for key, weight in (("theta_ref", "theta"), ("stiffness_ref", "stiffness")):
            if (getattr(self, key) is None) != (getattr(self.weights, weight) == 0):
                raise ValueError(f"{key} and weights.{weight} > 0 go together")
        return self

    @property
    def duration_bounds(self) -> tuple[float, float]:
        """(lower, upper) of the duration [s]: equal for a fixed phase."""
        if self.duration is not None:
            return self.duration, self.duration
        return self.duration_min or 1e-3, self.duration_max

    @property
    def guess_duration(self) -> float:
        """The duration the first guess and the signals' grid use [s]."""
        if self.duration is not None:
            return self.duration
        lo, hi = self.duration_bounds
        return self.duration_guess or 0.5 * (lo + hi)


class Phases(_Loaded):
    """Phases in sequence on one horizon, the state continuous between them: e.g. stiffen at
    rest, swing, release. Each phase has its own duration, cost, limits and end conditions
    (`Phase`); the objective is the sum of the phases' costs, plus the release speed of a last
    phase with `release`."""

    kind: Literal["phases"]
    initial: InitialState = Field(default_factory=InitialState)
    phases: list[Phase] = Field(min_length=1, description="in order")

    @model_validator(mode="after")
    def _consistent(self):
        names = [ph.name for ph in self.phases]
        if len(set(names)) != len(names):
            raise ValueError(f"phase names must be unique, got {names}")
        if any(ph.release for ph in self.phases[:-1]):
            raise ValueError("only the last phase may have a release")
        if not self.tau_ext.is_constant and any(ph.duration is None for ph in self.phases):
            raise ValueError("free phase durations need a constant tau_ext")
        return self

    @property
    def objective(self) -> str:
        """Phases track θ and K_joint themselves: `position`."""
        return "position"

    @property
    def direction(self) -> float:
        """+1 or −1: the last phase's release direction (+1 without a release)."""
        return -1.0 if self.phases[-1].release == "negative" else 1.0


ProblemKind = Annotated[
    Tracking | PointToPoint | MinimumTime | MaxVelocity | Periodic | Phases,
    Field(discriminator="kind"),
]
#: The kinds' names, in the union's order (derived: one list).
KIND_NAMES: tuple[str, ...] = tuple(
    get_args(cls.model_fields["kind"].annotation)[0] for cls in get_args(get_args(ProblemKind)[0])
)
