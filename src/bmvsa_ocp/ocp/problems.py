"""Problem builders for the joint: structure (what the solver is built from) and data (numbers).

The three kinds of `kinds.py` share one structure shape, so that all of them — and the NMPC —
run through `DirectCollocation` unchanged:

path rows (every state point)        scale     bounds
  v11, v12, v21, v22  / v0           1         [v_min, v_max] / v0
  x1, x2                             0.1 m     [x_min, x_max]
  T1, T2                             10 N      [T_min, ∞)
  P11 … P22                          1e6 Pa    (−∞, P_max]   only if P_max is tighter than v_min
  K_joint / K_ref − 1   (soft, L1)   1         ±tol          only where stiffness is held
Rows that could never bind are left out of the NLP (they would only enlarge the KKT system).
terminal rows (t = T): θ − θ_ref, θ̇, θ̈, K_joint / K_ref − 1
(under `objective: equilibrium`, θ_eq − θ_ref and K_joint(θ_eq) / K_ref − 1 in the cost, the
stiffness band and the terminal rows: `angle_and_stiffness_errors`)
references r = [θ_ref, K_joint_ref];  weights w = [theta, stiffness, flow] (+ rate: the NMPC)

Co-design (`JointOcp.codesign`, see `codesign.py`): the same structure plus design variables
(those of v0, P0, S and r given), a hard stiffness band and a free initial equilibrium of the
design.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from bmvsa_ocp.models.components import ModelComponents, as_components, thermal
from bmvsa_ocp.models.joint import (
    OIL,
    JointModel,
    deflected_state,
    equilibrium_errors,
    equilibrium_state,
    joint_model,
    stiffness_range,
)
from bmvsa_ocp.ocp.codesign import (
    GAS_TEMPERATURE_ROWS,
    INITIAL_ROW_SCALES,
    INITIAL_ROWS,
    CodesignSettings,
    design_components,
    design_parameters,
    design_space,
    initial_rows,
)
from bmvsa_ocp.ocp.collocation import (
    CollocationScheme,
    CollocationSolution,
    DirectCollocation,
    OcpData,
    OcpStructure,
)
from bmvsa_ocp.ocp.guess import forward_guess, min_jerk
from bmvsa_ocp.ocp.kinds import (
    OBJECTIVES,
    MaxVelocity,
    MinimumTime,
    Periodic,
    PointToPoint,
    ProblemKind,
    Tracking,
)
from bmvsa_ocp.ocp.refine import RefineSettings
from bmvsa_ocp.params import JointParameters, Limits

BASE_ROWS = ("v11", "v12", "v21", "v22", "x1", "x2", "T1", "T2")
PRESSURE_ROWS = ("P11", "P12", "P21", "P22")
STIFFNESS_ROW = "stiffness_error"
ROW_SCALE = {
    **dict.fromkeys(("v11", "v12", "v21", "v22", STIFFNESS_ROW), 1.0),
    "x1": 0.1,
    "x2": 0.1,
    "T1": 10.0,
    "T2": 10.0,
    **dict.fromkeys(PRESSURE_ROWS, 1e6),
}
TERMINAL_ROWS = ("theta_error", "omega", "omega_dot", "stiffness_error")
TERMINAL_SCALE = np.array([1.0, 1.0, 10.0, 1.0])
REFERENCE_NAMES = ("theta_ref", "K_joint_ref")
#: Phased problems (`ocp.phases`) carry each phase's cost weights as references, piecewise
#: constant in time: the running cost is w_θ(t) (θ − θ_ref)² + w_K(t) (…)² + w_q(t) Σ (q/…)².
PHASE_WEIGHT_REFERENCES = ("theta_weight", "stiffness_weight", "flow_weight")
WEIGHT_NAMES = ("theta", "stiffness", "flow")
#: The NMPC's further weight, on θ̇² (`joint_structure(rate_cost=True)`): damping asked of
#: the plan. Offline problems do not have it, so their NLPs are what they were.
RATE_WEIGHT = "rate"
#: weight on the co-contraction, ((F_mean − F_target) / (S P0))², and the target F_target [N]
#: (the NMPC's; it sets the target at every sample)
CO_CONTRACTION_WEIGHT = "co_contraction"
CO_CONTRACTION_TARGET = "co_contraction_target"
#: The hammer's weight on its release speed, −w θ̇(T) in the objective (`joint_structure(
#: release=True)`); its value is the direction, ±1, so that the speed towards θ_release counts.
RELEASE_WEIGHT = "release"
#: What the constant-stiffness modes hold (`OcpStructure.hold`): log K_joint_eq, the oil's
#: equilibrium stiffness, equal at every boundary to its value at t = 0.
HOLD_ROWS = ("log_stiffness_eq",)
#: What a phase may ask at its end (`OcpStructure.junction`): θ, θ̇, θ̈ and log K_joint_eq.
PHASE_END_ROWS = ("theta", "omega", "omega_dot", "log_stiffness_eq")
#: Default exact-penalty weight on soft-constraint slacks (per second of violation).
SOFT_WEIGHT = 1e4


class TranscriptionSettings(BaseModel):
    """How a problem is transcribed and solved."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    points: Literal["radau", "legendre"] = "radau"
    degree: int = Field(3, ge=1, le=5)
    intervals: int = Field(100, ge=2, le=20000, description="N (ignored when `step` is set)")
    step: float | None = Field(
        None, gt=0, description="longest interval [s]: N = ceil(duration / step), fixed time only"
    )
    solver: Literal["ipopt"] = "ipopt"
    max_variables: int = Field(
        2_000_000,
        ge=1,
        description="bound on the NLP's variables, checked before anything is built (a grid "
        "typo such as step: 1e-8 is refused instead of hanging)",
    )
    max_iter: int = Field(1000, ge=1)
    tol: float = Field(1e-8, gt=0)
    print_level: int = Field(0, ge=0, le=12)
    refine: RefineSettings = Field(
        RefineSettings(),
        description="mesh refinement when the re-simulation disagrees (`ocp/refine.py`): "
        "{max_rounds, tolerance}; on by default, `{max_rounds: 0}` turns it off",
    )

    @property
    def scheme(self) -> CollocationScheme:
        """The collocation scheme (points and degree) of these settings."""
        return CollocationScheme(self.points, self.degree)

    def variable_count(self, intervals: int, states: int, inputs: int) -> int:
        """NLP variables of a grid: N (nx (1 + d) + nu) + nx (slacks and horizon copies
        aside, a few per cent)."""
        return intervals * (states * (1 + self.degree) + inputs) + states

    def interval_count(self, duration: float, free_time: bool) -> int:
        """N: `intervals`, or enough intervals of at most `step` seconds."""
        if self.step is None or free_time:
            return self.intervals
        return max(2, int(np.ceil(duration / self.step - 1e-9)))


def joint_structure(
    model: JointModel,
    free_time: bool,
    terminal: bool,
    pressure_rows: bool = False,
    stiffness_row: bool = True,
    soft: tuple[str, ...] = (),
    codesign: CodesignSettings | None = None,
    free_initial: bool = False,
    objective: str = "position",
    rate_cost: bool = False,
    co_contraction_cost: bool = False,
    initial_names: tuple[str, ...] = INITIAL_ROWS,
    release: bool = False,
    hold_stiffness: bool = False,
    periodic: bool = False,
    time_cost: bool = True,
    phase_intervals: tuple[int, ...] = (),
) -> OcpStructure:
    """The shared structure of all joint OCPs (see the module docstring). Rows named in `soft`
    are exact-penalty (L1) soft constraints, as the stiffness band is (the NMPC softens the
    state limits so that no disturbance makes a step infeasible) — except under `codesign`,
    where the band is hard and the design variables are added. `free_initial` (implied by
    `codesign`) replaces x(0) = x_init by the equilibrium rows of `codesign.initial_rows`.

    `objective` says what θ_ref and K_joint_ref refer to (`angle_and_stiffness_errors`);
    `rate_cost` adds the weight `RATE_WEIGHT` on θ̇² (the NMPC's); `co_contraction_cost` the
    weight `CO_CONTRACTION_WEIGHT` on the mean piston force's distance from a target
    (`CO_CONTRACTION_TARGET`, given with the weights), in units of the precharge force S P0 —
    under `equilibrium` the oil has four degrees of freedom and the tracking terms see two
    (θ_eq and K); without it the co-contraction drifts with every linearisation, the gas
    volumes part, and one of them meets its limit first.

    The kinds beyond the paper: `initial_names` picks the rows of a free initial state
    (`codesign.INITIAL_ROW_SCALES`); `release` adds the Mayer term −w θ̇(T) (`RELEASE_WEIGHT`);
    `hold_stiffness` holds K_joint_eq at its initial level (`HOLD_ROWS`); `periodic` asks
    x(T) = x(0) (implies a free initial state); `time_cost` puts T in the objective of a free
    horizon (minimum time; not the hammer's). `phase_intervals` makes a phased structure
    (`ocp.phases`): the weights are references (`PHASE_WEIGHT_REFERENCES`), and every phase
    ends on the junction rows θ, θ̇, θ̈, log K_joint_eq (`PHASE_END_ROWS`)."""
    free_initial = free_initial or codesign is not None or periodic
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    d = ca.SX.sym("d", model.nd)
    reference_names = REFERENCE_NAMES + (PHASE_WEIGHT_REFERENCES if phase_intervals else ())
    r = ca.SX.sym("r", len(reference_names))
    p = ca.SX.sym("p", model.np)
    weight_names = (
        WEIGHT_NAMES
        + ((RATE_WEIGHT,) if rate_cost else ())
        + ((RELEASE_WEIGHT,) if release else ())
        + ((CO_CONTRACTION_WEIGHT, CO_CONTRACTION_TARGET) if co_contraction_cost else ())
    )
    w = ca.SX.sym("w", len(weight_names))
    y = model.outputs(x, u, d, p)
    out = {name: y[i] for i, name in enumerate(model.output_names)}
    v0 = p[model.parameter_names.index("hpa_volume")]
    th_err, k_err = angle_and_stiffness_errors(objective, model, x, r, p, out)
    names = (
        BASE_ROWS
        + (PRESSURE_ROWS if pressure_rows else ())
        + ((STIFFNESS_ROW,) if stiffness_row else ())
    )
    rows = {**{n: out[n] for n in names if n in out}, STIFFNESS_ROW: k_err}
    path = [rows[n] / v0 if n.startswith("v") else rows[n] for n in names]
    scaled = (r[2], r[3], r[4]) if phase_intervals else (1, 1, 1)
    cost = (
        w[0] * scaled[0] * th_err**2
        + w[1] * scaled[1] * k_err**2
        + w[2] * scaled[2] * ca.sumsqr(u / model.input_scale)
    )
    # the same cost as residuals, cost = ‖residuals‖² (weights ≥ 0): the Gauss-Newton Hessian
    # of the condensed real-time iteration (ocp/condensed.py)
    residuals = [
        ca.sqrt(w[0] * scaled[0]) * th_err,
        ca.sqrt(w[1] * scaled[1]) * k_err,
        ca.sqrt(w[2] * scaled[2]) * u / model.input_scale,
    ]
    if rate_cost:
        cost += w[weight_names.index(RATE_WEIGHT)] * x[1] ** 2
        residuals.append(ca.sqrt(w[weight_names.index(RATE_WEIGHT)]) * x[1])
    if co_contraction_cost:
        S, C = (
            p[model.parameter_names.index("piston_area")],
            p[model.parameter_names.index("gas_constant")],
        )
        excess = (out["F1"] + out["F2"]) / 2 - w[weight_names.index(CO_CONTRACTION_TARGET)]
        cost += w[weight_names.index(CO_CONTRACTION_WEIGHT)] * (excess / (S * C / v0)) ** 2
        residuals.append(
            ca.sqrt(w[weight_names.index(CO_CONTRACTION_WEIGHT)]) * excess / (S * C / v0)
        )
    args = [x, u, d, r, p]
    term = ca.vertcat(th_err, x[1], out["omega_dot"], k_err)
    mayer = None
    if release:
        mayer = ca.Function(
            "release_cost", [*args, w], [-w[weight_names.index(RELEASE_WEIGHT)] * x[1]]
        )
    hold = ca.Function("hold", args, [ca.log(out["K_joint_eq"])]) if hold_stiffness else None
    junction = None
    if phase_intervals:
        end = initial_rows(model, PHASE_END_ROWS, len(reference_names))
        junction = ca.Function("junction", args, [end(*args)])
    return OcpStructure(
        model=model,
        reference_names=reference_names,
        weight_names=weight_names,
        stage_cost=ca.Function("stage_cost", [*args, w], [cost]),
        stage_residuals=ca.Function("stage_residuals", [*args, w], [ca.vertcat(*residuals)]),
        path=ca.Function("path", args, [ca.vertcat(*path)]),
        path_names=names,
        path_scale=np.array([ROW_SCALE[n] for n in names]),
        soft_rows=tuple(
            i for i, n in enumerate(names) if n in soft or (n == STIFFNESS_ROW and codesign is None)
        ),
        terminal=ca.Function("terminal", args, [term]) if terminal else None,
        terminal_names=TERMINAL_ROWS if terminal else (),
        terminal_scale=TERMINAL_SCALE if terminal else np.ones(0),
        free_time=free_time,
        design=design_space(codesign) if codesign is not None else None,
        initial=initial_rows(model, initial_names, len(reference_names)) if free_initial else None,
        initial_names=initial_names if free_initial else (),
        initial_scale=np.array([INITIAL_ROW_SCALES[n] for n in initial_names])
        if free_initial
        else np.ones(0),
        terminal_cost=mayer,
        hold=hold,
        hold_names=HOLD_ROWS if hold_stiffness else (),
        periodic=periodic,
        time_cost=time_cost,
        phase_intervals=phase_intervals,
        junction=junction,
        junction_names=PHASE_END_ROWS if phase_intervals else (),
        junction_scale=np.array([INITIAL_ROW_SCALES[n] for n in PHASE_END_ROWS])
        if phase_intervals
        else np.ones(0),
    )


def angle_and_stiffness_errors(objective: str, model: JointModel, x, r, p, out: dict) -> tuple:
    """(angle error [rad], relative stiffness error) against r = [θ_ref, K_joint_ref].

    `position`: θ − θ_ref and K_joint/K_ref − 1 at the actual angle — the joint is held on
    θ_ref, an external moment is rejected (a stiff position servo, whatever K_joint is).
    `equilibrium` (docs/physics.md#felt-stiffness, the VSA meaning): θ_eq − θ_ref and
    K_joint(θ_eq)/K_ref − 1, functions of the oil alone (`models.joint.equilibrium_errors`) — the
    joint rests at θ_ref with stiffness K_ref and deflects by ≈ τ_ext/K_ref under a slow moment.
    """
    if objective == "position":
        return x[0] - r[0], out["K_joint"] / r[1] - 1
    if objective == "equilibrium":
        e_theta, k_eq = equilibrium_errors(r[0], x[OIL], p, model.components)
        return e_theta, k_eq / r[1] - 1
    raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")


def path_bounds(lim: Limits, v0: float, rows, band=(-np.inf, np.inf)):
    """Lower and upper bounds of the named path rows from resolved limits (module docstring)."""
    bounds = {
        **dict.fromkeys(
            ("v11", "v12", "v21", "v22"), (lim.gas_volume_min / v0, lim.gas_volume_max / v0)
        ),
        "x1": (lim.stroke_min, lim.stroke_max),
        "x2": (lim.stroke_min, lim.stroke_max),
        "T1": (lim.tension_min, np.inf),
        "T2": (lim.tension_min, np.inf),
        **dict.fromkeys(PRESSURE_ROWS, (-np.inf, lim.pressure_max)),
        STIFFNESS_ROW: band,
    }
    return np.array([bounds[n][0] for n in rows]), np.array([bounds[n][1] for n in rows])


@dataclass
class JointOcp:
    """One problem of a kind, with its parameters, limits and transcription settings; with
    `codesign`, the design fields named there are decision variables (`params` then give the
    fixed fields and, for `fixed_pressure`, the precharge P0 = C/v0)."""

    kind: ProblemKind
    params: JointParameters = field(default_factory=JointParameters)
    limits: Limits = field(default_factory=Limits)
    transcription: TranscriptionSettings = field(default_factory=TranscriptionSettings)
    #: the model's physics components (`ModelComponents`; a gas-law name is accepted)
    components: ModelComponents | str = "isothermal"
    codesign: CodesignSettings | None = None
    given_limits: Limits = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.components = as_components(self.components)
        self.params = self.components.into_parameters(self.params)  # τ_th of a thermal gas
        tau_designed = self.codesign is not None and "thermal_time_constant" in self.codesign.names
        if tau_designed and self.components.gas_law != "thermal":
            raise ValueError("a co-design of thermal_time_constant needs gas_law: thermal")
        self.given_limits = self.limits  # defaults still open: they follow a design's v0
        self.limits = self.limits.resolved(self.params, self.components)

    @property
    def gas_law(self) -> str:
        """The gas law of the model."""
        return self.components.gas_law

    @property
    def model(self) -> JointModel:
        """The joint model of this problem (built once per set of components)."""
        return joint_model(self.components)

    # --------------------------------------------------------------- structure
    @property
    def free_time(self) -> bool:
        """Whether the final time is a decision variable (minimum time, a hammer with
        `duration_max`)."""
        k = self.kind
        return isinstance(k, MinimumTime) or (isinstance(k, MaxVelocity) and k.free_time)

    @property
    def has_terminal(self) -> bool:
        """Whether the problem ends on a target (at rest, or the hammer at θ_release)."""
        return isinstance(self.kind, PointToPoint | MinimumTime | MaxVelocity)

    def initial_row_names(self) -> tuple[str, ...]:
        """The rows that constrain a free initial state (`codesign.INITIAL_ROW_SCALES`): a
        static equilibrium at the initial angle, but for the hammer (at rest at θ_start, at
        equilibrium only if `start: equilibrium`) and periodic orbits (free but for a pinned
        `stiffness_level`); both pin log K_joint_eq to a given `stiffness_level`. A thermal gas
        starting at rest starts at the wall temperature (`codesign.GAS_TEMPERATURE_ROWS`)."""
        k = self.kind
        level = ("log_stiffness_eq",) if getattr(k, "stiffness_level", None) else ()
        wall = GAS_TEMPERATURE_ROWS if self.components.gas_law == "thermal" else ()
        if isinstance(k, MaxVelocity):
            rest = ("omega_dot",) if k.start == "equilibrium" else ()
            return ("theta", "omega", *rest, *level, *wall)
        if isinstance(k, Periodic):
            return level
        return INITIAL_ROWS + wall

    def _initial_row_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of `initial_row_names` (all equalities)."""
        level = getattr(self.kind, "stiffness_level", None)
        values = {
            "theta": self.initial_theta(),
            "omega": 0.0,
            "omega_dot": 0.0,
            "log_stiffness_eq": np.log(level) if level else 0.0,
            **dict.fromkeys(GAS_TEMPERATURE_ROWS, thermal.WALL_TEMPERATURE),
        }
        b = np.array([values[n] for n in self.initial_row_names()], dtype=float)
        return b, b.copy()

    def _kind_structure(self) -> dict:
        """The structure `joint_structure` takes from the kinds beyond the paper."""
        k = self.kind
        return {
            "initial_names": self.initial_row_names(),
            "release": isinstance(k, MaxVelocity),
            "hold_stiffness": getattr(k, "stiffness_mode", "variable") == "constant",
            "periodic": isinstance(k, Periodic),
            "time_cost": not isinstance(k, MaxVelocity),
        }

    def structure_key(self, intervals: int | None = None) -> tuple:
        """Problems with equal keys share one built solver; `intervals`: that of a refined,
        variable mesh of so many intervals (`build(intervals=...)`)."""
        t = self.transcription
        return (
            self.components,
            self.free_time,
            self.has_terminal,
            self.pressure_limited,
            self.holds_stiffness,
            t.points,
            t.degree,
            self.intervals if intervals is None else ("variable", intervals),
            t.solver,
            t.max_iter,
            t.tol,
            t.print_level,
            None
            if self.codesign is None
            else (self.codesign.names, self.codesign.mode, self.codesign.volume_weight),
            self.free_initial,
            self.kind.objective,
            tuple(self._kind_structure().items()),
        )

    @property
    def free_initial(self) -> bool:
        """Whether the solver chooses the initial state (always under co-design, for the
        hammer and for periodic orbits)."""
        return (
            self.codesign is not None
            or self.kind.initial.free
            or isinstance(self.kind, MaxVelocity | Periodic)
        )

    @property
    def pressure_limited(self) -> bool:
        """Whether P_max is tighter than the pressure that v_min implies (else redundant); under
        co-design, whether a P_max is given at all (the implied one varies with the design)."""
        if self.codesign is not None:
            return self.given_limits.pressure_max is not None
        implied = Limits(gas_volume_min=self.limits.gas_volume_min).resolved(self.params)
        return self.limits.pressure_max < implied.pressure_max * (1 - 1e-12)

    @property
    def holds_stiffness(self) -> bool:
        """Whether a stiffness band is held along the path."""
        return self.stiffness_tolerance() is not None

    @property
    def intervals(self) -> int:
        """N, the number of collocation intervals."""
        return self.transcription.interval_count(self.duration, self.free_time)

    def build(self, ipopt: dict | None = None, intervals: int | None = None) -> DirectCollocation:
        """The transcription of this problem's structure; `ipopt` adds solver options. With
        `intervals`, one of so many intervals on a variable mesh (`OcpData.interval_fractions`:
        mesh refinement), else the uniform grid of the settings."""
        t = self.transcription
        structure = joint_structure(
            self.model,
            self.free_time,
            self.has_terminal,
            self.pressure_limited,
            self.holds_stiffness,
            codesign=self.codesign,
            free_initial=self.free_initial,
            objective=self.kind.objective,
            **self._kind_structure(),
        )
        opts = {
            "ipopt": {
                "max_iter": t.max_iter,
                "tol": t.tol,
                "print_level": t.print_level,
                **(ipopt or {}),
            }
        }
        if intervals is None:
            return DirectCollocation(structure, self.intervals, t.scheme, t.solver, opts)
        return DirectCollocation(structure, intervals, t.scheme, t.solver, opts, mesh="variable")

    # ---------------------------------------------------------------- signals
    @property
    def duration(self) -> float:
        """The horizon [s] (the initial guess of it when free)."""
        k = self.kind
        if isinstance(k, Periodic):
            return k.period
        if isinstance(k, MaxVelocity) and k.free_time:
            return k.duration_guess or k.duration_max / 2
        return k.duration_guess if self.free_time else k.duration

    def theta_reference(self, t: np.ndarray) -> np.ndarray:
        """θ_ref(t) [rad]: the tracked signal, a minimum-jerk move for point to point, θ_end for
        minimum time."""
        k = self.kind
        if isinstance(k, Tracking | Periodic):
            return k.theta_ref(t)
        if isinstance(k, PointToPoint):
            return k.theta_start + (k.theta_end - k.theta_start) * min_jerk(t / k.duration)
        if isinstance(k, MaxVelocity):  # a guide for the first guess only (weight 0)
            return k.theta_start + (k.theta_release - k.theta_start) * min_jerk(t / self.duration)
        return np.full_like(np.asarray(t, dtype=float), k.theta_end)

    def stiffness_reference(self, t: np.ndarray) -> np.ndarray:
        """K_joint_ref(t) [N m/rad]: the tracked or held stiffness, K_end for minimum time."""
        k = self.kind
        if isinstance(k, Tracking):
            return k.stiffness_ref(t)
        if isinstance(k, PointToPoint):
            return k.stiffness(t)
        if isinstance(k, Periodic) and k.stiffness_ref is not None:
            return k.stiffness_ref(t)
        if isinstance(k, MaxVelocity | Periodic):  # a guide for the first guess (weight 0)
            return np.full_like(np.asarray(t, dtype=float), self._middle_stiffness())
        return np.full_like(np.asarray(t, dtype=float), k.stiffness_end)

    def _middle_stiffness(self) -> float:
        """The given `stiffness_level`, else the geometric middle of the reachable range."""
        if self.kind.stiffness_level is not None:
            return self.kind.stiffness_level
        lo, hi = stiffness_range(self.params, self.limits, components=self.components)
        return float(np.sqrt(lo * hi))

    def reference(self, t) -> np.ndarray:
        """The references [θ_ref; K_joint_ref] at times `t`, one column per time."""
        t = np.asarray(t, dtype=float)
        return np.vstack([self.theta_reference(t), self.stiffness_reference(t)])

    def disturbance(self, t) -> np.ndarray:
        """τ_ext at times `t` [N m], as a 1 × len(t) array."""
        return np.atleast_2d(self.kind.tau_ext(np.asarray(t, dtype=float)))

    # ----------------------------------------------------------- initial state
    def preload_force(self) -> float:
        """Co-contraction (F1 + F2)/2 that keeps both cables at T_min plus 1 N under the
        largest external moment of the horizon (docs/physics.md#cable-pre-load: 4.24 N
        for 0.5 N m)."""
        if self.kind.initial.preload_force is not None:
            return self.kind.initial.preload_force
        t = np.linspace(0, self.duration, 2001)
        tau_max = float(np.max(np.abs(self.disturbance(t))))
        if tau_max == 0:
            return 0.0
        need = tau_max / (2 * self.params.pulley_radius) - self.params.cable_pretension
        return max(0.0, need + self.limits.tension_min + 1.0)

    def initial_theta(self) -> float:
        """The initial angle [rad]: given, or the first reference."""
        k = self.kind
        if k.initial.theta is not None:
            return k.initial.theta
        return float(k.theta_ref(0.0)) if isinstance(k, Tracking | Periodic) else k.theta_start

    def initial_stiffness(self) -> float:
        """The initial state's stiffness: given, or the first target clamped into the static
        reachable range (a target outside it is then missed, and reported, not refused)."""
        k = self.kind
        if k.initial.stiffness is not None:
            return k.initial.stiffness
        if isinstance(k, MinimumTime):
            target = k.stiffness_start
        else:
            target = float(self.stiffness_reference(0.0))
        if self.codesign is not None:  # the design is chosen to reach it
            return target
        lo, hi = stiffness_range(self.params, self.limits, components=self.components)
        margin = 1e-4 * (hi - lo)
        return float(np.clip(target, lo + margin, hi - margin))

    def initial_state(self) -> np.ndarray:
        """The initial static equilibrium [θ, θ̇, va11, va12, va21, va22] (pre-loaded). Under
        `objective: position` the joint rests at the initial angle, the oil balancing τ_ext(0);
        under `equilibrium` the oil's equilibrium angle is the initial angle and the joint
        rests where the springs balance τ_ext(0)."""
        tau0 = float(self.disturbance(0.0)[0, 0])
        compliant = self.kind.objective == "equilibrium"
        x = equilibrium_state(
            self.params,
            self.initial_theta(),
            self.initial_stiffness(),
            mean_force=self.preload_force(),
            tau_ext=0.0 if compliant else tau0,
            gas_law=self.components,
        )
        return deflected_state(self.params, x, tau0, self.components) if compliant else x

    # ------------------------------------------------------------------- data
    def stiffness_tolerance(self) -> float | None:
        """The relative stiffness band held along the path, or None (minimum time, or tracking
        without one)."""
        k = self.kind
        return getattr(k, "stiffness_tolerance", None)

    def path_rows(self) -> tuple[str, ...]:
        """Names of the path rows this problem's structure has (see `joint_structure`)."""
        return (
            BASE_ROWS
            + (PRESSURE_ROWS if self.pressure_limited else ())
            + ((STIFFNESS_ROW,) if self.holds_stiffness else ())
        )

    # --------------------------------------------------------------- co-design
    def at_design(self, z) -> JointOcp:
        """The fixed-parameter problem of the design z (its limits resolved for that v0)."""
        params = design_parameters(self.params, self.codesign, z)
        return JointOcp(
            self.kind,
            params,
            self.given_limits,
            self.transcription,
            design_components(self.components, params),
        )

    def at_solution(self, sol: CollocationSolution) -> JointOcp:
        """This problem with the parameters a solution used (itself without co-design)."""
        if self.codesign is None:
            return self
        return self.at_design(sol.design)

    def _codesign_data(self, data: OcpData) -> OcpData:
        """The design's bounds and guess."""
        cd = self.codesign
        guess = self.design_guess()
        start = self.at_design(guess)
        return replace(
            data,
            x_init=start.initial_state(),  # unused by the NLP (the state is free): for reports
            design_lb=cd.lower(),
            design_ub=cd.upper(),
            design_guess=guess,
        )

    def design_guess(self) -> np.ndarray:
        """Where the co-design starts (`CodesignSettings.guess` for this task's targets)."""
        k = self.stiffness_reference(np.linspace(0.0, self.duration, 2001))
        return self.codesign.guess(self.params, (float(k.min()), float(k.max())))

    # ------------------------------------------------------------------- data
    def data(self) -> OcpData:
        """The numbers of this problem for the built transcription: initial state, parameters,
        weights, references, bounds."""
        lim, v0 = self.limits, self.params.hpa_volume
        tol = self.stiffness_tolerance()
        band = (-tol, tol) if tol is not None else (-np.inf, np.inf)
        lb, ub = path_bounds(lim, v0, self.path_rows(), band)
        term_lb = term_ub = None
        if self.has_terminal:  # θ − θ_ref, θ̇, θ̈, K/K_ref − 1 at T: 0 or free
            free = {PointToPoint: (3,), MinimumTime: (), MaxVelocity: (1, 2, 3)}
            term_ub = np.zeros(4)
            term_ub[list(free[type(self.kind)])] = np.inf
            term_lb = -term_ub
        w = self.kind.weights
        weights = [getattr(w, name) for name in WEIGHT_NAMES]
        if isinstance(self.kind, MaxVelocity):
            weights.append(self.kind.direction)  # RELEASE_WEIGHT
        input_lb, input_ub = self.model.input_bounds(self.limits, self.params)
        data = OcpData(
            x_init=self.initial_state() if self.codesign is None else np.zeros(self.model.nx),
            params=self.params.vector(),
            weights=np.array(weights),
            duration=self.duration,
            disturbance=self.disturbance,
            reference=self.reference,
            path_lb=lb,
            path_ub=ub,
            input_lb=input_lb,
            input_ub=input_ub,
            terminal_lb=term_lb,
            terminal_ub=term_ub,
            soft_weight=SOFT_WEIGHT,
            duration_bounds=(1e-3, self.kind.duration_max) if self.free_time else None,
        )
        if self.free_initial:
            data.initial_lb, data.initial_ub = self._initial_row_bounds()
        return data if self.codesign is None else self._codesign_data(data)

    def guess(self, dc: DirectCollocation, data: OcpData) -> np.ndarray:
        """A primal guess from a forward simulation of the model under a simple flow law that
        follows the references' static equilibria (feasible dynamics by construction); under
        co-design, that of the design guess."""
        if self.codesign is not None:
            start = self.at_design(data.design_guess)
            start_data = replace(start.data(), interval_fractions=data.interval_fractions)
            states_b, states_c, inputs = forward_guess(start, dc, start_data)
            return dc.pack_guess(states_b, states_c, inputs, data.duration, data.design_guess)
        states_b, states_c, inputs = forward_guess(self, dc, data)
        return dc.pack_guess(states_b, states_c, inputs, dc.horizon(data))

    def solve(
        self,
        dc: DirectCollocation,
        warm: CollocationSolution | None = None,
        data: OcpData | None = None,
    ):
        """Solve on the built transcription `dc`, warm-started from `warm` if given; `data`
        (default `self.data()`) may carry a refined mesh's `interval_fractions`."""
        data = data if data is not None else self.data()
        if warm is not None and warm.primal.size == dc.n_var:
            sol = dc.solve(data, warm.primal)
        elif self.codesign is not None:
            sol = self._solve_design_free(dc, data)
        else:
            sol = dc.solve(data, self.guess(dc, data))
        return sol, data

    def _solve_design_free(self, dc: DirectCollocation, data: OcpData) -> CollocationSolution:
        """Co-design in two stages: the trajectory with the design held at its guess (an
        ordinary solve), then the design released from there; if the first stage fails, the
        design is released from the forward guess directly. A first long step in v0 away from
        an unconverged trajectory otherwise lands IPOPT in infeasible regions."""
        guess = self.guess(dc, data)
        held = replace(data, design_lb=data.design_guess, design_ub=data.design_guess)
        first = dc.solve(held, guess)
        sol = dc.solve(data, first.primal if first.success else guess)
        sol.wall_time += first.wall_time
        sol.iterations += max(first.iterations, 0)
        return sol
