"""Direct collocation, generic over an `OdeModel`: the one transcription of every OCP and the NMPC.

The horizon [0, T] is cut into N intervals of length h = T/N or, built with
`mesh="variable"`, h_k = T f_k with the fractions f_k of T given at call time
(`OcpData.interval_fractions`, uniform when None: a refined mesh, `ocp/refine.py`, is
solved without rebuilding for each placement of the intervals). On interval k the state is a
Lagrange polynomial through the boundary state X_k and d collocation states at
t_k + h τ_j (Legendre or Radau points, degree d ∈ 1..5); the input u_k is constant on it.
Collocation equations enforce ẋ = f(x, u_k, d, p) at the collocation points; continuity links
the polynomial's end value to X_{k+1}. Path constraints are imposed at every distinct state
point of the discretisation: the boundaries X_1..X_N and the interior collocation points
(for Radau the last collocation point *is* the boundary). Running costs use the collocation
quadrature. Soft path rows get one non-negative slack per point with an exact (L1) penalty.

The constraint vector g is a sequence of named blocks (`ConstraintBlock`, in the order of
`DirectCollocation.constraint_layout`: initial, defect, continuity, path, soft_lower, soft_upper,
terminal, duration_chain). g, its bounds, its equality rows, the receding-horizon shift of its
multipliers and fatrop's stage-wise order are all generated from that one list, so that the
order is written down once.

Everything numeric — initial state, parameters, weights, references, disturbances, bounds, the
horizon length — is a call-time argument, so a solver is built once per structure and reused
(batches, sweeps, receding horizon). Variables and constraints are scaled by the model's and
the problem's typical magnitudes; the NLP sees numbers of order one.

Design parameters as decision variables (co-design): an `OcpStructure` may carry a
`DesignSpace`: a few decision variables z (bounds and guess at call time) from which the
model's parameter vector is computed, p_model = map(z, p), and a cost term added to the
objective. The initial state may then be left free, constrained instead by `initial` rows
g0(x(0), u_0, d(0), r(0), p_model) ∈ [lb, ub] (e.g. an equilibrium of the design) and by the
path rows, imposed at X_0 as well (the last column of the path block). Without either, the NLP
is exactly the fixed-parameter one (x(0) = x_init). The receding-horizon shifts assume a fixed
initial state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import casadi as ca
import numpy as np

from bmvsa_ocp.ocp import jit

SCHEMES = ("radau", "legendre")


@dataclass(frozen=True)
class CollocationScheme:
    """Collocation points and the matrices of the interpolating polynomial."""

    points: Literal["radau", "legendre"] = "radau"
    degree: int = 3

    def __post_init__(self) -> None:
        if self.points not in SCHEMES:
            raise ValueError(f"collocation points must be one of {SCHEMES}, got {self.points!r}")
        if not 1 <= self.degree <= 5:
            raise ValueError(f"collocation degree must be 1 to 5, got {self.degree}")

    @property
    def tau(self) -> np.ndarray:
        """[0, τ_1, …, τ_d] on the unit interval."""
        return np.append(0.0, ca.collocation_points(self.degree, self.points))

    def coefficients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(C, D, B): derivative matrix C[r, j] = ℓ_r'(τ_j), end values D[r] = ℓ_r(1),
        quadrature weights B[r] = ∫_0^1 ℓ_r (the textbook CasADi construction)."""
        tau = self.tau
        d = self.degree
        C = np.zeros((d + 1, d + 1))
        D = np.zeros(d + 1)
        B = np.zeros(d + 1)
        for r in range(d + 1):
            poly = np.poly1d([1.0])
            for s in range(d + 1):
                if s != r:
                    poly *= np.poly1d([1.0, -tau[s]]) / (tau[r] - tau[s])
            D[r] = poly(1.0)
            dpoly = np.polyder(poly)
            C[r, :] = [dpoly(tau[j]) for j in range(d + 1)]
            B[r] = np.polyint(poly)(1.0)
        return C, D, B

    def basis(self, s) -> np.ndarray:
        """Lagrange basis through [0, τ_1, …, τ_d] at points `s` of the unit interval:
        len(s) × (d + 1), so that basis @ [x_0, x_1, …, x_d] is the interval's polynomial
        there (the warm start of a refined mesh evaluates the old polynomials with it)."""
        tau, s = self.tau, np.atleast_1d(np.asarray(s, dtype=float))
        out = np.ones((s.size, tau.size))
        for r in range(tau.size):
            for q in range(tau.size):
                if q != r:
                    out[:, r] *= (s - tau[q]) / (tau[r] - tau[q])
        return out

    @property
    def interior(self) -> list[int]:
        """Collocation points that are not interval boundaries (Radau's τ_d = 1 is one)."""
        return (
            list(range(1, self.degree))
            if self.points == "radau"
            else list(range(1, self.degree + 1))
        )


@dataclass(frozen=True)
class DesignSpace:
    """Design parameters that are decision variables of the NLP (co-design).

    `parameters` maps (z, p) — the design variables (physical units) and the call-time
    parameter vector — to the model's parameter vector; `cost` (z, p) -> 1 is added to the
    objective, times the call-time `OcpData.design_weight`.
    """

    names: tuple[str, ...]
    scale: np.ndarray  # typical magnitudes of z: the NLP sees z / scale
    parameters: ca.Function  # (z, p) -> p_model
    cost: ca.Function  # (z, p) -> 1

    @property
    def size(self) -> int:
        """Number of design variables."""
        return len(self.names)


@dataclass(frozen=True)
class OcpStructure:
    """What the solver is built from: the model and the symbolic shape of cost and constraints.

    Functions take (x, u, d, r, p) — state, input, disturbance, references, parameters — and the
    running cost also w (weights). Bounds and all numbers come at solve time.
    """

    model: object  # OdeModel
    reference_names: tuple[str, ...]
    weight_names: tuple[str, ...]
    stage_cost: ca.Function  # (x, u, d, r, p, w) -> 1, integrated over time
    path: ca.Function  # (x, u, d, r, p) -> ng, imposed at every state point
    path_names: tuple[str, ...]
    path_scale: np.ndarray
    soft_rows: tuple[int, ...] = ()
    terminal: ca.Function | None = None  # (x, u, d, r, p) -> nT at t = T
    terminal_names: tuple[str, ...] = ()
    terminal_scale: np.ndarray = field(default_factory=lambda: np.ones(0))
    free_time: bool = False
    design: DesignSpace | None = None
    initial: ca.Function | None = None  # (x, u, d, r, p) -> n0 at t = 0, replaces x(0) = x_init
    initial_names: tuple[str, ...] = ()
    initial_scale: np.ndarray = field(default_factory=lambda: np.ones(0))
    #: (x, u, d, r, p, w) -> 1 added to the objective at t = T (a Mayer term: the hammer's
    #: release speed)
    terminal_cost: ca.Function | None = None
    #: (x, u, d, r, p) -> nh held along the path: h(X_k) = h(X_{k−1}) at every boundary
    #: k = 1..N, so h(X_k) = h(X_0) (a level the solver chooses once: constant stiffness)
    hold: ca.Function | None = None
    hold_names: tuple[str, ...] = ()
    #: x(T) = x(0) for every state (periodic orbits; the initial state must then be free)
    periodic: bool = False
    #: free time only: add T to the objective (minimum time); False for a free horizon that
    #: is only bounded (`OcpData.duration_bounds`)
    time_cost: bool = True
    #: phases (free time only): the intervals of each phase, in order, summing to N. Each
    #: phase has its own duration T_p (its intervals h = T_p / N_p; a fixed phase has equal
    #: bounds), and `junction` rows at its last boundary
    phase_intervals: tuple[int, ...] = ()
    junction: ca.Function | None = None  # (x, u, d, r, p) -> nj at the end of every phase
    junction_names: tuple[str, ...] = ()
    junction_scale: np.ndarray = field(default_factory=lambda: np.ones(0))
    #: (x, u, d, r, p, w) -> nres with stage_cost = ‖residuals‖² (a least-squares cost): the
    #: Gauss-Newton Hessian of the condensed real-time iteration (`ocp/condensed.py`); None:
    #: the cost is not given in that form
    stage_residuals: ca.Function | None = None


@dataclass
class OcpData:
    """Numbers for one solve. Signals are sampled on the grid given by `DirectCollocation.times`."""

    x_init: np.ndarray
    params: np.ndarray
    weights: np.ndarray
    duration: float  # T (the initial guess of T when time is free)
    disturbance: object  # callable t -> (nd, len(t)) array
    reference: object  # callable t -> (nr, len(t)) array
    path_lb: np.ndarray
    path_ub: np.ndarray
    input_lb: np.ndarray
    input_ub: np.ndarray
    terminal_lb: np.ndarray | None = None
    terminal_ub: np.ndarray | None = None
    soft_weight: float = 1e3
    duration_bounds: tuple[float, float] | None = None  # free time only: cost = T + ∫ L
    initial_lb: np.ndarray | None = None  # bounds of the `initial` rows (structure has them)
    initial_ub: np.ndarray | None = None
    design_lb: np.ndarray | None = None  # bounds and guess of the design variables z
    design_ub: np.ndarray | None = None
    design_guess: np.ndarray | None = None
    design_weight: float = 1.0
    # phases: per-phase duration guesses and bounds (replace duration / duration_bounds for
    # the grid), junction bounds (nj × phases), hold bounds (nh × N, default = 0)
    phase_durations: tuple[float, ...] | None = None
    phase_duration_bounds: tuple[tuple[float, float], ...] | None = None
    junction_lb: np.ndarray | None = None
    junction_ub: np.ndarray | None = None
    hold_lb: np.ndarray | None = None
    hold_ub: np.ndarray | None = None
    #: interval lengths as fractions of T (N positive numbers, normalised to sum 1) for a
    #: transcription built with mesh="variable"; None: uniform, h = T/N. A refined mesh
    #: (`ocp/refine.py`); the receding-horizon shift assumes the uniform grid.
    interval_fractions: np.ndarray | None = None


@dataclass(frozen=True)
class WarmStart:
    """A primal (and dual) start in the solver's own variable order, as CasADi DMs.

    The receding-horizon loop passes these from one solve to the next without converting to
    NumPy and back (each conversion of a vector of this size costs tens of microseconds);
    `DirectCollocation.shift` moves one an interval ahead."""

    x0: ca.DM
    lam_x0: ca.DM | None = None
    lam_g0: ca.DM | None = None


@dataclass(frozen=True)
class SolverBounds:
    """lbx, ubx, lbg, ubg as CasADi DMs in the solver's own order (`DirectCollocation.
    solver_bounds`): computed once when they do not change between solves."""

    lbx: ca.DM
    ubx: ca.DM
    lbg: ca.DM
    ubg: ca.DM


#: Where a block's rows go in the stage-wise (fatrop) order of g, per interval k: "lead" rows
#: open stage k (the continuity gap: fatrop reads x_{k+1} − F(x_k, u_k) as the dynamics),
#: "start" rows follow them in stage 0 only (the initial condition), "stage" rows come last,
#: block after block in layout order. None: the block has no place in that order.
StageRule = Literal["lead", "start", "stage"] | None


@dataclass(frozen=True)
class ConstraintBlock:
    """One block of the constraint vector g in the block layout (`DirectCollocation.
    constraint_layout`): the single description from which g, its bounds, its equality rows,
    the receding-horizon shift of its multipliers and the stage-wise order are all generated.

    A block is `columns` columns of `rows` rows each, stored column after column. An
    interval-indexed block (`intervals` = N > 0) holds `groups` groups of N columns, column
    c = group · N + k belonging to interval k, then `extra` columns that belong to no interval
    (the path rows at a free X_0); the receding-horizon shift moves its interval columns one
    interval earlier. A block with `intervals` = 0 has `groups` columns and does not shift.
    """

    name: str
    rows: int  # rows per column (per point, interval or chain link)
    groups: int = 1  # point-groups of N columns (interval-indexed), else the number of columns
    intervals: int = 0  # N if the block is indexed by interval (and shifts), else 0
    equality: bool = False  # lbg = ubg by construction, whatever the data
    stage: StageRule = None  # its place in the stage-wise order (`StageRule`)
    extra: int = 0  # columns after the interval-indexed ones, not indexed by an interval

    @property
    def columns(self) -> int:
        """Number of columns (points, intervals or links) of the block."""
        return self.groups * max(self.intervals, 1) + self.extra

    @property
    def size(self) -> int:
        """Number of rows of g in the block."""
        return self.rows * self.columns

    @property
    def shifts(self) -> bool:
        """Whether the block is interval-indexed: its multipliers move one interval ahead in
        the receding horizon (the others are left where they are)."""
        return self.intervals > 0


@dataclass
class CollocationSolution:
    """A solved (or failed) transcription, in physical units.

    The solver's raw output is kept; the arrays (states, inputs, multipliers …) are computed
    from it on first access, so that a real-time loop that reads one input pays for nothing
    else."""

    success: bool
    status: str
    iterations: int
    wall_time: float
    objective: float
    _dc: DirectCollocation = field(repr=False)
    _raw: dict = field(repr=False)
    _params: np.ndarray = field(repr=False)

    def warm_start(self) -> WarmStart:
        """This solution (primal and dual) as the start of another solve."""
        return WarmStart(self._raw["x"], self._raw["lam_x"], self._raw["lam_g"])

    @cached_property
    def primal(self) -> np.ndarray:
        """The scaled NLP solution in the block layout (X, XC, U, SL, T)."""
        return self._dc.to_blocks(np.array(self._raw["x"]).ravel())

    @cached_property
    def lam_x(self) -> np.ndarray:
        """Bound multipliers in the block layout."""
        return self._dc.to_blocks(np.array(self._raw["lam_x"]).ravel())

    @cached_property
    def lam_g(self) -> np.ndarray:
        """Constraint multipliers in the block layout of `DirectCollocation`'s g."""
        return self._dc.to_blocks(np.array(self._raw["lam_g"]).ravel(), constraints=True)

    @cached_property
    def _trajectory(self) -> dict[str, np.ndarray]:
        return self._dc.unpack(self.primal, self._params)

    @property
    def duration(self) -> float:
        """Horizon length T [s]."""
        return self._trajectory["duration"]

    @property
    def times(self) -> np.ndarray:
        """Boundary times t_0..t_N [s]."""
        return self._trajectory["times"]

    @property
    def states(self) -> np.ndarray:
        """nx × (N+1) states at the boundaries, physical units."""
        return self._trajectory["states"]

    @property
    def inputs(self) -> np.ndarray:
        """nu × N piecewise-constant inputs, physical units."""
        return self._trajectory["inputs"]

    @property
    def colloc_times(self) -> np.ndarray:
        """N × d collocation times [s]."""
        return self._trajectory["colloc_times"]

    @property
    def colloc_states(self) -> np.ndarray:
        """nx × N × d collocation states, physical units."""
        return self._trajectory["colloc_states"]

    @cached_property
    def _design_and_parameters(self) -> tuple[np.ndarray, np.ndarray]:
        return self._dc.model_parameters(self.primal, self._params)

    @property
    def design(self) -> np.ndarray:
        """The design variables z (physical units); empty without a design space."""
        return self._design_and_parameters[0]

    @property
    def parameters(self) -> np.ndarray:
        """The model's parameter vector used (the design's, under co-design)."""
        return self._design_and_parameters[1]

    @property
    def max_slack(self) -> float:
        """Largest soft-constraint slack (scaled), 0 without soft rows."""
        return self._trajectory["max_slack"]


class DirectCollocation:
    """A direct-collocation NLP for an `OcpStructure`, built once, solved many times."""

    def __init__(
        self,
        structure: OcpStructure,
        intervals: int,
        scheme: CollocationScheme | None = None,
        solver: str = "ipopt",
        solver_options: dict | None = None,
        path_points: Literal["all", "boundaries"] = "all",
        stagewise: bool | None = None,
        mesh: Literal["uniform", "variable"] = "uniform",
    ) -> None:
        if intervals < 1:
            raise ValueError(f"intervals must be ≥ 1, got {intervals}")
        if mesh not in ("uniform", "variable"):
            raise ValueError(f"mesh must be 'uniform' or 'variable', got {mesh!r}")
        # interval lengths: h = T/N, or T f_k with the fractions f_k given at call time
        # (`OcpData.interval_fractions`; a refined mesh, `ocp/refine.py`)
        self.variable_mesh = mesh == "variable"
        self._sources: tuple[np.ndarray, np.ndarray] | None = None  # the shift (`set_shift`)
        self.structure = structure
        self.model = structure.model
        self.N = intervals
        self.scheme = scheme or CollocationScheme()
        options = dict(solver_options or {})  # `_solver_options` pops from it: a copy
        # the stage-wise order (`_stage_variable_order`, `_stage_constraint_order`): for a
        # structure-exploiting solver — fatrop as the NLP solver, or as sqpmethod's QP solver
        # (fatrop, hpipm: `stage_structure`); None: exactly when the NLP solver is fatrop
        self.stagewise = solver == "fatrop" if stagewise is None else bool(stagewise)
        if path_points not in ("all", "boundaries"):
            raise ValueError(f"path_points must be 'all' or 'boundaries', got {path_points!r}")
        # where path rows are imposed: every distinct state point, or the boundaries only
        # (the shooting nodes, as receding-horizon codes do: half the rows at degree 2)
        self.path_points = path_points
        if self.stagewise and (
            self.scheme.points != "radau"
            or structure.free_time
            or structure.terminal is not None
            or structure.design is not None
            or structure.initial is not None
            or structure.hold is not None
            or structure.terminal_cost is not None
        ):
            raise ValueError(
                "the stage-wise (fatrop, hpipm) layout needs Radau points, a fixed horizon, no "
                "terminal constraints and no design variables"
            )
        self._grid_cache: dict[float, tuple[np.ndarray, ...]] = {}
        self._build(solver, options)

    # ----------------------------------------------------------------- layout
    def _layout(self) -> None:
        m, s, N, d = self.model, self.structure, self.N, self.scheme.degree
        self.nx, self.nu, self.nd, self.np = m.nx, m.nu, m.nd, m.np
        self.nr, self.nw = len(s.reference_names), len(s.weight_names)
        self.ng = s.path.size1_out(0)
        # rows imposed as hard constraints; a soft row appears only in its two slack rows
        self.hard_rows = tuple(i for i in range(self.ng) if i not in s.soft_rows)
        self.n_hard = len(self.hard_rows)
        self.nT = s.terminal.size1_out(0) if s.terminal is not None else 0
        self.n_init = s.initial.size1_out(0) if s.initial is not None else self.nx
        self.nz = s.design.size if s.design is not None else 0
        self.nh = s.hold.size1_out(0) if s.hold is not None else 0
        self.phase_counts = tuple(s.phase_intervals) or (N,)
        if sum(self.phase_counts) != N or min(self.phase_counts) < 1:
            raise ValueError(f"phase intervals {self.phase_counts} must be ≥ 1 and sum to {N}")
        if len(self.phase_counts) > 1 and not s.free_time:
            raise ValueError("phases need a free-time structure (a fixed phase: equal bounds)")
        if len(self.phase_counts) > 1 and self.variable_mesh:
            raise ValueError("phases have uniform intervals within each phase: mesh='uniform'")
        self.phase_of = np.repeat(np.arange(len(self.phase_counts)), self.phase_counts)
        self.phase_ends = np.cumsum(self.phase_counts)  # boundary index of each phase's end
        self.nj = s.junction.size1_out(0) if s.junction is not None else 0
        # the duration chain links neighbouring intervals of one phase
        self._chain = np.flatnonzero(self.phase_of[:-1] == self.phase_of[1:])
        if s.periodic and s.initial is None:
            raise ValueError("a periodic structure needs a free initial state (`initial` rows)")
        self.path_interior = self.scheme.interior if self.path_points == "all" else []
        self.n_int = len(self.path_interior)
        # path-constraint points: boundaries + interior, and X_0 when the initial state is free
        self.free_initial = s.initial is not None
        self.n_points = N * (1 + self.n_int) + (1 if self.free_initial else 0)
        self.n_soft = len(s.soft_rows)
        sizes = {
            "X": self.nx * (N + 1),
            "XC": self.nx * d * N,
            "U": self.nu * N,
            "SL": self.n_soft * self.n_points,
            "T": N if s.free_time else 0,  # one horizon copy per interval, chained: sparse KKT
            "Z": self.nz,
        }
        self._offsets = {}
        start = 0
        for key, size in sizes.items():
            self._offsets[key] = (start, start + size)
            start += size
        self.n_var = start
        psizes = {
            "x_init": self.nx,
            "p": self.np,
            "w": self.nw,
            "soft": 1,
            "T": 1,
            "F": N if self.variable_mesh else 0,  # 1 / f_k: T over each interval's length
            "Db": self.nd * (N + 1),
            "Dc": self.nd * d * N,
            "Rb": self.nr * (N + 1),
            "Rc": self.nr * d * N,
            "wz": 1 if self.nz else 0,
        }
        self._poffsets = {}
        start = 0
        for key, size in psizes.items():
            self._poffsets[key] = (start, start + size)
            start += size
        self.n_par = start
        self._constraints = self._constraint_blocks()
        self._g_slices = {}
        start = 0
        for block in self._constraints:
            self._g_slices[block.name] = slice(start, start + block.size)
            start += block.size
        self._n_g = start

    def _constraint_blocks(self) -> tuple[ConstraintBlock, ...]:
        """The blocks of g in order (see `constraint_layout`)."""
        s, N, d = self.structure, self.N, self.scheme.degree
        groups = 1 + self.n_int  # point columns per interval: its boundary, then interior points
        extra = 1 if self.free_initial else 0  # X_0's column, after the interval-indexed ones
        blocks = [
            # x(0) = x_init, or the `initial` rows when the initial state is free
            ConstraintBlock("initial", self.n_init, equality=s.initial is None, stage="start"),
            ConstraintBlock("defect", self.nx * d, intervals=N, equality=True, stage="stage"),
            ConstraintBlock("continuity", self.nx, intervals=N, equality=True, stage="lead"),
            ConstraintBlock("path", self.n_hard, groups, N, stage="stage", extra=extra),
        ]
        if self.n_soft:  # Gs + s ≥ lb and Gs − s ≤ ub, on the same point columns as `path`
            blocks += [
                ConstraintBlock(name, self.n_soft, groups, N, stage="stage", extra=extra)
                for name in ("soft_lower", "soft_upper")
            ]
        if self.nT:
            blocks.append(ConstraintBlock("terminal", self.nT))
        if self.nh:  # h(X_k) − h(X_{k−1}), k = 1..N (bounds: 0 where held)
            blocks.append(ConstraintBlock("hold", self.nh, N))
        if self.nj:  # at the last boundary of every phase
            blocks.append(ConstraintBlock("junction", self.nj, len(self.phase_counts)))
        if s.periodic:  # X_N − X_0
            blocks.append(ConstraintBlock("periodic", self.nx, equality=True))
        if s.free_time:  # T_k = T_{k+1}: one row per link of neighbouring intervals of a phase
            blocks.append(ConstraintBlock("duration_chain", 1, len(self._chain), equality=True))
        return tuple(blocks)

    def constraint_layout(self) -> tuple[ConstraintBlock, ...]:
        """The blocks of the constraint vector g in the block layout, in order: initial,
        defect, continuity, path (hard rows), soft_lower, soft_upper, terminal, hold, junction,
        periodic, duration_chain (the last seven only when present). The solver's g, its bounds, its
        equality rows, the dual shift and the stage-wise order are all generated from it."""
        return self._constraints

    def block_slice(self, name: str) -> slice:
        """The rows of block `name` in the block-layout g (and lam_g: `CollocationSolution.
        lam_g`)."""
        try:
            return self._g_slices[name]
        except KeyError:
            raise KeyError(
                f"no constraint block {name!r} in this transcription; it has {list(self._g_slices)}"
            ) from None

    def _in_layout(self, parts: dict, size: Callable[[object], int] = ca.MX.numel) -> list:
        """The values of `parts` (block name -> the block's rows: expressions or arrays) in
        layout order, each checked to have the block's size (`size` measures one value): the
        one place where g and its bounds are put in order."""
        names = [b.name for b in self._constraints]
        if set(parts) != set(names):
            raise ValueError(f"constraint blocks {sorted(parts)} do not match the layout {names}")
        for block in self._constraints:
            if size(parts[block.name]) != block.size:
                raise ValueError(
                    f"constraint block {block.name!r} has {size(parts[block.name])} rows, "
                    f"the layout {block.size}"
                )
        return [parts[name] for name in names]

    def _stage_variable_order(self) -> np.ndarray:
        """Positions in the block layout of the stage-wise variables x_0, u_0, x_1, u_1, …, x_N
        (u_k = [q_k, collocation states of k, slacks of k's points])."""
        N, nx, nu, d = self.N, self.nx, self.nu, self.scheme.degree
        o = self._offsets
        order = []
        for k in range(N):
            order += list(o["X"][0] + k * nx + np.arange(nx))
            order += list(o["U"][0] + k * nu + np.arange(nu))
            order += list(o["XC"][0] + k * nx * d + np.arange(nx * d))
            for g in range(1 + self.n_int):
                order += list(o["SL"][0] + (g * N + k) * self.n_soft + np.arange(self.n_soft))
        order += list(o["X"][0] + N * nx + np.arange(nx))
        return np.array(order, dtype=int)

    def _stage_constraint_order(self) -> np.ndarray:
        """Block-layout rows of g in stage order, from the blocks' `stage` rules: per interval
        k, the continuity gap of k first (x_{k+1} − F(x_k, u_k), fatrop's dynamics), then in
        stage 0 the initial condition, then the defects of k and, point column after point
        column, the path and the soft rows of k."""
        blocks = self._constraints
        # "start" blocks are taken whole, "lead" and "stage" ones column by interval column
        unplaced = [
            b.name for b in blocks if b.stage is None or b.extra or (b.stage == "start") == b.shifts
        ]
        if unplaced:
            raise ValueError(f"constraint blocks {unplaced} have no place in the stage order")
        order = []
        for k in range(self.N):
            for rule in ("lead", "start", "stage"):
                for b in (b for b in blocks if b.stage == rule):
                    start = self.block_slice(b.name).start
                    if rule == "start":  # not interval-indexed: the whole block, in stage 0
                        order += list(range(start, start + b.size)) if k == 0 else []
                    else:  # its columns of interval k, group after group
                        for g in range(b.groups):
                            order += list(start + (g * self.N + k) * b.rows + np.arange(b.rows))
        return np.array(order, dtype=int)

    def stage_structure(self) -> dict[str, object]:
        """The stage dimensions of the stage-wise layout, as CasADi's structure-exploiting QP
        interfaces (hpipm, fatrop with `structure_detection: manual`) take them: N, nx (N+1),
        nu (N+1, the last 0: hpipm's convention) and ng (N+1) — per stage k < N, x_k (nx), u_k
        = [q_k, the collocation states and the slacks of interval k] and the rows of g after
        stage k's continuity gap (the initial condition in stage 0, the defects, the path and
        soft rows of k); stage N is x_N alone, without rows."""
        if not self.stagewise:
            raise ValueError("stage dimensions need the stage-wise layout (stagewise=True)")
        N, d = self.N, self.scheme.degree
        nu = self.nu + self.nx * d + self.n_soft * (1 + self.n_int)
        lead = sum(b.rows * b.groups for b in self._constraints if b.stage == "lead")
        start = sum(b.size for b in self._constraints if b.stage == "start")
        stage = sum(b.rows * b.groups for b in self._constraints if b.stage == "stage")
        ng = [start + stage] + [stage] * (N - 1) + [0]
        if lead != self.nx or sum(ng) + N * lead != self._n_g:
            raise ValueError("the constraint layout does not split into stages")
        return {"N": N, "nx": [self.nx] * (N + 1), "nu": [nu] * N + [0], "ng": ng}

    def _equality_rows(self) -> np.ndarray:
        """True for the rows of g (block layout) that are equalities by construction."""
        return np.concatenate([np.full(b.size, b.equality, dtype=bool) for b in self._constraints])

    def _slice(self, vec, key, offsets=None):
        a, b = (offsets or self._offsets)[key]
        return vec[a:b]

    # ------------------------------------------------------------------ build
    def _stage_function(self) -> ca.Function:
        """Collocation defects, polynomial end value and quadrature of one interval (SX)."""
        m, s, d = self.model, self.structure, self.scheme.degree
        C, D, B = self.scheme.coefficients()
        xs = np.asarray(m.state_scale, dtype=float)
        x0 = ca.SX.sym("x0", self.nx)
        Xc = ca.SX.sym("Xc", self.nx, d)
        u = ca.SX.sym("u", self.nu)
        h = ca.SX.sym("h")
        Dc = ca.SX.sym("Dc", self.nd, d)
        Rc = ca.SX.sym("Rc", self.nr, d)
        p = ca.SX.sym("p", self.np)
        w = ca.SX.sym("w", self.nw)
        pts = [x0] + [Xc[:, j] for j in range(d)]
        defects, cost = [], 0
        x_end = D[0] * x0
        for j in range(1, d + 1):
            xp = sum(C[r, j] * pts[r] for r in range(d + 1))
            f = m.ode(pts[j], u, Dc[:, j - 1], p)
            defects.append((h * f - xp) / xs)
            cost += B[j] * h * s.stage_cost(pts[j], u, Dc[:, j - 1], Rc[:, j - 1], p, w)
            x_end += D[j] * pts[j]
        return ca.Function(
            "interval",
            [x0, Xc, u, h, Dc, Rc, p, w],
            [ca.vertcat(*defects), x_end, cost],
            ["x0", "Xc", "u", "h", "Dc", "Rc", "p", "w"],
            ["defect", "x_end", "cost"],
        )

    def _build(self, solver: str, options: dict) -> None:
        self._layout()
        if self.stagewise:
            self._vperm = self._stage_variable_order()
            self._vinv = np.argsort(self._vperm)
        s, N, d = self.structure, self.N, self.scheme.degree
        nx, nu, nd, nr = self.nx, self.nu, self.nd, self.nr
        xs = ca.DM(np.asarray(self.model.state_scale, dtype=float))
        us = ca.DM(np.asarray(self.model.input_scale, dtype=float))
        W = ca.MX.sym("W", self.n_var)
        V = W[self._vinv] if self.stagewise else W
        P = ca.MX.sym("P", self.n_par)
        X = ca.reshape(self._slice(V, "X"), nx, N + 1) * ca.repmat(xs, 1, N + 1)
        XC = ca.reshape(self._slice(V, "XC"), nx * d, N) * ca.repmat(xs, d, N)
        U = ca.reshape(self._slice(V, "U"), nu, N) * ca.repmat(us, 1, N)
        SL = ca.reshape(self._slice(V, "SL"), self.n_soft, self.n_points)
        pp = lambda k: self._slice(P, k, self._poffsets)  # noqa: E731
        x_init, p, w = pp("x_init"), pp("p"), pp("w")
        z = None
        if s.design is not None:  # the model's parameters follow the design variables
            z = self._slice(V, "Z") * ca.DM(np.asarray(s.design.scale, dtype=float))
            p_call, p = p, s.design.parameters(z, p)
        # h_k = T f_k = T / (1 / f_k) on a variable mesh (1 / f_k are parameters), T / N on
        # the uniform one (the NLP as it was before meshes could vary, to the last bit)
        per = pp("F").T if self.variable_mesh else N
        if s.free_time:
            TT = self._slice(V, "T")
            # h: 1 × N, equal within a phase by the chain constraints below (T / N, or T / (1 /
            # f_k) on a variable mesh, with one phase; T_p / N_p with phases)
            if len(self.phase_counts) > 1:
                per = ca.DM(np.asarray(self.phase_counts, dtype=float)[self.phase_of]).T
            h = TT.T / per
            firsts = [0, *(int(k) for k in self.phase_ends[:-1])]
            T = ca.sum1(TT[firsts])  # Σ_p T_p (T_0 alone: the one-phase NLP as it was)
        else:
            T = pp("T")[0]
            h = T / per  # 1 × N on a variable mesh, else one number
        Db = ca.reshape(pp("Db"), nd, N + 1)
        Dc = ca.reshape(pp("Dc"), nd * d, N)
        Rb = ca.reshape(pp("Rb"), nr, N + 1)
        Rc = ca.reshape(pp("Rc"), nr * d, N)

        stage = self._stage_function().map(N)
        defect, x_end, cost = stage(
            X[:, :N],
            ca.reshape(XC, nx, d * N),
            U,
            h,
            ca.reshape(Dc, nd, d * N),
            ca.reshape(Rc, nr, d * N),
            p,
            w,
        )
        # map() takes Xc of the single call (nx × d) side by side: nx × (d N)
        # x_{k+1} − F(x_k, u_k) in scaled variables: the coefficient of x_{k+1} is exactly 1
        Xs = ca.reshape(self._slice(V, "X"), nx, N + 1)
        continuity = Xs[:, 1:] - x_end / ca.repmat(xs, 1, N)

        # path constraints at boundaries X_1..X_N (input of the interval that ends there) ...
        gscale = ca.DM(np.asarray(s.path_scale, dtype=float))
        # stage-wise layout (fatrop): Radau's last collocation state *is* X_{k+1}; using it keeps
        # every path row of interval k inside stage k
        Xb = XC[(d - 1) * nx :, :] if self.stagewise else X[:, 1:]
        path_b = s.path.map(N)(Xb, U, Db[:, 1:], Rb[:, 1:], p) / ca.repmat(gscale, 1, N)
        blocks = [path_b]
        # ... and at interior collocation points
        if self.n_int:
            idx = self.path_interior
            XCi = ca.horzcat(*[XC[(j - 1) * nx : j * nx, :] for j in idx])  # nx × (n_int N)
            Dci = ca.horzcat(*[Dc[(j - 1) * nd : j * nd, :] for j in idx])
            Rci = ca.horzcat(*[Rc[(j - 1) * nr : j * nr, :] for j in idx])
            Ui = ca.repmat(U, 1, self.n_int)
            path_i = s.path.map(N * self.n_int)(XCi, Ui, Dci, Rci, p)
            blocks.append(path_i / ca.repmat(gscale, 1, N * self.n_int))
        if self.free_initial:  # a decision now, not data checked beforehand: limits hold there too
            blocks.append(s.path(X[:, 0], U[:, 0], Db[:, 0], Rb[:, 0], p) / gscale)
        G = ca.horzcat(*blocks)  # ng × n_points

        if s.initial is not None:  # a free initial state, constrained by the `initial` rows
            iscale = ca.DM(np.asarray(s.initial_scale, dtype=float))
            g0 = s.initial(X[:, 0], U[:, 0], Db[:, 0], Rb[:, 0], p) / iscale
        else:
            g0 = X[:, 0] / xs - x_init / xs

        parts = {
            "initial": g0,
            "defect": ca.vec(defect),
            "continuity": ca.vec(continuity),
            "path": ca.vec(G[list(self.hard_rows), :]),
        }
        obj = ca.sum2(cost)
        if z is not None:
            obj += pp("wz")[0] * s.design.cost(z, p_call)
        if self.n_soft:
            rows = list(s.soft_rows)
            Gs = G[rows, :]
            parts["soft_lower"] = ca.vec(Gs + SL)  # Gs + s ≥ lb
            parts["soft_upper"] = ca.vec(Gs - SL)  # Gs − s ≤ ub
            hrow = h if h.numel() > 1 else ca.repmat(h, 1, N)
            hp = ca.repmat(hrow, self.n_soft, 1 + self.n_int)
            if self.free_initial:  # X_0's slack weighs like one boundary point
                hp = ca.horzcat(hp, ca.repmat(hrow[0], self.n_soft, 1))
            obj += pp("soft")[0] / (1 + self.n_int) * ca.sum1(ca.sum2(SL * hp))
        if self.nT:
            tscale = ca.DM(np.asarray(s.terminal_scale, dtype=float))
            gT = s.terminal(X[:, N], U[:, N - 1], Db[:, N], Rb[:, N], p) / tscale
            parts["terminal"] = gT
        if s.terminal_cost is not None:
            obj += s.terminal_cost(X[:, N], U[:, N - 1], Db[:, N], Rb[:, N], p, w)
        if self.nh:
            # chained, h(X_k) − h(X_{k−1}): the same level, with a banded Jacobian
            h0 = s.hold(X[:, 0], U[:, 0], Db[:, 0], Rb[:, 0], p)
            hk = s.hold.map(N)(X[:, 1:], U, Db[:, 1:], Rb[:, 1:], p)
            parts["hold"] = ca.vec(hk - ca.horzcat(h0, hk[:, :-1]))
        if self.nj:
            jscale = ca.DM(np.asarray(s.junction_scale, dtype=float))
            ends = [int(k) for k in self.phase_ends]
            Xe = X[:, ends]
            Ue = U[:, [k - 1 for k in ends]]
            gj = s.junction.map(len(ends))(Xe, Ue, Db[:, ends], Rb[:, ends], p)
            parts["junction"] = ca.vec(gj / ca.repmat(jscale, 1, len(ends)))
        if s.periodic:
            parts["periodic"] = Xs[:, N] - Xs[:, 0]
        if s.free_time and s.time_cost:
            obj += T
        if s.free_time:
            chain = self._chain.tolist()
            parts["duration_chain"] = TT[chain] - TT[[k + 1 for k in chain]]
        gall = ca.vertcat(*self._in_layout(parts))  # the order of `constraint_layout`
        opts = self._solver_options(solver, options)
        if self.stagewise:
            self._gperm = self._stage_constraint_order()
            gall = gall[self._gperm]
            if solver == "fatrop":
                opts["equality"] = [bool(e) for e in self._equality_rows()[self._gperm]]
                opts["structure_detection"] = "auto"
            elif solver == "sqpmethod" and opts.get("qpsol") in ("fatrop", "hpipm"):
                opts["qpsol_options"] = self._structured_qp_options(opts)
        nlp = {"x": W, "p": P, "f": obj, "g": gall}
        #: the NLP as built (MX): what other solvers of this one transcription read
        #: (`ocp/condensed.py`), and the cost's residual vector R with f = ‖R‖² + the slacks'
        #: penalty (None without `stage_residuals`)
        self.nlp = nlp
        self.residuals = self._residual_vector(XC, U, Dc, Rc, p, w, h)
        self.solver_name = solver
        self.solver = jit.nlpsol("ocp", solver, nlp, opts)
        zout = z if z is not None else ca.DM.zeros(0, 1)
        self._model_parameters = ca.Function("model_parameters", [W, P], [zout, p])
        if not self.free_initial:  # the receding-horizon shift assumes a fixed initial state
            self._build_shift()

    def _residual_vector(self, XC, U, Dc, Rc, p, w, h) -> ca.MX | None:
        """The stage residuals at every collocation point, times √(B_j h), stacked interval
        after interval ((k, j, row) order): ‖R‖² is the running cost of the quadrature (the
        collocation points carry it; the boundary X_k does not)."""
        s, N, d = self.structure, self.N, self.scheme.degree
        if s.stage_residuals is None or self.stagewise:
            return None
        nx, nd, nr = self.nx, self.nd, self.nr
        B = self.scheme.coefficients()[2][1:]
        cols = np.repeat(np.arange(N), d).tolist()  # column k d + j belongs to interval k
        res = s.stage_residuals.map(N * d)(
            ca.reshape(XC, nx, d * N),
            U[:, cols],
            ca.reshape(Dc, nd, d * N),
            ca.reshape(Rc, nr, d * N),
            p,
            w,
        )
        hk = h[:, cols] if h.numel() > 1 else ca.repmat(h, 1, N * d)
        root = ca.sqrt(hk * ca.repmat(ca.DM(B).T, 1, N))
        return ca.vec(res * ca.repmat(root, res.size1(), 1))

    def _structured_qp_options(self, opts: dict) -> dict:
        """sqpmethod's `qpsol_options` with the stage dimensions of this layout for its
        structure-exploiting QP solver (hpipm: N, nx, nu, ng; fatrop: the same, with
        `structure_detection: manual`), unless they are given."""
        qp = dict(opts.get("qpsol_options", {}))
        if "N" not in qp and qp.get("structure_detection") != "auto":
            qp.update(self.stage_structure())
            if opts["qpsol"] == "fatrop":
                qp["structure_detection"] = "manual"
        return qp

    def _build_shift(self, sources: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """The receding-horizon shift of primal and dual vectors as an index map (it only
        moves and repeats entries), applied in the solver's order by one CasADi Function, in
        MX: its generated C is a gather loop over an index table, not one assignment per entry
        (110 KB of machine code that way, out of the cache at every compiled step).
        `sources`: (node, interval) maps of `shift_sources`; None: one interval ahead."""
        self._sources = sources
        idx_x = self.shift_primal(np.arange(self.n_var, dtype=float)).astype(int)
        idx_g = self.shift_dual(np.arange(self._n_g, dtype=float)).astype(int)
        if self.stagewise:  # conjugate with the permutations: solver order in and out
            idx_x = self._vinv[idx_x[self._vperm]]
            idx_g = np.argsort(self._gperm)[idx_g[self._gperm]]
        w, lx = ca.MX.sym("w", self.n_var), ca.MX.sym("lam_x", self.n_var)
        lg = ca.MX.sym("lam_g", self._n_g)
        self._shift_fn = ca.Function(
            "shift", [w, lx, lg], [w[idx_x.tolist()], lx[idx_x.tolist()], lg[idx_g.tolist()]]
        )

    @staticmethod
    def _solver_options(solver: str, options: dict) -> dict:
        opts = {"expand": True, "print_time": False}
        if solver == "ipopt":
            ipopt = {
                "print_level": 0,
                "sb": "yes",
                "tol": 1e-8,
                "acceptable_tol": 1e-6,
                "max_iter": 1000,
                "linear_solver": "mumps",
                "mu_strategy": "adaptive",
            }
            ipopt.update(options.pop("ipopt", {}))
            opts["ipopt"] = ipopt
        opts.update(options)
        return jit.jit_options(opts) if opts.get("jit") else opts

    # ------------------------------------------------------------ numbers in
    def interval_fractions(self, fractions=None) -> np.ndarray | None:
        """`fractions` checked (N positive finite numbers) and normalised to sum 1; None, or
        equal fractions, is the uniform grid: None."""
        if fractions is None:
            return None
        if not self.variable_mesh:
            raise ValueError(
                "interval_fractions need a transcription built with mesh='variable' "
                "(this one has the uniform grid h = T/N)"
            )
        f = np.asarray(fractions, dtype=float).ravel()
        if f.size != self.N or not np.all(np.isfinite(f)) or np.any(f <= 0):
            raise ValueError(
                f"interval_fractions must be {self.N} positive numbers, got {f.size} "
                f"(min {f.min() if f.size else float('nan'):g})"
            )
        f = f / f.sum()
        # equal fractions are the uniform grid itself (exactly T/N, the boundaries linspace)
        return None if np.ptp(f) <= 1e-14 / self.N else f

    def times(self, duration: float, fractions=None) -> tuple[np.ndarray, np.ndarray]:
        """Boundary times (N+1) and collocation times (N × d) for a horizon `duration` on the
        grid of `fractions` (`OcpData.interval_fractions`; None: uniform) (read-only arrays,
        computed once per duration and grid)."""
        return self._grids(duration, fractions)[:2]

    def sample_times(self, duration: float, fractions=None) -> tuple[np.ndarray, np.ndarray]:
        """Where signals are sampled: boundaries exactly (right limits, for path constraints
        there), collocation points of interval k strictly inside it — Radau's τ_d = 1 takes the
        left limit, so that a step at t_{k+1} acts from interval k+1 on, as it does physically."""
        grids = self._grids(duration, fractions)
        return grids[0], grids[2]

    def _grids(self, duration: float, fractions=None) -> tuple[np.ndarray, ...]:
        """(boundary times, collocation times, collocation sample times, every sample time
        flat: boundaries then collocation samples interval-major), cached per duration and
        grid."""
        cache = self._grid_cache
        f = self.interval_fractions(fractions)
        key = duration if f is None else (duration, f.tobytes())
        if key not in cache:
            if f is None:
                h = self.interval_lengths(duration)
                if len(self.phase_counts) == 1:
                    tb = np.linspace(0.0, float(np.atleast_1d(duration)[0]), self.N + 1)
                else:
                    tb = np.concatenate([[0.0], np.cumsum(h)])
            else:
                h = duration / (1.0 / f)  # h_k as the NLP has it
                tb = duration * np.concatenate([[0.0], np.cumsum(f)])
                tb[-1] = duration
            tc = tb[:-1, None] + h[:, None] * self.scheme.tau[None, 1:]
            tau = np.minimum(self.scheme.tau[1:], 1.0 - 1e-9)
            ts = tb[:-1, None] + h[:, None] * tau[None, :]
            flat = np.concatenate([tb, ts.ravel()])
            for arr in (tb, tc, ts, flat):
                arr.flags.writeable = False
            if len(cache) > 64:  # free-time solves: many durations, keep it bounded
                cache.clear()
            cache[key] = (tb, tc, ts, flat)
        return cache[key]

    def interval_lengths(self, duration) -> np.ndarray:
        """h_k [s] of every interval for a horizon `duration`: T, or with phases the tuple of
        the phases' durations (T_p / N_p in phase p)."""
        per_phase = np.atleast_1d(np.asarray(duration, dtype=float))
        if per_phase.size != len(self.phase_counts):
            raise ValueError(
                f"expected {len(self.phase_counts)} phase durations, got {per_phase.size}"
            )
        return (per_phase / np.asarray(self.phase_counts, dtype=float))[self.phase_of]

    def horizon(self, data: OcpData):
        """What the grid of `data` is keyed by: T, or the phases' durations."""
        return data.phase_durations if data.phase_durations is not None else data.duration

    def _sampled(
        self, fun, n: int, duration: float, fractions=None
    ) -> tuple[np.ndarray, np.ndarray]:
        """A signal (n rows) at the boundaries (column-major n × N+1) and at the collocation
        samples (the n·d × N block layout of `_build`, column-major), from one evaluation."""
        if n == 0:
            return np.zeros(0), np.zeros(0)
        flat = self._grids(duration, fractions)[3]
        vals = np.asarray(fun(flat), dtype=float).reshape(n, -1)
        nb = self.N + 1
        boundary = vals[:, :nb].T.ravel()
        colloc = vals[:, nb:].T.ravel()  # [k, j] interval-major, then row: (k, j, row) order
        return boundary, colloc

    def inverse_fractions(self, fractions=None) -> np.ndarray:
        """1 / f_k of a variable mesh, as the parameter vector holds them (N on the uniform
        grid)."""
        f = self.interval_fractions(fractions)
        return np.full(self.N, float(self.N)) if f is None else 1.0 / f

    def parameters(self, data: OcpData) -> np.ndarray:
        """The NLP parameter vector for `data`."""
        f = self.interval_fractions(data.interval_fractions)
        Db, Dc = self._sampled(data.disturbance, self.nd, self.horizon(data), f)
        Rb, Rc = self._sampled(data.reference, self.nr, self.horizon(data), f)
        parts = [
            np.asarray(data.x_init, dtype=float).ravel(),
            np.asarray(data.params, dtype=float).ravel(),
            np.asarray(data.weights, dtype=float).ravel(),
            np.array([data.soft_weight, data.duration], dtype=float),
            self.inverse_fractions(data.interval_fractions) if self.variable_mesh else np.zeros(0),
            Db,
            Dc,
            Rb,
            Rc,
            np.array([data.design_weight] if self.nz else [], dtype=float),
        ]
        return np.concatenate(parts)

    def bounds(self, data: OcpData) -> dict[str, np.ndarray]:
        """lbx, ubx, lbg, ubg for `data` (scaled)."""
        s, N = self.structure, self.N
        lbx = np.full(self.n_var, -np.inf)
        ubx = np.full(self.n_var, np.inf)
        us = np.asarray(self.model.input_scale, dtype=float)
        a, b = self._offsets["U"]
        lbx[a:b] = self._per_interval(data.input_lb, us)
        ubx[a:b] = self._per_interval(data.input_ub, us)
        a, b = self._offsets["SL"]
        lbx[a:b] = 0.0
        if s.free_time:
            a, b = self._offsets["T"]
            if data.phase_duration_bounds is not None:
                lo, hi = np.asarray(data.phase_duration_bounds, dtype=float)[self.phase_of].T
            else:
                lo, hi = data.duration_bounds or (1e-3 * data.duration, 1e3 * data.duration)
            lbx[a:b], ubx[a:b] = lo, hi
        gscale = np.asarray(s.path_scale, dtype=float)
        cols = self._point_intervals()
        plb = self._per_point(data.path_lb, cols) / gscale[:, None]  # ng × points
        pub = self._per_point(data.path_ub, cols) / gscale[:, None]
        hard = list(self.hard_rows)
        if self.nz:
            a, b = self._offsets["Z"]
            zs = np.asarray(s.design.scale, dtype=float)
            lbx[a:b] = np.asarray(data.design_lb, dtype=float) / zs
            ubx[a:b] = np.asarray(data.design_ub, dtype=float) / zs
        # the equality blocks are = 0: x(0) − x_init, defects, continuity, hold, periodic,
        # the duration chain
        eq = [b for b in self._constraints if b.equality]
        parts = {b.name: (np.zeros(b.size), np.zeros(b.size)) for b in eq}
        if s.initial is not None:
            i_scale = np.asarray(s.initial_scale, dtype=float)
            parts["initial"] = (
                np.asarray(data.initial_lb, dtype=float) / i_scale,
                np.asarray(data.initial_ub, dtype=float) / i_scale,
            )
        parts["path"] = (plb[hard].ravel(order="F"), pub[hard].ravel(order="F"))
        if self.n_soft:
            rows = list(s.soft_rows)
            free = np.full(self.n_soft * self.n_points, np.inf)
            parts["soft_lower"] = (plb[rows].ravel(order="F"), free)  # Gs + s ≥ lb
            parts["soft_upper"] = (-free, pub[rows].ravel(order="F"))  # Gs − s ≤ ub
        if self.nh:
            zero = np.zeros((self.nh, N))
            parts["hold"] = tuple(
                (
                    zero if v is None else np.broadcast_to(np.asarray(v, dtype=float), zero.shape)
                ).ravel(order="F")
                for v in (data.hold_lb, data.hold_ub)
            )
        if self.nj:
            js = np.asarray(s.junction_scale, dtype=float)[:, None]
            parts["junction"] = tuple(
                (np.asarray(v, dtype=float).reshape(self.nj, -1) / js).ravel(order="F")
                for v in (data.junction_lb, data.junction_ub)
            )
        if self.nT:
            ts = np.asarray(s.terminal_scale, dtype=float)
            parts["terminal"] = (
                np.asarray(data.terminal_lb, dtype=float) / ts,
                np.asarray(data.terminal_ub, dtype=float) / ts,
            )
        lbg = self._in_layout({name: lb for name, (lb, _) in parts.items()}, np.size)
        ubg = self._in_layout({name: ub for name, (_, ub) in parts.items()}, np.size)
        return {
            "lbx": lbx,
            "ubx": ubx,
            "lbg": np.concatenate(lbg),
            "ubg": np.concatenate(ubg),
        }

    def _per_interval(self, values, scale: np.ndarray) -> np.ndarray:
        """Bounds given once (n,) or per interval (n × N), scaled, in the U block's order."""
        v = np.asarray(values, dtype=float)
        v = np.repeat(v[:, None], self.N, axis=1) if v.ndim == 1 else v
        return (v / scale[:, None]).ravel(order="F")

    def _point_intervals(self) -> np.ndarray:
        """The interval each path-point column belongs to (boundary X_k+1 and interior points
        of interval k; a free X_0 counts as interval 0's)."""
        cols = np.tile(np.arange(self.N), 1 + self.n_int)
        return np.concatenate([cols, [0]]) if self.free_initial else cols

    @staticmethod
    def _per_point(values, cols: np.ndarray) -> np.ndarray:
        """Path bounds given once (ng,) or per interval (ng × N), as ng × points."""
        v = np.asarray(values, dtype=float)
        return np.repeat(v[:, None], cols.size, axis=1) if v.ndim == 1 else v[:, cols]

    def pack_guess(self, states_b, states_c, inputs, duration, design=None) -> np.ndarray:
        """A scaled primal vector from physical boundary states (nx × N+1), collocation states
        (nx × N × d), inputs (nu × N) and, with a design space, the design variables z."""
        xs = np.asarray(self.model.state_scale, dtype=float)
        us = np.asarray(self.model.input_scale, dtype=float)
        V = np.zeros(self.n_var)
        a, b = self._offsets["X"]
        V[a:b] = (np.asarray(states_b) / xs[:, None]).ravel(order="F")
        a, b = self._offsets["XC"]
        xc = np.asarray(states_c) / xs[:, None, None]  # nx × N × d
        V[a:b] = (
            xc.transpose(0, 2, 1)
            .reshape(self.nx * self.scheme.degree, self.N, order="F")
            .ravel(order="F")
        )
        a, b = self._offsets["U"]
        V[a:b] = (np.asarray(inputs) / us[:, None]).ravel(order="F")
        if self.structure.free_time:  # T, or the phases' durations: a copy per interval
            a, b = self._offsets["T"]
            per_phase = np.atleast_1d(np.asarray(duration, dtype=float))
            V[a:b] = per_phase[self.phase_of]
        if self.nz:
            if design is None:
                raise ValueError("this transcription has design variables: pass their guess")
            a, b = self._offsets["Z"]
            V[a:b] = np.asarray(design, dtype=float) / np.asarray(self.structure.design.scale)
        return V

    # ------------------------------------------------------- receding horizon
    def shift_sources(
        self, advance: float, duration: float, fractions=None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Where the horizon moved `advance` seconds ahead takes its warm start from, on the
        grid of `duration` and `fractions`: for each node j the old node nearest to t_j +
        advance, for each interval j the old interval holding the midpoint of [t_j, t_j+1] +
        advance (clamped to the horizon). On the uniform grid with advance = T/N this is the
        one-interval shift (j + 1, the last kept); on a grid whose intervals grow, the late
        nodes take their own old values (the sample is short against their interval)."""
        tb = self.times(duration, fractions)[0]
        moved = tb + advance
        nodes = np.abs(moved[:, None] - tb[None, :]).argmin(axis=1)
        mid = 0.5 * (tb[:-1] + tb[1:]) + advance
        intervals = np.clip(np.searchsorted(tb, mid, side="right") - 1, 0, self.N - 1)
        return nodes, intervals

    def set_shift(self, advance: float, duration: float, fractions=None) -> None:
        """Make `shift` move the horizon by `advance` seconds on this grid (`shift_sources`);
        the default, built with the solver, is one interval."""
        if self.free_initial:
            raise ValueError("the receding-horizon shift assumes a fixed initial state")
        self._build_shift(self.shift_sources(advance, duration, fractions))

    def _interval_source(self) -> np.ndarray:
        """The old interval each interval takes its warm start from (one interval ahead by
        default)."""
        if self._sources is not None:
            return self._sources[1]
        return np.minimum(np.arange(self.N) + 1, self.N - 1)

    def _shift(self, block: np.ndarray, rows: int, groups: int, N: int) -> np.ndarray:
        """Columns of `groups` interval-indexed (rows × N) blocks taken from their source
        intervals (`_interval_source`: one interval earlier by default, the last keeping its
        values), stored column-major, groups side by side."""
        if block.size == 0:
            return block
        arr = block.reshape(groups, N, rows)  # column-major: [group, interval, row]
        return arr[:, self._interval_source(), :].ravel()

    def shift_primal(self, V: np.ndarray) -> np.ndarray:
        """A primal (or lam_x) vector moved one sample ahead (one interval by default,
        `set_shift`): the warm start of the next receding-horizon step."""
        N, d = self.N, self.scheme.degree
        out = np.array(V, dtype=float).copy()
        a, b = self._offsets["X"]
        X = out[a:b].reshape(N + 1, self.nx)
        default = np.minimum(np.arange(N + 1) + 1, N)
        nodes = self._sources[0] if self._sources is not None else default
        out[a:b] = X[nodes].ravel()
        for key, rows, groups in (
            ("XC", self.nx * d, 1),
            ("U", self.nu, 1),
            ("SL", self.n_soft, 1 + self.n_int),
        ):
            a, b = self._offsets[key]
            out[a:b] = self._shift(out[a:b], rows, groups, N)
        return out

    def shift_dual(self, lam_g: np.ndarray) -> np.ndarray:
        """Constraint multipliers (block layout) moved one interval ahead: the interval columns
        of each interval-indexed block (`ConstraintBlock.shifts`) one interval earlier, the
        last kept; the other blocks and columns (initial, terminal, chain, X_0's) as they are."""
        out = np.array(lam_g, dtype=float).copy()
        for block in self._constraints:
            if block.shifts:
                start = self.block_slice(block.name).start
                cols = slice(start, start + block.rows * block.groups * block.intervals)
                out[cols] = self._shift(out[cols], block.rows, block.groups, block.intervals)
        return out

    # ----------------------------------------------------------------- solve
    def solver_bounds(self, data: OcpData) -> SolverBounds:
        """`bounds(data)` converted once into the solver's order, for repeated solves."""
        b = self.bounds(data)
        if self.stagewise:
            b = {
                "lbx": b["lbx"][self._vperm],
                "ubx": b["ubx"][self._vperm],
                "lbg": b["lbg"][self._gperm],
                "ubg": b["ubg"][self._gperm],
            }
        return SolverBounds(*(ca.DM(b[k]) for k in ("lbx", "ubx", "lbg", "ubg")))

    def path_bounds_updater(
        self, data: OcpData
    ) -> Callable[[np.ndarray, np.ndarray], SolverBounds]:
        """A function (path_lb, path_ub) -> `SolverBounds` that re-bounds only the path rows
        (hard and soft) of `data`'s bounds, everything else kept: the same numbers as
        `solver_bounds` with those path bounds, without rebuilding the rest (the NMPC
        tightens its limits at every sample)."""
        b = self.bounds(data)
        lbx, ubx = (ca.DM(b[k][self._vperm] if self.stagewise else b[k]) for k in ("lbx", "ubx"))
        lbg, ubg = b["lbg"].copy(), b["ubg"].copy()
        s = self.structure
        gscale = np.asarray(s.path_scale, dtype=float)
        hard, soft = list(self.hard_rows), list(s.soft_rows)
        blocks = {
            name: self.block_slice(name)
            for name in ("path", "soft_lower", "soft_upper")
            if name in self._g_slices
        }

        # the map (path_lb, path_ub) -> (lbg, ubg) as one CasADi Function: the rows it does
        # not touch are constants of it, and its outputs are DMs in the solver's order (building
        # two DMs of the whole g from NumPy at every sample took ~0.1 ms, measured)
        ng = len(gscale)
        path_lb_sym, path_ub_sym = ca.SX.sym("path_lb", ng), ca.SX.sym("path_ub", ng)
        plb, pub = path_lb_sym / ca.DM(gscale), path_ub_sym / ca.DM(gscale)
        glb, gub = ca.SX(ca.DM(lbg)), ca.SX(ca.DM(ubg))

        def tiled(rows, idx):
            return ca.repmat(rows[idx], self.n_points, 1)

        if "path" in blocks:
            glb[range(blocks["path"].start, blocks["path"].stop)] = tiled(plb, hard)
            gub[range(blocks["path"].start, blocks["path"].stop)] = tiled(pub, hard)
        if "soft_lower" in blocks:
            sl, su = blocks["soft_lower"], blocks["soft_upper"]
            glb[range(sl.start, sl.stop)] = tiled(plb, soft)
            gub[range(su.start, su.stop)] = tiled(pub, soft)
        if self.stagewise:
            order = [int(i) for i in self._gperm]
            glb, gub = glb[order], gub[order]
        rebound = ca.Function("rebound", [path_lb_sym, path_ub_sym], [glb, gub])

        def update(path_lb: np.ndarray, path_ub: np.ndarray) -> SolverBounds:
            return SolverBounds(lbx, ubx, *rebound(path_lb, path_ub))

        return update

    def shift(self, start: WarmStart) -> WarmStart:
        """`start` moved one interval ahead (primal and, when present, dual), in DMs."""
        lam_x = start.lam_x0 if start.lam_x0 is not None else ca.DM.zeros(self.n_var)
        lam_g = start.lam_g0 if start.lam_g0 is not None else ca.DM.zeros(self._n_g)
        x0, lx, lg = self._shift_fn(start.x0, lam_x, lam_g)
        has_duals = start.lam_x0 is not None
        return WarmStart(x0, lx if has_duals else None, lg if start.lam_g0 is not None else None)

    def active_set_start(
        self, start: WarmStart, sol: CollocationSolution, bounds: SolverBounds, tol: float = 1e-6
    ) -> WarmStart:
        """`start` with the multipliers of inequalities that `sol` does not hold at a bound
        (farther than `tol`, scaled) set to zero: an interior-point solution's duals made an
        active-set QP's start (equality rows keep theirs)."""
        x, g = np.array(sol._raw["x"]).ravel(), np.array(sol._raw["g"]).ravel()
        lbx, ubx = np.array(bounds.lbx).ravel(), np.array(bounds.ubx).ravel()
        lbg, ubg = np.array(bounds.lbg).ravel(), np.array(bounds.ubg).ravel()
        lam_x = np.array(start.lam_x0).ravel() if start.lam_x0 is not None else np.zeros(x.size)
        lam_g = np.array(start.lam_g0).ravel() if start.lam_g0 is not None else np.zeros(g.size)
        active_x = (x - lbx < tol) | (ubx - x < tol)
        active_g = (g - lbg < tol) | (ubg - g < tol)
        lam_x[~active_x] = 0.0
        lam_g[~active_g] = 0.0
        return WarmStart(start.x0, ca.DM(lam_x), ca.DM(lam_g))

    def to_blocks(self, vec: np.ndarray, constraints: bool = False) -> np.ndarray:
        """A vector in the solver's order back in the block layout (identity unless the
        stage-wise layout is used)."""
        if not self.stagewise:
            return vec
        return vec[np.argsort(self._gperm)] if constraints else vec[self._vinv]

    def _start(self, guess, lam_x, lam_g) -> dict:
        """Solver arguments of a start: a `WarmStart` as it is, or block-layout arrays."""
        if isinstance(guess, WarmStart):
            args = {"x0": guess.x0}
            if guess.lam_x0 is not None:
                args["lam_x0"] = guess.lam_x0
            if guess.lam_g0 is not None:
                args["lam_g0"] = guess.lam_g0
            return args
        args = {"x0": np.asarray(guess, dtype=float)}
        if lam_x is not None:
            args["lam_x0"] = np.asarray(lam_x, dtype=float)
        if lam_g is not None:
            args["lam_g0"] = np.asarray(lam_g, dtype=float)
        if self.stagewise:
            for key in ("x0", "lam_x0"):
                if key in args:
                    args[key] = args[key][self._vperm]
            if "lam_g0" in args:
                args["lam_g0"] = args["lam_g0"][self._gperm]
        return args

    def solve(
        self,
        data: OcpData,
        guess: np.ndarray | WarmStart,
        lam_x: np.ndarray | None = None,
        lam_g: np.ndarray | None = None,
        bounds: SolverBounds | None = None,
    ) -> CollocationSolution:
        """Solve for `data` from `guess`: a block-layout primal vector (and optional
        multipliers), or a `WarmStart` from a previous solution. `bounds` may be passed in
        precomputed (`self.solver_bounds(data)`) when they do not change."""
        p = self.parameters(data)
        b = bounds or self.solver_bounds(data)
        args = self._start(guess, lam_x, lam_g)
        args.update(p=p, lbx=b.lbx, ubx=b.ubx, lbg=b.lbg, ubg=b.ubg)
        t0 = time.perf_counter()
        res = self.solver(**args)
        wall = time.perf_counter() - t0
        try:
            stats = self.solver.stats()
        except RuntimeError:  # seen with sqpmethod after a failed QP: report, do not crash
            stats = {"success": False, "return_status": "stats_unavailable", "iter_count": -1}
        return CollocationSolution(
            success=bool(stats.get("success", False)),
            status=str(stats.get("return_status", "unknown")),
            iterations=int(stats.get("iter_count", -1)),
            wall_time=wall,
            objective=float(res["f"]),
            _dc=self,
            _raw=res,
            _params=p,
        )

    def model_parameters(
        self, primal: np.ndarray, params: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The design variables z (physical units, empty without a design space) and the
        model's parameter vector of a block-layout primal vector."""
        w = primal[self._vperm] if self.stagewise else primal
        z, p_model = self._model_parameters(w, params)
        return np.array(z).ravel(), np.array(p_model).ravel()

    def unpack(self, primal: np.ndarray, params: np.ndarray) -> dict:
        """Physical trajectories of a block-layout primal vector (NumPy slicing, no solver
        Function): times, states, inputs, collocation times and states, duration, max slack."""
        N, d, nx, nu = self.N, self.scheme.degree, self.nx, self.nu
        xs = np.asarray(self.model.state_scale, dtype=float)
        us = np.asarray(self.model.input_scale, dtype=float)
        states = self._slice(primal, "X").reshape(N + 1, nx).T * xs[:, None]
        inputs = self._slice(primal, "U").reshape(N, nu).T * us[:, None]
        xc = self._slice(primal, "XC").reshape(N, d, nx).transpose(2, 0, 1) * xs[:, None, None]
        if self.structure.free_time:
            TT = self._slice(primal, "T")
            firsts = [0, *self.phase_ends[:-1]]
            horizon = float(TT[0]) if len(firsts) == 1 else tuple(float(TT[k]) for k in firsts)
        else:
            horizon = float(self._slice(params, "T", self._poffsets)[0])
        per = self._slice(params, "F", self._poffsets) if self.variable_mesh else None
        tb, tc = self.times(horizon, None if per is None or np.all(per == N) else 1.0 / per)
        T = float(tb[-1])
        sl = self._slice(primal, "SL")
        return {
            "times": tb,
            "states": states,
            "inputs": inputs,
            "colloc_times": tc,
            "colloc_states": xc,
            "duration": T,
            "max_slack": float(np.max(sl)) if sl.size else 0.0,
        }
