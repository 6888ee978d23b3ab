"""Benchmark: the library's NMPC against do-mpc and rockit + fatrop, in one closed loop, one run.

The question this answers: what does a step of the library's NMPC cost against what the same
OCP costs in the two open-source NMPC stacks a user would otherwise reach for — measured on
this machine in this run, so that the ratio is printed, not quoted.

Every controller runs the same closed loop (`nmpc_step.py`'s: a case of
problems/nmpc_vs_paper.yaml, its CVODES plant, limits and sensors, dt = 5 ms, N = 20):

    library        the library default, built exactly as `nmpc_step.py` builds its option
                   "default" (SQP real-time iteration, qrqp, Radau degree 2, JIT, governor,
                   tightening, moment bound from the scenario): the baseline of the ratios
    library_ipopt  the library's IPOPT path (`nmpc_step.py`'s ipopt_d2, same transcription,
                   IPOPT to convergence): the same solver as do-mpc, for reference
    do-mpc         do-mpc's MPC: its orthogonal collocation (Radau, degree 2, one finite
                   element per interval), N = 20, t_step = 5 ms, IPOPT
    rockit-fatrop  rockit's MultipleShooting (N = 20, one explicit RK4 step per interval),
                   solved by fatrop through CasADi's structure detection

What the peers share with the library (`PeerProblem`):

* the model: the symbolic right-hand side of `models.joint.joint_model()` (its CasADi
  Function `ode`), wrapped in each peer's model in the library's scaled variables
  (x / state_scale, u / input_scale), the disturbance input held at the estimated moment over
  the horizon, as the library holds it;
* the cost: the `stage_cost` Function of the very structure the NMPC builds
  (`ocp.problems.joint_structure`, objective `equilibrium`, θ̇² and co-contraction terms) with
  the NMPC's default weights, the co-contraction target set each sample by the library's rule;
* the limits: the same path rows (gas volumes / v0, strokes, cable tensions, with the cables'
  floor raised by the reserve the moment bound asks for, the library's rule), soft with the
  same exact (L1) penalty per second of violation in the same row units; flows hard, ±q_max;
* the state: the same estimate the library makes — the encoder and the gauges through
  `observer.estimate_state`, the oil-volume observer and the momentum observer of the moment,
  with the NMPC's default gains — so that all the controllers see the same information;
* the first plan: solved before the loop by `reset()` (untimed, like the library's).

What differs (printed with the table):

* do-mpc evaluates the stage cost at each interval's start (rectangle rule, times dt); the
  library integrates it by Radau quadrature; rockit integrates it with its RK4 step;
* the soft rows: the library's at the interval ends X_1..X_N, the peers' at the interval
  starts X_0..X_{N-1} (do-mpc's default, and the rows a stage-wise solver such as fatrop can
  take with the slacks as controls); X_0 is the measurement, so its slack is a constant;
* rockit's discretisation is one RK4 step per interval, not Radau collocation: rockit's
  `DirectCollocation` is refused by fatrop's structure detection, and `MultipleShooting` with
  CasADi's Radau collocation integrator too (both measured; see `ROCKIT_NOTE`);
* warm starts: do-mpc re-uses its last solution and multipliers unshifted (its behaviour);
  rockit's plan is shifted one interval, primal only (its `to_function` takes no multipliers);
  the library shifts primal and dual solutions;
* the library's reference governor and its tightening by the measured prediction error are
  not in the peers: they track the scenario's references as given (on the paper scenario the
  governor leaves them unchanged, clip 0 over its 10 s; on the stress scenario it lowers
  K_ref by up to 7.4 N m/rad, and the peers aim beyond the reachable stiffness);
* a step whose solver does not report success is counted as failed; a peer then applies the
  returned iterate if it is finite (do-mpc's behaviour), else its last plan's next input.

Usage (from the repository root)::

    python benchmarks/peers.py                          # paper scenario, 10 s
    python benchmarks/peers.py --duration 1             # smoke run
    python benchmarks/peers.py --scenario stress --duration 8 --json /tmp/peers.json
    python benchmarks/peers.py --controllers library do-mpc

A peer whose package is missing (`pip install bmvsa-ocp[peers]`, or do-mpc / rockit-meco
alone) is skipped with "not installed"; the others still run.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
import time
import warnings
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from bmvsa_ocp.control.base import ControlOutput, Measurement
from bmvsa_ocp.control.governor import STEP_PEAK
from bmvsa_ocp.control.nmpc import SOFT_STATE_ROWS, NmpcSettings
from bmvsa_ocp.control.observer import MomentObserver, OilVolumeObserver, estimate_state
from bmvsa_ocp.models.joint import OIL, joint_model
from bmvsa_ocp.ocp.problems import joint_structure, path_bounds
from common import environment, finish
from nmpc_step import (
    HORIZON,
    NMPC_SAMPLE_TIME,
    PROBLEM,
    ROOT,
    Scenario,
    build_controller,
    timed_run,
    warm_up,
)

DURATION = 10.0
SCENARIOS = ("paper", "stress")
BASELINE = "library"
#: controller → (what it is, how its OCP is transcribed and solved)
CONTROLLERS = {
    "library": (
        "library default (nmpc_step.py `default`)",
        "direct collocation, Radau d = 2, Gauss-Newton RTI (1 Riccati-IP QP/sample), compiled",
    ),
    "library_ipopt": (
        "library, IPOPT path (nmpc_step.py `ipopt_d2`)",
        "direct collocation, Radau d = 2, IPOPT to convergence",
    ),
    "do-mpc": (
        "do-mpc MPC",
        "do-mpc orthogonal collocation, Radau d = 2, IPOPT",
    ),
    "rockit-fatrop": (
        "rockit Ocp",
        "rockit MultipleShooting, 1 RK4 step/interval, fatrop",
    ),
}
#: the library's controllers by `nmpc_step.py` option
LIBRARY_OPTIONS = {"library": "default", "library_ipopt": "ipopt_d2"}
#: the packages a peer needs, and how to get them
PEER_PACKAGES = {"do-mpc": ("do_mpc", "do-mpc"), "rockit-fatrop": ("rockit", "rockit-meco")}
ROCKIT_NOTE = (
    "rockit's DirectCollocation (Radau d = 2) is refused by fatrop's structure detection "
    '("specified structure of A does not correspond to what the interface can handle"), and '
    "so is MultipleShooting with CasADi's Radau collocation integrator (\"gap-closing "
    "constraints must be like this: x_{k+1}-F(xk,uk)\"): MultipleShooting with rockit's RK4 "
    "is used"
)
#: IPOPT as the library's IPOPT path sets it (`ocp.collocation` defaults, `control.nmpc` step
#: options): the same solver settings for do-mpc
IPOPT_OPTIONS = {
    "print_level": 0,
    "sb": "yes",
    "linear_solver": "mumps",
    "mu_strategy": "adaptive",
    "max_iter": 50,
    "tol": 1e-6,
    "acceptable_tol": 1e-4,
    "warm_start_init_point": "yes",
    "mu_init": 1e-3,
}
#: fatrop as the library's fatrop path sets it (`control.nmpc._solver_setup`)
FATROP_OPTIONS = {"print_level": 0, "max_iter": 50, "tol": 1e-6}
#: solves of at most `max_iter` iterations, each warm-started from the last, that `reset()`
#: allows the first plan (the library's first solve may take 200 IPOPT iterations)
RESET_SOLVES = 4

console = Console()
if not console.is_terminal:
    console = Console(width=180)


# ------------------------------------------------------------------------- shared problem
@dataclass
class Sample:
    """What one sample gives every peer's OCP: the estimated state (scaled), the moment
    estimate, the references at the horizon's nodes, the path rows' lower bounds (row units)
    and the cost weights (the co-contraction target last)."""

    z0: np.ndarray
    tau_hat: float
    references: np.ndarray  # 2 × (N + 1): θ_ref, K_joint_ref at t + k dt
    path_lb: np.ndarray
    weights: np.ndarray


class PeerProblem:
    """The library NMPC's OCP in the pieces a peer needs: the model's right-hand side, the
    stage cost and the path rows as CasADi expressions in scaled variables, and their bounds.

    Built from the same `joint_structure` call as `NmpcController` (objective `equilibrium`,
    θ̇² and co-contraction terms, the soft rows `SOFT_STATE_ROWS`), so that cost and rows are
    the library's own Functions, not a re-derivation."""

    def __init__(self, scenario: Scenario, settings: NmpcSettings) -> None:
        self.settings = settings
        self.model = model = joint_model()
        self.structure = joint_structure(
            model,
            free_time=False,
            terminal=False,
            stiffness_row=False,
            soft=SOFT_STATE_ROWS,
            objective=settings.objective,
            rate_cost=True,
            co_contraction_cost=True,
        )
        self.params = scenario.params
        self.p = ca.DM(self.params.vector())
        self.limits = scenario.sim.limits.resolved(self.params)
        self.xs = np.asarray(model.state_scale, dtype=float)
        self.us = np.asarray(model.input_scale, dtype=float)
        self.nx, self.nu = model.nx, model.nu
        self.N, self.dt = settings.horizon, settings.sample_time
        rows = self.structure.path_names
        self.ng, self.nw = len(rows), len(self.structure.weight_names)
        self.row_scale = np.asarray(self.structure.path_scale, dtype=float)
        lb, ub = path_bounds(self.limits, self.params.hpa_volume, rows)
        self.base_lb = lb  # row units (gas volumes / v0, m, N), unscaled by row_scale
        self.ub_scaled = ub / self.row_scale
        self.upper_rows = [i for i in range(self.ng) if np.isfinite(ub[i])]
        self.tension_rows = [rows.index("T1"), rows.index("T2")]
        self.v_max = self.limits.flow_max / self.us  # flows ±q_max, scaled
        self.soft_weight = settings.soft_weight

    def ode(self, z, v, tau):
        """dz/dt of the scaled state z = x / state_scale under scaled flows v = u / input_scale."""
        return self.model.ode(self.xs * z, self.us * v, tau, self.p) / self.xs

    def stage_cost(self, z, v, tau, ref, w):
        """The library NMPC's stage cost (per second) at scaled state and input."""
        return self.structure.stage_cost(self.xs * z, self.us * v, tau, ref, self.p, w)

    def rows(self, z, v, tau, ref):
        """The path rows (gas volumes / v0, strokes, tensions) divided by their row scales:
        the units in which the library's slacks are penalised."""
        return self.structure.path(self.xs * z, self.us * v, tau, ref, self.p) / self.row_scale


# ----------------------------------------------------------------------- peer controllers
class PeerController:
    """A peer's NMPC behind the library's controller interface (`control.base.Controller`):
    `reset`, `step`, `name`, `sample_time`, `signal_names`, so that `sim.closed_loop.simulate`
    runs it in the same plant loop. This base class does what is the same for every peer —
    the state and moment estimates, the references and the per-sample bounds and weights —
    and a subclass builds and solves its OCP (`_build`, `_solve`)."""

    signal_names = ("tau_ext_estimate", "nmpc_iterations", "nmpc_fallback")

    def __init__(self, scenario: Scenario, name: str, settings: NmpcSettings) -> None:
        self.name = name
        self.sample_time = settings.sample_time
        self.problem = PeerProblem(scenario, settings)
        self.reference = scenario.joint_reference()
        self.moment_bound = abs(float(settings.moment_bound or 0.0))
        params = self.problem.params
        self.observer = MomentObserver(params, self.sample_time, settings.observer_gain)
        self.oil_observer = OilVolumeObserver(self.sample_time, settings.oil_observer_gain)
        self._last_flows = np.zeros(self.problem.nu)
        self._reset_measurement: Measurement | None = None
        self._plan: np.ndarray | None = None  # the last plan's flows, nu × N (unscaled)
        self._plan_age = 0
        self._build()

    # -- what a subclass provides
    def _build(self) -> None:
        raise NotImplementedError

    def _solve(self, sample: Sample) -> tuple[np.ndarray | None, int, bool]:
        """(plan's flows nu × N unscaled or None, iterations, solver reported success)."""
        raise NotImplementedError

    # -- the shared loop
    def _prepare(self, m: Measurement) -> Sample:
        """The sample's data, as `NmpcController._prepare` and `_tighten` make it (without
        the governor and the prediction-error tightening): the state from the encoder and
        the gauges, oil filtered by the commanded flows, the moment estimate held over the
        horizon, the cables' floor raised by the reserve a moment within ±moment_bound could
        take away, and the co-contraction target that keeps them above it."""
        pb = self.problem
        tau_hat = self.observer.update(m)
        x = estimate_state(pb.params, m)
        x[OIL] = self.oil_observer.update(x[OIL], self._last_flows)
        nodes = m.t + pb.dt * np.arange(pb.N + 1)
        refs = np.vstack([self.reference.theta(nodes), self.reference.stiffness(nodes)])
        r = pb.params.pulley_radius
        both = np.array([tau_hat, -tau_hat])
        reserve = STEP_PEAK * np.maximum(self.moment_bound - both, 0.0) / (2 * r)
        lb = pb.base_lb.copy()
        lb[pb.tension_rows] += reserve
        floor = lb[pb.tension_rows] - pb.params.cable_pretension
        need = np.maximum(floor + both / (2 * r), 0.0).max()
        target = need + STEP_PEAK * self.moment_bound / (2 * r)
        weights = np.array([*pb.settings.cost_weights, target])
        return Sample(x / pb.xs, float(tau_hat), refs, lb / pb.row_scale, weights)

    def reset(self, measurement: Measurement) -> None:
        """Before the loop (untimed): the observers from scratch and the first plan, solved
        by up to `RESET_SOLVES` warm-started solves until one succeeds."""
        self.observer.reset()
        self.oil_observer.reset()
        self._last_flows = np.zeros(self.problem.nu)
        self._plan, self._plan_age = None, 0
        self._reset_measurement = measurement
        self._sample = self._prepare(measurement)
        self._cold_start(self._sample)
        for _ in range(RESET_SOLVES):
            plan, _, ok = self._solve(self._sample)
            if plan is not None and np.all(np.isfinite(plan)):
                self._plan = plan
            if ok:
                break

    def _cold_start(self, sample: Sample) -> None:
        """The first guess: the estimated state over the horizon, flows and slacks zero."""

    def step(self, m: Measurement) -> ControlOutput:
        """One sample: estimate, solve (warm-started), apply the plan's first flows."""
        if m is not self._reset_measurement:  # the first step re-uses reset()'s estimate
            self._sample = self._prepare(m)
        self._reset_measurement = None
        plan, iterations, ok = self._solve(self._sample)
        finite = plan is not None and bool(np.all(np.isfinite(plan)))
        if finite:
            self._plan, self._plan_age = plan, 0
            q = plan[:, 0]
        elif self._plan is not None and self._plan_age + 1 < self.problem.N:
            self._plan_age += 1
            q = self._plan[:, self._plan_age]
        else:
            q = np.zeros(self.problem.nu)
        q = np.clip(q, -self.problem.limits.flow_max, self.problem.limits.flow_max)
        self._last_flows = q
        signals = {
            "tau_ext_estimate": self._sample.tau_hat,
            "nmpc_iterations": float(iterations),
            "nmpc_fallback": float(not ok),
        }
        return ControlOutput(q, signals, failed=not ok)


class DoMpcController(PeerController):
    """do-mpc's MPC on the shared problem: do-mpc's continuous model with the joint's
    right-hand side, its orthogonal collocation (Radau, degree 2, one finite element per
    interval), the stage cost as `lterm` (× dt: do-mpc sums it at the interval starts), the
    rows as do-mpc soft constraints (`set_nl_cons(..., soft_constraint=True)`, one slack per
    row and interval, penalty soft_weight × dt), flows as input bounds, and IPOPT with the
    library's IPOPT settings. Per-sample data go in as time-varying parameters."""

    def _build(self) -> None:
        with warnings.catch_warnings():  # do-mpc warns at import that PyTorch is absent
            warnings.simplefilter("ignore")
            do_mpc = importlib.import_module("do_mpc")
        pb = self.problem
        model = do_mpc.model.Model("continuous", "SX")
        z = model.set_variable("_x", "z", shape=(pb.nx, 1))
        v = model.set_variable("_u", "v", shape=(pb.nu, 1))
        model.set_variable("_tvp", "ref", shape=(2, 1))
        tau = model.set_variable("_tvp", "tau", shape=(1, 1))
        model.set_variable("_tvp", "w", shape=(pb.nw, 1))
        model.set_variable("_tvp", "path_lb", shape=(pb.ng, 1))
        model.set_rhs("z", pb.ode(z, v, tau))
        model.setup()
        z, v = model.x["z"], model.u["v"]
        ref, tau, w, lb = (model.tvp[k] for k in ("ref", "tau", "w", "path_lb"))
        mpc = do_mpc.controller.MPC(model)
        s = mpc.settings
        s.n_horizon, s.t_step, s.n_robust = pb.N, pb.dt, 0
        s.state_discretization, s.collocation_type = "collocation", "radau"
        s.collocation_deg, s.collocation_ni = pb.settings.degree, 1
        s.store_full_solution, s.store_lagr_multiplier = False, False
        s.store_solver_stats = []
        s.nlpsol_opts = {"print_time": False, **{f"ipopt.{k}": o for k, o in IPOPT_OPTIONS.items()}}
        mpc.set_objective(lterm=pb.dt * pb.stage_cost(z, v, tau, ref, w), mterm=ca.DM(0))
        mpc.set_rterm(v=0.0)
        mpc.bounds["lower", "_u", "v"] = -pb.v_max
        mpc.bounds["upper", "_u", "v"] = pb.v_max
        G = pb.rows(z, v, tau, ref)
        penalty = pb.soft_weight * pb.dt
        up = pb.upper_rows
        mpc.set_nl_cons(
            "rows_lower", lb - G, ub=0.0, soft_constraint=True, penalty_term_cons=penalty
        )
        mpc.set_nl_cons(
            "rows_upper",
            G[up] - ca.DM(pb.ub_scaled[up]),
            ub=0.0,
            soft_constraint=True,
            penalty_term_cons=penalty,
        )
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t: self._tvp)
        with warnings.catch_warnings():  # do-mpc's own checks call numpy on casadi values
            warnings.simplefilter("ignore", FutureWarning)
            mpc.setup()
        self._mpc = mpc
        # flat indices into do-mpc's structures, found once: filling the time-varying
        # parameters entry by entry costs ~3 ms a sample in Python, writing the vector ~0.05
        N = pb.N
        self._tvp_index = {
            k: np.array([self._tvp.f["_tvp", j, k] for j in range(N + 1)])
            for k in ("ref", "tau", "w", "path_lb")
        }
        self._u_index = np.array([mpc.opt_x_num.f["_u", j, 0] for j in range(N)]).T  # nu × N

    def _cold_start(self, sample: Sample) -> None:
        self._fill(sample)
        self._mpc.x0 = sample.z0
        self._mpc.u0 = np.zeros(self.problem.nu)
        self._mpc.set_initial_guess()

    def _fill(self, sample: Sample) -> None:
        """The sample's data into the time-varying parameters (the same at every node but
        the references)."""
        idx = self._tvp_index
        values = np.empty(self._tvp.master.shape[0])
        values[idx["ref"]] = sample.references.T
        values[idx["tau"]] = sample.tau_hat
        values[idx["w"]] = sample.weights
        values[idx["path_lb"]] = sample.path_lb
        self._tvp.master = ca.DM(values)

    def _solve(self, sample: Sample) -> tuple[np.ndarray | None, int, bool]:
        self._fill(sample)
        mpc = self._mpc
        try:
            mpc.make_step(sample.z0)
        except RuntimeError:  # IPOPT raised: a failed step
            return None, -1, False
        stats = mpc.solver_stats
        plan = self.problem.us[:, None] * mpc.opt_x_num.master.full().ravel()[self._u_index]
        return plan, int(stats.get("iter_count", -1)), bool(stats.get("success", False))


class RockitFatropController(PeerController):
    """rockit's `Ocp` on the shared problem, solved by fatrop: scaled state and flows, the
    slacks of the soft rows as further controls, `MultipleShooting` with one RK4 step per
    interval (`ROCKIT_NOTE`: why not collocation), the stage cost as `ocp.integral` (rockit's
    quadrature along the RK4 step), the slacks' penalty as `ocp.sum` over the control grid,
    and the whole solve as one CasADi Function (`ocp.to_function`, rockit's advice for
    repeated solves). Warm start: the last plan shifted by one interval (primal only)."""

    def _build(self) -> None:
        rockit = importlib.import_module("rockit")
        pb = self.problem
        ocp = rockit.Ocp(T=pb.N * pb.dt)
        z = ocp.state(pb.nx)
        v = ocp.control(pb.nu)
        sl = ocp.control(pb.ng)
        z0 = ocp.parameter(pb.nx)
        ref = ocp.parameter(2, grid="control")
        tau = ocp.parameter(1)
        w = ocp.parameter(pb.nw)
        lb = ocp.parameter(pb.ng)
        ocp.set_der(z, pb.ode(z, v, tau))
        ocp.add_objective(ocp.integral(pb.stage_cost(z, v, tau, ref, w)))
        ocp.add_objective(ocp.sum(pb.soft_weight * pb.dt * ca.sum1(sl)))
        ocp.subject_to(ocp.at_t0(z) == z0)
        ocp.subject_to(-pb.v_max <= (v <= pb.v_max), include_last=False)
        ocp.subject_to(sl >= 0, include_last=False)
        G = pb.rows(z, v, tau, ref)
        up = pb.upper_rows
        ocp.subject_to(G + sl >= lb, include_last=False)
        ocp.subject_to(G[up] - sl[up] <= pb.ub_scaled[up], include_last=False)
        ocp.method(rockit.MultipleShooting(N=pb.N, M=1, intg="rk"))
        ocp.solver(
            "fatrop",
            {
                "expand": True,
                "structure_detection": "auto",
                "print_time": False,
                "fatrop": dict(FATROP_OPTIONS),
            },
        )
        # values for the transcription; every one of them is an input of the Function
        ocp.set_value(z0, np.zeros(pb.nx))
        ocp.set_value(ref, np.zeros((2, pb.N)))
        ocp.set_value(tau, 0.0)
        ocp.set_value(w, np.zeros(pb.nw))
        ocp.set_value(lb, np.zeros(pb.ng))
        # the plan's samples are the initial guess going in and the solution coming out
        plan = [
            ocp.sample(e, grid=g)[1] for e, g in ((z, "control"), (v, "control-"), (sl, "control-"))
        ]
        data = [ocp.value(z0), ocp.sample(ref, grid="control-")[1], ocp.value(tau), ocp.value(w)]
        self._fn = ocp.to_function(
            "rockit_fatrop",
            [*data, ocp.value(lb), *plan],
            plan,
            ["z0", "ref", "tau", "w", "lb", "Z_guess", "V_guess", "S_guess"],
            ["Z", "V", "S"],
        )
        self._guess: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _cold_start(self, sample: Sample) -> None:
        pb = self.problem
        self._guess = (
            np.repeat(sample.z0[:, None], pb.N + 1, axis=1),
            np.zeros((pb.nu, pb.N)),
            np.zeros((pb.ng, pb.N)),
        )

    def _solve(self, sample: Sample) -> tuple[np.ndarray | None, int, bool]:
        Z, V, S = self._guess
        try:
            out = self._fn(
                z0=sample.z0,
                ref=sample.references[:, :-1],
                tau=sample.tau_hat,
                w=sample.weights,
                lb=sample.path_lb,
                Z_guess=Z,
                V_guess=V,
                S_guess=S,
            )
        except RuntimeError:  # fatrop raised: a failed step
            return None, -1, False
        stats = self._fn.stats()
        Z, V, S = (np.array(out[k]) for k in ("Z", "V", "S"))
        if np.all(np.isfinite(Z)) and np.all(np.isfinite(V)):
            shift = lambda a: np.hstack([a[:, 1:], a[:, -1:]])  # noqa: E731
            self._guess = (shift(Z), shift(V), shift(np.maximum(S, 0.0)))
        plan = self.problem.us[:, None] * V
        return plan, int(stats.get("iter_count", -1)), bool(stats.get("success", False))


PEER_CLASSES = {"do-mpc": DoMpcController, "rockit-fatrop": RockitFatropController}


# ------------------------------------------------------------------------------------- runs
def missing(name: str) -> str | None:
    """Why controller `name` cannot run here, or None."""
    if name not in PEER_PACKAGES:
        return None
    module, package = PEER_PACKAGES[name]
    if importlib.util.find_spec(module) is None:
        return f"not installed (pip install {package}, or bmvsa-ocp[peers])"
    if name == "rockit-fatrop" and not ca.has_nlpsol("fatrop"):
        return "not installed (this CasADi has no fatrop plugin)"
    return None


def peer_settings(scenario: Scenario) -> NmpcSettings:
    """The library default's settings at this benchmark's dt and N, with the scenario's
    moment bound (what `nmpc_step.build_controller` gives option "default")."""
    return NmpcSettings(
        sample_time=NMPC_SAMPLE_TIME,
        horizon=HORIZON,
        disturbance="estimate",
        moment_bound=scenario.sim.moment_bound(),
    )


def build(name: str, scenario: Scenario):
    """The controller `name`, solvers built."""
    if name in LIBRARY_OPTIONS:
        return build_controller(LIBRARY_OPTIONS[name], scenario)
    return PEER_CLASSES[name](scenario, name, peer_settings(scenario))


def run(name: str, scenario: Scenario, duration: float) -> dict[str, Any]:
    """Build `name` (timed), run the closed loop, reduce the log to figures."""
    figures = timed_run(lambda: build(name, scenario), scenario, duration, name)
    what, how = CONTROLLERS[name]
    return {"controller": name, "what": what, "formulation": how, **figures}


def add_ratios(runs: list[dict[str, Any]]) -> None:
    """Each median step time over the library default's, both measured in this run."""
    base = next((r for r in runs if r["controller"] == BASELINE), None)
    for r in runs:
        ok = base is not None and base["step_time"]["median"] > 0
        r["median_ratio_to_library"] = (
            r["step_time"]["median"] / base["step_time"]["median"] if ok else None
        )


# ---------------------------------------------------------------------------------- printing
def _f(value: float | None, fmt: str) -> str:
    return "—" if value is None else format(value, fmt)


def _ms(seconds: float) -> str:
    return f"{1e3 * seconds:.2f}"


def print_table(runs: list[dict[str, Any]], skipped: dict[str, str], args) -> None:
    title = (
        f"Closed loop, {args.scenario} scenario, {args.duration:g} s, dt = "
        f"{1e3 * NMPC_SAMPLE_TIME:g} ms, N = {HORIZON}: step wall time (ms) and quality"
    )
    table = Table(title=title)
    cols = ("controller", "median", "p90", "p99", "max", f"÷ {BASELINE}", "iters/step")
    cols += ("failed", "θ RMS (rad)", "K RMS (N m/rad)", "limits left (s)")
    for col in cols:
        table.add_column(
            col, justify="left" if col in ("controller", "limits left (s)") else "right"
        )
    for r in runs:
        s = r["step_time"]
        left = {k: v for k, v in r["time_outside_by_limit"].items() if v > 0}
        stopped = r["stopped"]
        left_text = ", ".join(f"{k} {v:.3f}" for k, v in left.items()) or "none"
        if stopped:
            left_text += f"; cable {stopped['cable']} slack at {stopped['time']:.3f} s (stopped)"
        table.add_row(
            r["controller"],
            _ms(s["median"]),
            _ms(s["p90"]),
            _ms(s["p99"]),
            _ms(s["max"]),
            _f(r["median_ratio_to_library"], ".3g"),
            _f(r["mean_iterations"], ".2f"),
            f"{r['fallbacks']}/{r['steps']}",
            _f(r["theta_rms"], ".3g"),
            _f(r["K_joint_rms"], ".3g"),
            left_text,
        )
    for name, why in skipped.items():
        table.add_row(name, *(["—"] * (len(cols) - 2)), escape(why))
    console.print(table)
    forms = Table(title="What each controller solves")
    for col in ("controller", "formulation", "build (s)", "reset (s)"):
        forms.add_column(col, justify="left" if col != "build (s)" else "right")
    for r in runs:
        forms.add_row(
            r["controller"],
            r["formulation"],
            _f(r["build_time"], ".2f"),
            _f(r["reset_time"], ".2f"),
        )
    console.print(forms)
    console.print(
        f"÷ {BASELINE}: median step time over the library default's, measured in this run.\n"
        "failed: steps whose solver did not report success (the library: fell back to its "
        "shifted plan; a peer: applied the returned iterate).\n"
        "Same for all: model (joint_model().ode), cost (the NMPC's equilibrium stage cost and "
        "weights), soft rows (gas volumes, strokes, tensions; L1, same weight), flows ±q_max, "
        "state estimate (encoder + gauges, oil and moment observers), untimed first plan.\n"
        "Differs: cost quadrature (library Radau, do-mpc rectangle at interval starts, rockit "
        "RK4 quadrature); soft rows at interval ends (library) or starts (peers); no governor "
        "or prediction-error tightening in the peers; warm starts (do-mpc unshifted with "
        "multipliers, rockit shifted primal only).\n"
        f"rockit: {ROCKIT_NOTE}.\n"
    )


# -------------------------------------------------------------------------------------- main
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario",
        choices=SCENARIOS,
        default="paper",
        help=f"case of {PROBLEM.relative_to(ROOT)} (default paper)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=DURATION,
        metavar="S",
        help=f"closed-loop seconds (default {DURATION:g})",
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="write all figures as JSON")
    parser.add_argument(
        "--controllers",
        nargs="+",
        choices=tuple(CONTROLLERS),
        default=tuple(CONTROLLERS),
        metavar="NAME",
        help=f"run only these (of {', '.join(CONTROLLERS)}; the ratios need {BASELINE})",
    )
    args = parser.parse_args(argv)
    if args.duration <= 0:
        parser.error("--duration must be positive")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out: dict[str, Any] = {
        "duration": args.duration,
        "scenario": args.scenario,
        "horizon": HORIZON,
        "sample_time": NMPC_SAMPLE_TIME,
        "environment": environment(),
    }
    t0 = time.perf_counter()
    out["environment"]["warm_up_time"] = warm_up()
    for module, package in PEER_PACKAGES.values():
        if importlib.util.find_spec(module) is not None:
            out["environment"][package] = version(package)
    scenario = Scenario(args.scenario)
    skipped = {name: why for name in args.controllers if (why := missing(name))}
    runs = []
    for name in args.controllers:
        if name in skipped:
            console.log(escape(f"{name}: {skipped[name]}, skipped"))
            continue
        try:
            runs.append(run(name, scenario, args.duration))
        except Exception as exc:  # a peer that fails to build or run is reported, not fatal
            skipped[name] = f"failed: {type(exc).__name__}: {str(exc).splitlines()[0][:120]}"
            console.log(escape(f"{name}: {skipped[name]}"))
    add_ratios(runs)
    out["runs"], out["skipped"], out["rockit_note"] = runs, skipped, ROCKIT_NOTE
    print_table(runs, skipped, args)
    finish(out, t0, args.json, console)
    return 0


if __name__ == "__main__":
    sys.exit(main())
