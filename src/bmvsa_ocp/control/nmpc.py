"""Direct-collocation NMPC on the offline transcription (one code path: `DirectCollocation`).

Each sample: estimate the state from the encoder and the gauges (`observer.estimate_state`),
take the external moment either previewed (the scenario's signal, known in advance) or
estimated (the momentum observer, held over the horizon — the default: proprioceptive sensors
only, as the paper says is possible), shift the previous primal and dual solution one interval,
and solve the tracking OCP of `ocp/problems.py` over N intervals of one sample each. Gas
volumes, stroke and cable tension are exact-penalty (L1) soft constraints, so that a
disturbance or mismatch never makes a step infeasible; flows are hard bounds.

Solvers: `rti_riccati` (the default: one Gauss-Newton SQP iteration per sample on the same
NLP, the collocation states eliminated interval by interval so that the QP is an optimal-
control QP in the 6 node states and the 4 flows, solved by a Riccati interior point in C,
`ocp/riccati_rti.py`, `codegen/c/ocpqp.c`), `ipopt` (the reference, interior point, full
convergence each step), `fatrop` (structure-exploiting interior point on the stage-wise layout
of `DirectCollocation`), `sqp_rti` (SQP real-time iteration: one sqpmethod iteration per sample
with the exact, eigen-clipped Hessian and a sparse QP — qrqp, or hpipm on the stage-wise
layout, osqp, highs … — warm-started from the shifted primal and dual solution) and
`rti_condensed` (the Gauss-Newton iteration with the boundary states eliminated too, so that
the QP is dense in the 80 flows and the soft rows' slacks: `ocp/condensed.py`, qpsol qpoases or
daqp). Measured in benchmarks/README.md (issue 12).
A failed step (solver status, a non-finite solution, or a solver that raises) falls back to
the shifted previous plan's next input, is logged and counted; after `fallback_steps` consecutive
failures, or without any plan (a failed first solve), the controller goes to a declared safe
hold — every valve closed, the oil held, so the joint rests as the passive gas springs —
logged in the `nmpc_safe_hold` signal, and keeps trying to plan at every sample; the first
successful step ends the hold.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from bmvsa_ocp.control.base import ControlOutput, Measurement
from bmvsa_ocp.control.diagnosis import FaultDiagnosis
from bmvsa_ocp.control.ekf import EkfNoise, ExtendedKalmanFilter
from bmvsa_ocp.control.governor import (
    MARGIN_TIME,
    STEP_PEAK,
    FeasibleReferences,
    RateLimits,
    feasible_references,
)
from bmvsa_ocp.control.observer import MomentObserver, OilVolumeObserver, estimate_state
from bmvsa_ocp.models.components import IDEAL, ModelComponents
from bmvsa_ocp.models.joint import OIL, joint_model
from bmvsa_ocp.ocp.collocation import (
    CollocationScheme,
    CollocationSolution,
    DirectCollocation,
    OcpData,
    WarmStart,
)
from bmvsa_ocp.ocp.condensed import CondensedRti
from bmvsa_ocp.ocp.problems import BASE_ROWS, SOFT_WEIGHT, joint_structure, path_bounds
from bmvsa_ocp.ocp.riccati_rti import RiccatiRti, unused_bounds
from bmvsa_ocp.params import JointParameters, Limits

log = logging.getLogger(__name__)

#: State limits softened in closed loop (docs/physics.md#cable-pre-load: tension, like the others,
#: is soft and its violation reported).
SOFT_STATE_ROWS = BASE_ROWS
#: sqpmethod statuses after its single real-time iteration that mean "the QP step was taken".
RTI_OK_STATUS = ("Maximum_Iterations_Exceeded", "Solve_Succeeded")
#: QP solvers of `sqp_rti` that exploit the horizon's stage structure (Riccati recursions, on
#: the stage-wise layout of `DirectCollocation`: `stagewise`, `stage_structure`)
STRUCTURED_QPSOLS = ("hpipm", "fatrop")
#: hpipm options that trade accuracy for iterations: every residual (stationarity, equality,
#: inequality, complementarity) at 1e-6 — 4 iterations per QP instead of 6 (not the default:
#: benchmarks/qp_solvers.py, `hpipm_fast`)
HPIPM_FAST = {"mode": "balance", **{f"res_{r}_max": 1e-6 for r in "gbdm"}}
#: Default cost weights (θ, stiffness, flow, rate) per objective (`ocp.problems.WEIGHT_NAMES`
#: and `RATE_WEIGHT`).
#: Under `equilibrium` both tracking terms are functions of the oil alone:
#: * stiffness 10, not 100: a relative stiffness error of 1e-2 at weight 100 outweighs an
#:   equilibrium-angle error of 1e-3 rad by 10⁴, and near the top of the stiffness range the
#:   angle term no longer shapes the QP (measured on the stress scenario of
#:   problems/nmpc_vs_paper.yaml: the real-time QP fails for the first 80 ms and the gas leaves
#:   v_min for 1.1 s); at 10 it does not fail;
#: * rate 1e-3 on θ̇²: nothing in the cost sees the joint's own oscillation (the passive mode
#:   is damped by ζ ≈ 0.005), so after each moment step the plan rings with it and the QP's
#:   active set churns (measured: 62 steps over 5 ms after the step, p99 70 ms); with the rate
#:   term the plan damps it (p99 4.4 ms, every limit held), and at rest it costs nothing, so
#:   the quasi-static felt stiffness stays K_d (K_apparent/K_d 1.01 on that scenario).
#: * co-contraction 1 on (F_mean / S P0)²: holds the two degrees of freedom of the oil that
#:   neither tracking term sees at the least co-contraction the tension rows allow (measured
#:   on the top-of-range design of problems/robustness_matrix.yaml: without it 57 N of
#:   co-contraction built up and the p99 step took 148 ms). Not under `position`: there the
#:   real-time QP then stops moving the oil under a slow moment ramp (the servo of
#:   tests/test_felt_stiffness.py felt as the passive joint), and θ itself is tracked.
DEFAULT_WEIGHTS = {
    "position": (100.0, 100.0, 1e-5, 0.0, 0.0),
    "equilibrium": (100.0, 10.0, 1e-5, 1e-3, 1.0),
}


@dataclass(frozen=True)
class NmpcSettings:
    """Horizon, transcription, weights and solver of the NMPC.

    Why these defaults (the joint's natural frequency is ~17 Hz at 50 N m/rad and ~39 Hz at
    277 N m/rad; measured figures in benchmarks/README.md):

    * dt = 5 ms, N = 20: a 100 ms horizon spans 1.7–3.9 periods of the joint's oscillation.
    * Radau degree 2: at ω h = 2π · 39 Hz · 5 ms = 1.22 its one-step amplification is 0.975
      (implicit Euler, degree 1: 0.63, i.e. the model damps a 39 Hz mode by 90 % a period);
      with degree 1 the constraint-stressing scenario is lost (θ RMS 0.24 rad), degree 2 holds.
    * limits at the interval boundaries (every 5 ms), not between: half the QP rows.
    * one Gauss-Newton SQP iteration per sample from the shifted plan, its stage-wise QP
      solved by a Riccati interior point in C (`rti_riccati`), warm-started from the shifted
      plan's multipliers (about 4 interior-point iterations a sample): the exact-Hessian
      qrqp iteration's closed loop (`sqp_rti`) at a fifth of its step time, and a bounded
      worst step (no active-set changes; benchmarks/README.md).
    * the references governed into what the design can hold under its load
      (`control.governor`): beyond it the plan sits on a limit, where the real-time
      iteration's linearisation is poorest and a cable or a gas volume leaves its range.
    * the soft limits tightened by the measured one-step prediction error, and the cables'
      floor raised by the tension a moment within ±`moment_bound` could still take away
      (`NmpcController._tighten`): margins measured on the run, not fixed numbers.
    * a steady sample as one call of the compiled step (`compiled_step`: the whole numeric
      step of `codegen.step` compiled once per structure, docs/codegen.md): 0.13–0.15× the Python
      step's median with rti_riccati (0.57× with sqp_rti), the same commands to rounding
      (tests/test_compiled_step.py). A compiled evaluation that returns an error is redone by
      the Python step.
    """

    sample_time: float = 5e-3
    #: what θ_ref and K_ref refer to: `equilibrium` (the default: the joint rests at θ_ref with
    #: stiffness K_ref and an external moment deflects it by ≈ τ_ext/K_ref, the meaning of a
    #: variable-stiffness joint) or `position` (θ held on θ_ref: a stiff position servo that
    #: rejects the moment, whatever K_joint is) — `ocp.problems.angle_and_stiffness_errors`
    objective: str = "equilibrium"
    horizon: int = 20
    #: the horizon's length [s]; None: horizon × sample_time (uniform intervals). Longer: the
    #: intervals grow geometrically from one sample time, h_k = dt g^k (`horizon_intervals`),
    #: so that a fast sample (1 kHz) still looks 100 ms ahead with N = 20
    horizon_duration: float | None = None
    degree: int = 2
    points: str = "radau"
    #: (theta, stiffness, flow, rate, co_contraction); None: `DEFAULT_WEIGHTS` of the objective
    weights: tuple[float, float, float, float, float] | None = None
    soft_weight: float = SOFT_WEIGHT
    #: `rti_riccati` (the default): one Gauss-Newton SQP iteration a sample on the stage-wise
    #: QP, solved by the Riccati interior point of codegen/c/ocpqp.c (ocp/riccati_rti.py);
    #: `sqp_rti`: one SQP iteration with the exact, eigen-clipped Hessian and a sparse QP
    #: (`qpsol`); `rti_condensed`: a Gauss-Newton iteration on the dense QP in the flows;
    #: `ipopt`, `fatrop`: to convergence
    solver: str = "rti_riccati"
    #: QP solver of `sqp_rti`: qrqp (active set, sparse QR; the default) or a structure-exploiting
    #: one on the stage-wise layout (`STRUCTURED_QPSOLS`: hpipm), or any CasADi conic plugin;
    #: of `rti_condensed`: a dense one, qpoases or daqp (`ocp.condensed.CONDENSED_QPSOLS`)
    qpsol: str = "qrqp"
    disturbance: str = "estimate"  # or "preview"
    observer_gain: float = 50.0
    #: rate [1/s] at which the oil-volume estimate (predicted by the commanded flows) is pulled
    #: to the gauges' value; None: the gauges' value as it is (no filtering of their noise)
    oil_observer_gain: float | None = 20.0
    #: the largest |τ_ext| [N m] the joint is to meet (its load specification): sizes the
    #: governor's feasible set and the cables' reserve. None: 0 (no load expected); a
    #: simulation file's NMPC gets its scenario's largest moment unless the file sets it
    moment_bound: float | None = None
    #: clip (θ_ref, K_ref) into the set the design holds under ±moment_bound
    #: (`control.governor`; False: tracked as given, even beyond reach)
    governor: bool = True
    #: tighten the soft limits by the one-step prediction error, measured at every sample and
    #: forgotten with this time constant [s] (None: no tightening)
    tightening_memory: float | None = 1.0
    #: a fixed tension [N] kept above T_min on top of the derived reserve (soft)
    tension_margin: float = 0.0
    #: a fixed gas-volume back-off inside the NMPC, a fraction of v0, off both limits (soft),
    #: on top of the measured one
    gas_volume_margin: float = 0.0
    ipopt_max_iter: int = 50
    #: SQP iterations per sample for `sqp_rti` (1: the classic real-time iteration)
    sqp_iterations: int = 1
    qp_max_iter: int = 200
    #: `rti_condensed` (`ocp/condensed.py`): "row" one slack per soft row over the horizon in
    #: the dense QP (L∞, N× the weight: 88 variables), "point" the NLP's slack per soft row and
    #: point (L1: 240 variables, measured 7× slower with DAQP)
    condensed_slacks: str = "row"
    #: `rti_condensed`: pass the last QP's multipliers to the dense QP solver as its start
    condensed_warm: bool = True
    #: pass the shifted multipliers on (measured: without them, SQP-RTI steps on the paper
    #: scenario take ~100 ms instead of ~2 ms — qrqp needs its warm active set; rti_riccati's
    #: interior point starts from them: 4 iterations a sample instead of 8 on the paper log)
    warm_duals: bool = True
    #: path rows (gas volumes, stroke, tension) at "all" state points or the "boundaries" only
    path_points: str = "boundaries"
    #: JIT-compile the solver's derivative functions (C, cached per machine: `ocp/jit.py`)
    jit: bool = True
    #: run each steady sample (one sample time after a successful one) as one call of the
    #: compiled step (`codegen.compiled`: the governor, the estimate, the tightening, the
    #: shift and the SQP iteration in one CasADi Function compiled to C, the design's numbers
    #: an input, so one compilation per structure and machine); the first plan, failed steps,
    #: fallbacks, irregular samples and the safe hold stay in Python. Only where the C step
    #: covers the controller (`codegen.step.check_supported`, one SQP iteration, `jit`) and
    #: gcc is found; otherwise the Python path, silently (without gcc with a warning)
    compiled_step: bool = True
    #: consecutive failed steps that still apply the shifted last plan; beyond them (or with no
    #: plan) the valves are closed (safe hold). 10 samples = 50 ms, about two periods of the
    #: joint's fastest mode: an open-loop plan is not trusted longer
    fallback_steps: int = 10
    #: detect, isolate and accommodate faults from the residuals (`control.diagnosis`). None:
    #: off (a simulation file's NMPC turns it on when its scenario injects faults). Not on by
    #: default: a wrong model's one-sample prediction errors can pass for a glitch (measured
    #: on the robust scenario's position servo, docs/physics.md#fault-detection-and-accommodation)
    fault_diagnosis: bool | None = None
    #: the state and moment estimate: `observer` (the gauges through the gas law, the
    #: measured rate, the momentum and oil observers) or `ekf` (`control.ekf`: θ̇ and τ_ext
    #: from the encoder and the gauges alone, no rate needed)
    estimator: str = "observer"
    #: the EKF's sensor noise: encoder resolution [rad per count] and gauge σ [Pa]
    ekf_encoder_resolution: float = 2 * np.pi / 65536
    ekf_gauge_noise: float = 5000.0
    options: dict = field(default_factory=dict)

    @property
    def cost_weights(self) -> tuple[float, float, float, float, float]:
        """The weights (θ, stiffness, flow, rate, co-contraction): as given, or the
        objective's default."""
        return self.weights if self.weights is not None else DEFAULT_WEIGHTS[self.objective]


def _solver_setup(s: NmpcSettings) -> tuple[str, dict]:
    jit = {"jit": True} if s.jit else {}
    if s.solver == "ipopt":
        ipopt = {
            "max_iter": s.ipopt_max_iter,
            "tol": 1e-6,
            "acceptable_tol": 1e-4,
            "warm_start_init_point": "yes",
            "mu_init": 1e-3,
        }
        return "ipopt", {"ipopt": ipopt, **jit, **s.options}
    if s.solver == "fatrop":
        fatrop = {"print_level": 0, "max_iter": s.ipopt_max_iter, "tol": 1e-6}
        return "fatrop", {"fatrop": fatrop, **jit, **s.options}
    if s.solver == "sqp_rti":
        # the QP's iterations are capped so that no step can run away (it then falls back)
        qp_opts = {
            "qrqp": {
                "print_iter": False,
                "print_header": False,
                "error_on_fail": False,
                "max_iter": s.qp_max_iter,
            },
            "osqp": {
                "osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 4000},
                "error_on_fail": False,
            },
            "highs": {"error_on_fail": False},
            # interior point, balance mode (not HPIPM's default, robust: 1.1-1.3x slower here,
            # up to 100 iterations in one QP) at its own tolerances: residuals 1e-6 everywhere
            # (`HPIPM_FAST`) take 4 iterations instead of 6 but move the closed loop (paper
            # case's K RMS +40 %, stress +6 %; benchmarks/qp_solvers.py)
            "hpipm": {"error_on_fail": False, "hpipm": {"mode": "balance"}},
            "fatrop": {"error_on_fail": False, "fatrop": {"print_level": 0}},
        }.get(s.qpsol, {"error_on_fail": False})
        opts = {
            "qpsol": s.qpsol,
            "qpsol_options": qp_opts,
            "max_iter": s.sqp_iterations,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "error_on_fail": False,
            "convexify_strategy": "eigen-clip",
            "convexify_margin": 1e-7,
            "max_iter_ls": 0,
        }
        return "sqpmethod", {**opts, **jit, **s.options}
    if s.solver in ("rti_condensed", "rti_riccati"):  # the NLP for IPOPT's first plan only
        return _solver_setup(NmpcSettings(solver="ipopt", ipopt_max_iter=200, jit=False))
    raise ValueError(
        "NMPC solver must be 'ipopt', 'fatrop', 'sqp_rti', 'rti_condensed' or 'rti_riccati', "
        f"got {s.solver!r}"
    )


def horizon_intervals(sample_time: float, intervals: int, duration: float | None) -> np.ndarray:
    """The N interval lengths [s] of the NMPC's horizon: all `sample_time` when `duration` is
    None (or N dt), else growing geometrically from one sample time, h_k = dt g^k, with the
    growth g > 1 that makes them sum to `duration` (the first interval is the sample the
    command is applied over; the late ones see the slow modes and the limits ahead)."""
    dt, N = float(sample_time), int(intervals)
    if duration is None or abs(duration - N * dt) <= 1e-12 * N * dt:
        return np.full(N, dt)
    if duration < N * dt:
        raise ValueError(
            f"horizon_duration {duration:g} s is shorter than horizon × sample_time "
            f"({N} × {dt:g} s): the intervals would be shorter than a sample"
        )
    lo, hi = 1.0, 2.0
    while dt * np.sum(hi ** np.arange(N)) < duration:
        hi *= 2.0
    for _ in range(200):  # bisection on the growth, to machine precision
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dt * np.sum(mid ** np.arange(N)) < duration else (lo, mid)
    lengths = dt * hi ** np.arange(N)
    lengths[0] = dt
    return lengths


class NmpcController:
    """Receding-horizon tracking of θ_ref and K_joint_ref with every limit as a constraint.

    Under the default `objective: equilibrium` the cost is on the equilibrium angle of the oil
    and the stiffness there; the moment estimate still enters the prediction, so that the plan
    keeps the cables taut and the limits held under the load — it is not used to cancel the
    deflection. Under `position` the cost is on θ itself and the moment is rejected."""

    signal_names = (
        "tau_ext_estimate",
        "nmpc_iterations",
        "nmpc_fallback",
        "nmpc_safe_hold",
        "nmpc_slack_max",
        "governor_theta_clip",
        "governor_stiffness_clip",
        "gas_volume_backoff",
        "tension_reserve",
    )

    def __init__(
        self,
        reference,
        params: JointParameters | None = None,
        limits: Limits | None = None,
        settings: NmpcSettings | None = None,
        tau_ext=None,
        name: str = "nmpc",
        components: ModelComponents = IDEAL,
    ) -> None:
        self.reference = reference  # JointReference: .theta(t), .stiffness(t)
        self.params = components.into_parameters(params or JointParameters())
        self.components = components
        self.model = joint_model(components)
        #: what the step returns: the model's inputs (flows, or spool commands of its valves)
        self.command_names = self.model.input_names
        self.limits = (limits or Limits()).resolved(self.params, components)
        self.s = settings or NmpcSettings()
        if self.s.disturbance not in ("estimate", "preview"):
            raise ValueError("disturbance must be 'estimate' or 'preview'")
        if self.s.disturbance == "preview" and tau_ext is None:
            raise ValueError("previewing the disturbance needs its signal")
        self.tau_ext = tau_ext
        self.name = name
        self.sample_time = self.s.sample_time
        structure = joint_structure(
            self.model,
            free_time=False,
            terminal=False,
            stiffness_row=False,
            soft=SOFT_STATE_ROWS,
            objective=self.s.objective,
            rate_cost=True,
            co_contraction_cost=True,
        )
        solver, opts = _solver_setup(self.s)
        scheme = CollocationScheme(self.s.points, self.s.degree)
        # a structure-exploiting solver reads the stage-wise layout (the NLP: fatrop; the QP of
        # the real-time iteration: fatrop, hpipm); the first, converged solve shares it
        stagewise = self.s.solver == "fatrop" or (
            self.s.solver == "sqp_rti" and self.s.qpsol in STRUCTURED_QPSOLS
        )
        # the horizon's intervals: uniform (one sample each), or growing (`horizon_duration`)
        lengths = horizon_intervals(self.sample_time, self.s.horizon, self.s.horizon_duration)
        uniform = bool(np.all(lengths == self.sample_time))
        if self.s.solver == "rti_riccati" and self.s.sqp_iterations != 1:
            raise ValueError("sqp_iterations: rti_riccati takes one (solver: sqp_rti for more)")
        if self.s.solver == "rti_riccati" and self.s.qpsol != "qrqp":
            raise ValueError(
                f"qpsol {self.s.qpsol!r} is sqp_rti's QP solver: rti_riccati solves its stage QP "
                "itself (solver: sqp_rti to choose one)"
            )
        if not uniform and self.s.solver == "rti_condensed":
            raise ValueError("horizon_duration: rti_condensed takes uniform intervals")
        duration = float(lengths.sum()) if not uniform else self.s.horizon * self.sample_time
        fractions = None if uniform else lengths / lengths.sum()
        #: the horizon's node times after the sample's [s]
        self._node_offsets = (
            self.sample_time * np.arange(self.s.horizon + 1)
            if uniform
            else np.concatenate([[0.0], np.cumsum(lengths)])
        )
        layout = {
            "path_points": self.s.path_points,
            "stagewise": stagewise,
            "mesh": "uniform" if uniform else "variable",
        }
        self.dc = DirectCollocation(structure, self.s.horizon, scheme, solver, opts, **layout)
        # the first step (and any step without a previous plan) is solved to convergence by
        # IPOPT on the same transcription (not timed, not JIT-compiled)
        init_setup = _solver_setup(NmpcSettings(solver="ipopt", ipopt_max_iter=200, jit=False))
        self._init = (
            self.dc
            if solver in ("ipopt", "fatrop")
            else DirectCollocation(structure, self.s.horizon, scheme, *init_setup, **layout)
        )
        if not uniform:  # a sample ahead is part of an interval late in the horizon
            for dc in {id(self.dc): self.dc, id(self._init): self._init}.values():
                dc.set_shift(self.sample_time, duration, fractions)
        # the condensed real-time iteration reads the same NLP (ocp/condensed.py)
        self._rti = (
            CondensedRti(self.dc, self.s.qpsol, self.s.condensed_slacks, self.s.jit)
            if self.s.solver == "rti_condensed"
            else RiccatiRti(self.dc)
            if self.s.solver == "rti_riccati"
            else None
        )
        # the references the NMPC tracks: the requested ones, governed into the set this design
        # holds under its load (control/governor.py)
        self.moment_bound = abs(float(self.s.moment_bound or 0.0))
        self.feasible = self._feasible_set() if self.s.governor else None
        p = self.params
        self.rates = RateLimits(
            self.limits.flow_max, p.piston_area, p.pulley_radius, p.gas_constant
        )
        self._governor_state: tuple[float, float, float] | None = None  # (t, θ, K) governed
        self.observer = MomentObserver(
            self.params, self.sample_time, self.s.observer_gain, components
        )
        gain = self.s.oil_observer_gain
        # the oil observer predicts by the commanded flows: with orifice valves the command is a
        # spool position, not a flow, and the gauges are used as they are
        use_oil_observer = gain and components.orifice is None
        self.oil_observer = OilVolumeObserver(self.sample_time, gain) if use_oil_observer else None
        if self.s.estimator not in ("observer", "ekf"):
            raise ValueError(f"estimator must be 'observer' or 'ekf', got {self.s.estimator!r}")
        if self.s.estimator == "ekf" and not components.ideal:
            raise ValueError("the EKF runs on the ideal model (estimator: observer otherwise)")
        self.ekf = (
            ExtendedKalmanFilter(
                self.model,
                self.params,
                self.sample_time,
                self.limits.flow_max,
                EkfNoise(self.s.ekf_encoder_resolution, self.s.ekf_gauge_noise),
            )
            if self.s.estimator == "ekf"
            else None
        )
        self._input_lb, self._input_ub = self.model.input_bounds(self.limits, self.params)
        self._nominal_inputs = (self._input_lb.copy(), self._input_ub.copy())  # all valves
        self._last_flows = np.zeros(self.model.nu)
        lb, ub = path_bounds(self.limits, self.params.hpa_volume, structure.path_names)
        backoff = self.s.gas_volume_margin  # the gas rows are v / v0 (`path_bounds`)
        rows = structure.path_names
        self._gas_rows = np.array([n in ("v11", "v12", "v21", "v22") for n in rows])
        self._tension_rows = [rows.index("T1"), rows.index("T2")]
        lb[self._tension_rows] += self.s.tension_margin
        lb[self._gas_rows] += backoff
        ub[self._gas_rows] -= backoff
        self._base_lb, self._base_ub = lb.copy(), ub.copy()
        # the path rows at two state points in one call (measured, and as predicted)
        self._path_pair = structure.path.map(2)
        self._backoff = np.zeros(len(rows))  # measured one-step prediction error, path units
        self._prediction = None  # (state predicted for the next sample, u, d) of the last plan
        self._reserve = np.zeros(2)  # the cables' derived reserve [N] of this sample
        self._data = OcpData(
            x_init=np.zeros(self.model.nx),
            params=self.params.vector(),
            weights=np.array([*self.s.cost_weights, 0.0]),  # + the co-contraction target
            duration=duration,
            interval_fractions=fractions,
            disturbance=None,
            reference=None,
            path_lb=lb,
            path_ub=ub,
            input_lb=self._input_lb,
            input_ub=self._input_ub,
            soft_weight=self.s.soft_weight,
        )
        self._bounds = self.dc.solver_bounds(self._data)
        if self.s.solver == "rti_riccati" and unused_bounds(
            self.dc, np.asarray(self._bounds.lbx), np.asarray(self._bounds.ubx)
        ):
            raise ValueError("rti_riccati: bounds on states the stage QP does not take")
        self._rebound = self.dc.path_bounds_updater(self._data)
        self._start: WarmStart | None = None  # the next step's warm start (solver order)
        self._plan: CollocationSolution | None = None  # the last successful plan ...
        self._plan_age = 0  # ... and how many samples ago it was made
        self.failures = 0
        self._consecutive = 0  # failed steps in a row
        self.diagnosis: FaultDiagnosis | None = None  # made new at every reset
        # the compiled steady step (`codegen.compiled`), built at the first reset that may use
        # it; its memory vector is the controller's state while compiled steps run, and the
        # attributes above are brought up to date from it only when the Python path needs
        # them (`_unpack_memory`)
        self._compiled = None
        self._compiled_checked = False
        self._memory: np.ndarray | None = None  # the memory after the last step, if packed
        self._memory_ahead = False  # the attributes are behind the memory
        self._compiled_tau = 0.0  # the last compiled step's moment estimate
        self.compiled_steps = 0  # steps of this run that ran compiled

    @property
    def fault_events(self) -> list:
        """The faults detected in this run (`control.diagnosis.FaultEvent`)."""
        return self.diagnosis.events if self.diagnosis is not None else []

    # ----------------------------------------------------------------- loop
    def reset(self, measurement: Measurement) -> None:
        """Before the loop starts: the first plan, solved to convergence (not a timed step);
        the compiled step made ready (`NmpcSettings.compiled_step`)."""
        self._memory, self._memory_ahead = None, False
        self.compiled_steps = 0
        self.observer.reset()
        if self.oil_observer is not None:
            self.oil_observer.reset()
        if self.ekf is not None:
            self.ekf.z = None
        self._last_flows = np.zeros(self.model.nu)
        self._start, self._plan, self._plan_age = None, None, 0
        self.failures = self._consecutive = 0
        self._backoff[:], self._prediction = 0.0, None
        self._governor_state = None
        self._restore_inputs()
        self.diagnosis = (
            FaultDiagnosis.for_limits(self.params, self.sample_time, self.limits, self.moment_bound)
            if self.s.fault_diagnosis and self.components.ideal
            else None
        )
        self._prepare(measurement)
        self._prev_t = measurement.t
        sol = self._solve_initial()
        if sol is not None and sol.success:
            self._accept(sol, converged=True)
            self._predict(sol)
        self._prepare_compiled()

    def _prepare_compiled(self) -> None:
        """The compiled step, built once per controller (the graph and its cache look-up:
        about a second; a new structure's compilation about 30 s), its numbers taken anew."""
        if not self.s.compiled_step:
            self._compiled = None
            return
        if not self._compiled_checked:
            from bmvsa_ocp.codegen.compiled import CompiledStep, unsupported_reason

            self._compiled_checked = True
            reason = unsupported_reason(self)
            if reason is not None:
                if "C compiler" in reason:
                    log.warning("%s: the Python step instead of the compiled one", reason)
                self._compiled = None
                return
            self._compiled = CompiledStep.build(self)
        elif self._compiled is not None:
            from bmvsa_ocp.codegen.step import StepConstants, design_numbers

            self._compiled._constants[:] = StepConstants(design_numbers(self)).vector()

    def _solve_initial(self) -> CollocationSolution | None:
        """A plan from scratch, solved to convergence under this sample's bounds."""
        bounds = self._bounds if self._init is self.dc else self._init.solver_bounds(self._data)
        return self._solve(self._init, self._cold_guess(self._data.x_init), bounds)

    def _accept(self, sol: CollocationSolution, converged: bool = False) -> None:
        """`sol` becomes the plan; its multipliers the next warm start. A converged interior-
        point solution's multipliers are positive on every inequality: handed to an active-set
        QP (qrqp) as they are, it starts with every constraint active and spends seconds
        dropping them (measured: a 2 s first step). Those of inactive constraints are zeroed."""
        self._plan, self._plan_age = sol, 0
        start = sol.warm_start()
        if converged and self._init is not self.dc:
            start = self.dc.active_set_start(start, sol, self._bounds)
        self._start = start

    def _cold_guess(self, x: np.ndarray) -> np.ndarray:
        N, d = self.dc.N, self.dc.scheme.degree
        xs = np.repeat(x[:, None], N + 1, axis=1)
        return self.dc.pack_guess(
            xs,
            np.repeat(xs[:, :N, None], d, axis=2),
            np.zeros((self.model.nu, N)),
            self._data.duration,
        )

    def _disturbance(self, t0: float, tau_hat: float):
        if self.s.disturbance == "preview":
            return lambda t: np.atleast_2d(self.tau_ext(t0 + np.asarray(t)))
        return lambda t: np.full((1, len(np.atleast_1d(t))), tau_hat)

    def _feasible_set(self) -> FeasibleReferences:
        """The governor's set for this design and load; a design that holds no reference
        under it is refused with what to change."""
        margin_time = max(self.sample_time, MARGIN_TIME)  # a faster sample: the same margin
        feasible = feasible_references(
            self.params, self.limits, self.moment_bound, margin_time, self.components
        )
        if feasible.empty:
            raise ValueError(
                f"{self.name}: no (θ, K) of this design keeps every limit under a moment of "
                f"±{self.moment_bound:g} N m (nmpc.moment_bound); a larger pulley radius, "
                "piston area or HPA, or a smaller load, is needed"
            )
        return feasible

    def _static(self, t) -> np.ndarray:
        """[θ_ref; K_ref] at times `t`, clipped into the feasible set (if governed)."""
        t = np.asarray(t, dtype=float)
        theta, stiffness = self.reference.theta(t), self.reference.stiffness(t)
        if self.feasible is None:
            return np.vstack([theta, stiffness])
        return np.vstack(self.feasible.govern(theta, stiffness))

    def _govern(self, t0: float) -> np.ndarray:
        """The governed references at the horizon's nodes t0 + t_k: clipped into the
        feasible set and rate-limited to what the valves can follow (`RateLimits`), from the
        governor's value at the previous sample (its state)."""
        nodes = t0 + self._node_offsets
        target = self._static(nodes)
        if self.feasible is None:
            return target
        state = self._governor_state
        if state is None or t0 - state[0] > 1.5 * self.sample_time or t0 < state[0]:
            now = target[:, 0]
        else:
            t_prev, *prev = state  # one step from the last governed value towards target(t0)
            now = self.rates.follow(prev, [t_prev, t0], *np.repeat(target[:, :1], 2, axis=1))[:, -1]
        governed = self.rates.follow(now, nodes, *target)
        lo, hi = self.feasible.bounds_at(governed[0])
        governed[1] = np.clip(governed[1], lo, np.maximum(lo, hi))
        self._governor_state = (t0, *governed[:, 0])
        return governed

    def _reference(self, t0: float):
        """The governed references as a signal of the horizon's own time (0 at t0)."""
        nodes = t0 + self._node_offsets
        governed = self._govern(t0)
        return lambda t: np.vstack([np.interp(t0 + np.asarray(t), nodes, row) for row in governed])

    def _prediction_error(self, x: np.ndarray) -> np.ndarray:
        """|path rows at the estimated state − those the last plan predicted for it| (gas
        volumes / v0, strokes, tensions), both with the plan's input and moment."""
        predicted, u, d = self._prediction
        rows = np.array(
            self._path_pair(np.column_stack([x, predicted]), u, d, [0.0, 1.0], self._data.params)
        )
        return np.abs(rows[:, 0] - rows[:, 1])

    def _tighten(self, x: np.ndarray, tau_hat: float) -> None:
        """This sample's soft bounds: the base ones, the gas-volume and stroke rows tightened by
        their measured one-step prediction error (a decaying peak: the largest recent error,
        forgotten with `tightening_memory`), the cables' floor raised by the tension that a
        moment still within ±moment_bound could take away from the plan's (which holds τ̂
        constant): a step to the far end unloads a cable by (τ_b ∓ τ̂)/(2r) and the lightly
        damped swing doubles it (`governor.STEP_PEAK`). The tension rows' own prediction error
        is not used: a tension follows the acceleration, which every moment step makes jump
        (measured: tightening them by it, ~4e-5 N, turned the position servo of
        tests/test_felt_stiffness.py into a passive spring)."""
        memory = self.s.tightening_memory
        if memory is not None and self._prediction is not None:
            error = self._prediction_error(x)
            decay = np.exp(-self.sample_time / memory)
            error[self._tension_rows] = 0.0  # the cables have the derived reserve instead
            self._backoff = np.maximum(np.nan_to_num(error), decay * self._backoff)
        lb, ub = self._base_lb.copy(), self._base_ub.copy()
        span = np.where(np.isfinite(ub - lb), ub - lb, np.inf)
        b = np.minimum(self._backoff, 0.25 * span)
        lb, ub = lb + b, ub - b
        if self.diagnosis is not None:  # a leaking gas: its true volume, f v_model, on v_min
            v_min = self.limits.gas_volume_min / self.params.hpa_volume
            lb[self._gas_rows] += v_min * (1.0 / self.diagnosis.gas_left - 1.0)
        r = self.params.pulley_radius
        peak = STEP_PEAK * np.maximum(self.moment_bound - np.array([tau_hat, -tau_hat]), 0.0)
        self._reserve = peak / (2 * r)
        lb[self._tension_rows] += self._reserve
        self._data.path_lb, self._data.path_ub = lb, ub
        self._data.weights[-1] = self._co_contraction_target(lb[self._tension_rows], tau_hat)
        self._bounds = self._rebound(lb, ub)

    def _co_contraction_target(self, floors: np.ndarray, tau_hat: float) -> float:
        """The mean piston force [N] the co-contraction cost pulls toward: the least that keeps
        both cables on their `floors` [N] under τ̂ (T_j = T_pre + F_m ∓ τ̂/(2r) at rest), plus
        one more swing of the load as headroom, so that the tension rows are not active at the
        optimum (an active, moving floor churns the real-time QP)."""
        r = self.params.pulley_radius
        excess = floors - self.params.cable_pretension + np.array([tau_hat, -tau_hat]) / (2 * r)
        return float(max(excess.max(), 0.0) + STEP_PEAK * self.moment_bound / (2 * r))

    def _predict(self, sol: CollocationSolution) -> None:
        """The state the new plan predicts for the next sample, with its input and moment (for
        `_tighten`)."""
        u, d = sol.inputs[:, 0], self._data.disturbance(np.zeros(1))[:, 0]
        self._prediction = (sol.states[:, 1], u, d)

    def _prepare(self, m: Measurement, diagnosed: tuple | None = None) -> float:
        """State estimate, disturbance and references of this sample into the OCP data (the
        measurement first screened and the faults accommodated, `control.diagnosis`; given
        as `diagnosed`, (measurement, state), if `step` did it)."""
        data = self._data
        m, x = diagnosed if diagnosed is not None else self._screened(m)
        # the oil the lines gained over the sample: the commands, less a known leak's drain
        diag = self.diagnosis
        inflow = self._last_flows - (diag.command_offset if diag is not None else 0.0)
        if self.ekf is not None:
            if self.ekf.z is None:  # the first sample: at rest where the gauges say
                self.ekf.reset(np.concatenate([[m.theta, 0.0], x[2:]]))
            x, tau_hat = self.ekf.update(m, inflow)
            self.observer.estimate = tau_hat  # what a step without a solve reports
        else:
            tau_hat = self.observer.update(m)
        if self.oil_observer is not None and self.ekf is None:
            x[OIL] = self.oil_observer.update(x[OIL], inflow)
        data.x_init = x
        data.disturbance = self._disturbance(m.t, tau_hat)
        data.reference = self._reference(m.t)
        self._tighten(x, tau_hat)
        return tau_hat

    def _screened(self, m: Measurement) -> tuple[Measurement, np.ndarray]:
        """The measurement as the diagnosis corrects it, and the state estimated from it; a
        stuck valve found here is fixed in the model's input bounds."""
        predicted = self._predicted_state()
        diag = self.diagnosis
        if diag is None:
            return m, estimate_state(self.params, m, self.components, predicted)
        if self._memory_ahead:  # the compiled steps' prediction of this sample
            ahead = self._memory[self._compiled.slices["pred_x"]].copy()
        else:
            ahead = self._prediction[0] if self._prediction is not None else None
        bias, stuck = diag.bias.copy(), dict(diag.stuck)
        screened = diag.screen(m, ahead)
        x = estimate_state(self.params, screened, self.components, predicted)
        x[OIL] = diag.oil_residuals(screened, x[OIL], self._last_flows)
        if not np.array_equal(bias, diag.bias):  # a bias found now: out of this sample too
            screened = Measurement(
                m.t, screened.theta, m.omega, screened.pressures - (diag.bias - bias)
            )
        if diag.stuck != stuck:
            self._fix_stuck_valves(diag.stuck)
        return screened, x

    def _fix_stuck_valves(self, stuck: dict) -> None:
        """Valve i delivers `stuck[i]` whatever is commanded: the plan takes it as given."""
        lb, ub = (a.copy() for a in self._nominal_inputs)
        for i, flow in stuck.items():
            lb[i] = ub[i] = float(np.clip(flow, lb[i], ub[i]))
        self._set_input_bounds(lb, ub)

    def _restore_inputs(self) -> None:
        """Every valve available again (a new run)."""
        lb, ub = self._nominal_inputs
        if not (np.array_equal(self._input_lb, lb) and np.array_equal(self._input_ub, ub)):
            self._set_input_bounds(lb.copy(), ub.copy())

    def _set_input_bounds(self, lb: np.ndarray, ub: np.ndarray) -> None:
        """The flows' bounds of the plan, and the solver bounds built from them."""
        self._input_lb, self._input_ub = lb, ub
        self._data.input_lb, self._data.input_ub = lb, ub
        self._rebound = self.dc.path_bounds_updater(self._data)
        self._bounds = self.dc.solver_bounds(self._data)

    def _predicted_state(self) -> np.ndarray | None:
        """The last plan's state at this sample (for what no sensor measures), if any."""
        if self.components.ideal or self._plan is None:
            return None
        return self._plan.states[:, self._plan_node(self._plan_age + 1)]

    def step(self, m: Measurement) -> ControlOutput:
        """One NMPC sample: update the moment estimate, solve the horizon warm-started from the
        shifted previous plan (falling back to it if the solve fails) and apply the first
        interval's flows. A steady sample runs as one call of the compiled step when there is
        one (`NmpcSettings.compiled_step`); a compiled step that fails (a non-finite primal
        or multiplier) is done again by the Python path from the state before it, so that its
        failure is decided and handled there (fallback, safe hold)."""
        diagnosed = None
        if self.diagnosis is not None and (m.t > 0 or self._start is None):
            diagnosed = self._screened(m)  # once a sample, whichever path takes it
        accommodating = self.diagnosis is not None and self.diagnosis.accommodating
        if self._compiled is not None and self._steady(m) and not accommodating:
            out = self._compiled_step(m if diagnosed is None else diagnosed[0])
            if out is not None:
                return out
        self._unpack_memory()
        self._memory = None  # the attributes are the state now
        return self._python_step(m, diagnosed)

    def _steady(self, m: Measurement) -> bool:
        """A sample the compiled step covers: one sample time after a successful step that
        left a plan (and not the first sample)."""
        planned = self._memory is not None or (
            self._start is not None and self._prediction is not None
        )
        dt = self.sample_time
        return planned and m.t > 0 and abs(m.t - self._prev_t - dt) <= 1e-6 * dt

    def _compiled_step(self, m: Measurement) -> ControlOutput | None:
        """One steady sample through the compiled step; None if it failed (nothing of the
        controller's state changed then)."""
        from bmvsa_ocp.codegen.step import memory_of

        step = self._compiled
        if self._memory is None:
            self._memory = memory_of(self)
        nodes = m.t + self._node_offsets  # as `_govern`
        step.ref[0::2] = self.reference.theta(nodes)
        step.ref[1::2] = self.reference.stiffness(nodes)
        result = step(m.t, [m.theta, m.omega, *m.pressures], self._memory)
        if not result.finite:
            log.info("%s: compiled step not finite at t = %.4g s", self.name, m.t)
            return None
        self._memory[:] = result.memory
        self._memory_ahead = True
        self._compiled_tau = result.tau_hat
        self._reserve = result.reserve.copy()
        self._prev_t = m.t
        self._plan_age, self._consecutive = 0, 0
        self.compiled_steps += 1
        q = result.q.copy()
        self._last_flows = q
        sl = step.slices
        governed = result.memory[sl["governor"]]
        backoff = result.memory[sl["backoff"]]
        signals = {
            "tau_ext_estimate": result.tau_hat,
            "nmpc_iterations": result.iterations,
            "nmpc_fallback": 0.0,
            "nmpc_safe_hold": 0.0,
            "nmpc_slack_max": result.slack_max,
            "governor_theta_clip": governed[1] - step.ref[0],
            "governor_stiffness_clip": governed[2] - step.ref[1],
            "gas_volume_backoff": float(backoff[self._gas_rows].max()),
            "tension_reserve": float(self._reserve.max()),
        }
        return ControlOutput(q, signals, failed=False)

    def _unpack_memory(self) -> None:
        """The controller's attributes (warm start, plan, estimators, back-off, prediction,
        governor) as the compiled steps left them, from their memory vector; done only when
        the Python path takes over (measured: cheaper than writing them back at every step)."""
        if not self._memory_ahead:
            return
        parts = self._compiled.layout.split(self._memory.copy())
        raw = {k: ca.DM(parts[k]) for k in ("x", "lam_x", "lam_g")}
        self._start = WarmStart(raw["x"], raw["lam_x"], raw["lam_g"])
        self._plan = CollocationSolution(
            success=True,
            status=RTI_OK_STATUS[0],
            iterations=1,
            wall_time=float("nan"),
            objective=float("nan"),
            _dc=self.dc,
            _raw=raw,
            _params=self.dc.parameters(self._data),  # its horizon is what the plan reads
        )
        if self.ekf is not None:
            nz = self.ekf.nz
            self.ekf.z = parts["ekf_z"]
            self.ekf.P = parts["ekf_P"].reshape(nz, nz, order="F")
        else:
            self.observer._p0 = float(parts["momentum0"][0])
            self.observer._integral = float(parts["integral"][0])
            self.oil_observer.estimate = parts["oil"]
        self.observer.estimate = self._compiled_tau
        self._last_flows = parts["last_q"]
        self._backoff = parts["backoff"]
        self._prediction = (parts["pred_x"], parts["pred_u"], parts["pred_d"])
        self._governor_state = tuple(float(v) for v in parts["governor"])
        self._memory_ahead = False

    def _python_step(self, m: Measurement, diagnosed: tuple | None = None) -> ControlOutput:
        """One sample in Python (`step`; `diagnosed` as `_prepare` takes it)."""
        fresh = m.t > 0 or self._start is None
        tau_hat = self._prepare(m, diagnosed) if fresh else self.observer.estimate
        if self.diagnosis is not None and self.diagnosis.hold is not None:
            return self._declared_hold(tau_hat)
        if self._start is None:
            sol = self._solve_initial()
            start, converged = None, True
        else:
            start = self._start
            if m.t - self._prev_t > 0.5 * self.sample_time:  # one sample on: shift the plan
                start = self.dc.shift(start)
            if not self.s.warm_duals:
                start = WarmStart(start.x0)
            sol = (
                self._solve(self.dc, start, self._bounds)
                if self._rti is None
                else self._solve_condensed(start)
            )
            converged = False
        if self._plan is not None and m.t - self._prev_t > 0.5 * self.sample_time:
            self._plan_age += 1
        self._prev_t = m.t
        rti_ok = sol is not None and self.s.solver == "sqp_rti" and sol.status in RTI_OK_STATUS
        ok = sol is not None and (sol.success or rti_ok) and bool(np.all(np.isfinite(sol.primal)))
        hold = False
        if ok:
            self._accept(sol, converged)
            self._consecutive = 0
            q = sol.inputs[:, 0]
            self._predict(sol)
        else:
            self.failures += 1
            self._consecutive += 1
            q, hold = self._fallback_input()
            self._start = start  # shifted again at the next sample
            self._prediction = None
        governed = (
            np.array(self._governor_state[1:])
            if self._governor_state is not None
            else self._static([m.t])[:, 0]
        )
        signals = {
            "tau_ext_estimate": tau_hat,
            "nmpc_iterations": sol.iterations if sol is not None else -1,
            "nmpc_fallback": float(not ok),
            "nmpc_safe_hold": float(hold),
            "nmpc_slack_max": sol.max_slack if ok else np.nan,
            "governor_theta_clip": governed[0] - float(self.reference.theta(m.t)),
            "governor_stiffness_clip": governed[1] - float(self.reference.stiffness(m.t)),
            "gas_volume_backoff": float(self._backoff[self._gas_rows].max()),
            "tension_reserve": float(self._reserve.max()),
        }
        q = np.clip(q, self._input_lb, self._input_ub)
        if self.diagnosis is not None:  # a leak's drain on top of what the plan gives its line
            q = np.clip(q + self.diagnosis.command_offset, *self._nominal_inputs)
        self._last_flows = q
        return ControlOutput(q, signals, failed=not ok)

    def _declared_hold(self, tau_hat: float) -> ControlOutput:
        """The diagnosis found a fault no re-plan can absorb: valves closed, and said so."""
        q = np.zeros(self.model.nu)
        self._last_flows = q
        self._prediction = None  # no plan predicts the held joint
        signals = dict.fromkeys(self.signal_names, np.nan)
        signals.update(tau_ext_estimate=tau_hat, nmpc_fallback=0.0, nmpc_safe_hold=1.0)
        return ControlOutput(q, signals, failed=False)

    def _solve(self, dc: DirectCollocation, start, bounds) -> CollocationSolution | None:
        """One solve; None if the solver raises (a failed step like any other)."""
        try:
            return dc.solve(self._data, start, bounds=bounds)
        except RuntimeError as exc:
            log.warning("%s: solver raised at t = %.4g s: %s", self.name, self._prev_t, exc)
            return None

    def _solve_condensed(self, start: WarmStart) -> CollocationSolution | None:
        """One condensed real-time iteration (`ocp/condensed.py`) from the shifted plan; a QP
        the dense solver does not solve is a failed step."""
        b = self._bounds
        p = self.dc.parameters(self._data)
        t0 = time.perf_counter()
        args = (start.x0, p, b.lbx, b.ubx, b.lbg, b.ubg)
        duals = (start.lam_x0, start.lam_g0)  # passed on by the condensed iteration
        if duals[0] is None or duals[1] is None:  # none (warm_duals: false): zeros
            duals = (ca.DM.zeros(self.dc.n_var), ca.DM.zeros(self.dc._n_g))
        try:
            if isinstance(self._rti, CondensedRti):
                w, stats = self._rti.step(*args, self.s.condensed_warm)
            else:  # the Riccati iteration's QP starts from them and gives its own
                w, stats, duals = self._rti.step(*args, *duals)
        except RuntimeError as exc:  # a solver that raises: a failed step like any other
            log.warning("%s: QP solver raised at t = %.4g s: %s", self.name, self._prev_t, exc)
            return None
        ok = bool(stats.get("success", False))
        raw = {"x": w, "lam_x": duals[0], "lam_g": duals[1]}
        return CollocationSolution(
            success=ok,
            status="Solve_Succeeded" if ok else "QP_Failed",
            iterations=1,
            wall_time=time.perf_counter() - t0,
            objective=float("nan"),
            _dc=self.dc,
            _raw=raw,
            _params=p,
        )

    def _fallback_input(self) -> tuple[np.ndarray, bool]:
        """(flows, safe hold?) after a failed step: the last plan's input for this sample (the
        shifted plan) while it exists and for at most `fallback_steps` failures in a row; else
        the safe hold, every valve closed (the oil held)."""
        usable = (
            self._plan is not None
            and self._plan_age * self.sample_time < self._node_offsets[-1] * (1 - 1e-9)
            and self._consecutive <= self.s.fallback_steps
        )
        if not usable:
            return np.zeros(self.model.nu), True
        return self._plan.inputs[:, self._plan_interval(self._plan_age)], False

    def _plan_node(self, samples: int) -> int:
        """The last plan's node nearest to `samples` sample times after it was made."""
        if samples <= self.dc.N and self._node_offsets[samples] == samples * self.sample_time:
            return samples  # uniform intervals: node k is k samples on
        return int(np.abs(self._node_offsets - samples * self.sample_time).argmin())

    def _plan_interval(self, samples: int) -> int:
        """The last plan's interval that holds the sample `samples` sample times after it."""
        if samples < self.dc.N and self._node_offsets[samples] == samples * self.sample_time:
            return samples
        at = samples * self.sample_time * (1 + 1e-9)
        return int(min(np.searchsorted(self._node_offsets, at, side="right") - 1, self.dc.N - 1))
