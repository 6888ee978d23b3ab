"""The reference governor: the (θ_d, K_d) a design can hold under its load, derived from it.

A reference the joint cannot hold makes a tracking NMPC sit on a limit, where its real-time
linearisation is poorest and where a cable slackens or a gas volume leaves its range. The
governor replaces "clip 1 % inside the reachable range" by the set of references the design
can actually hold, computed once from the parameters, the resolved limits, the components and
the largest external moment the joint is to meet (`moment_bound`, τ_b):

For a rest angle θ_d and a stiffness K, the joint is put at the static equilibrium at θ_d with
K shared by the two sides (eq. 19) and the least co-contraction that keeps both cables at
T_min under ±τ_b (`_co_contraction`). Then, with the oil held, it is deflected by ±τ_b and by
the *peak* of the step response of a lightly damped spring to ±τ_b (twice the static
deflection: the joint's ζ ≈ 0.005, and the first swing lasts a quarter period, a few
samples). (θ_d, K) is feasible when, at rest and at both deflections:

* every gas volume v satisfies v_min + m_v ≤ v ≤ v_max − m_v, with m_v = q_max · dt: the oil
  the valves move in one sample, the most the plant can drift before the next correction (the
  NMPC passes its sample time but at least `MARGIN_TIME`: what the margin absorbs, the
  real-time iteration's linearisation and prediction errors, does not shrink with the sample);
* every pressure, evaluated at v − m_v, stays ≤ P_max (the pressure distance that m_v makes:
  steepest at small volumes, so it is a pressure margin from the design, not a fixed fraction);
* both cables keep T ≥ T_min; both pistons stay inside the stroke.

The result is, on a grid of θ_d over the stroke, the interval [K_lo(θ_d), K_hi(θ_d)] of
feasible stiffness (refined by bisection) and the range of θ_d where it is not empty.
`FeasibleReferences.govern` clips a reference into it; the NMPC logs what it clipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from bmvsa_ocp.models.components import ModelComponents, as_components
from bmvsa_ocp.models.joint import _actuators, _gravity_moment, static_moment, stiffness_range
from bmvsa_ocp.models.kinematics import added_oil, param, piston_positions
from bmvsa_ocp.params import PARAMETER_NAMES, JointParameters, Limits

#: Newton steps of the deflection under a moment with the oil held (from θ_d + τ/K; the
#: residual after six steps is below 1e-12 rad for deflections up to 0.3 rad, tested).
DEFLECTION_STEPS = 6
#: the peak of a lightly damped spring's response to a moment step, in static deflections
STEP_PEAK = 2.0
#: grid sizes: rest angles over the stroke, stiffness levels (log-spaced), bisection steps
THETA_POINTS, STIFFNESS_POINTS, BISECTION_STEPS = 41, 48, 12
#: the share of each valve's q_max that a governed reference may ask for, the angle's and the
#: stiffness's together; the rest is left to the feedback (prediction errors, the moment).
#: Measured (`bmvsa-ocp simulate`): with the stiffness's share alone at 1 the bottom-of-range
#: design of problems/robustness_matrix.yaml, whose low-stiffness reference asks for more than
#: the valves give all the time, kept two valves on their bounds and the real-time QP's active
#: set changing (p99 71 ms); at 0.5 the paper scenario, which the joint follows at full flow
#: (K RMS 0.005 N m/rad ungoverned), was clipped for 11.5 of 20 s (K RMS 3.1); at 0.8 neither.
#: The angle then still had the full q_max: a step of θ_ref was governed into a ramp at full
#: flow, which the plan could follow only with every valve on its bound, and the QP's active
#: set changed at every sample (a 0.7 rad step on a 60 mm pulley: 168 of 1200 steps over dt,
#: p99 15 ms); with the angle inside the share, 1 (p99 4.5 ms)
REFERENCE_FLOW_SHARE = 0.8
#: the least time of full flow the NMPC's gas margin m_v stands for [s]. Measured: with one
#: sample of it at 1 kHz (m_v a fifth of the 5 ms NMPC's) the stress scenario of
#: problems/nmpc_vs_paper.yaml governed K up to 274.5 N m/rad instead of 272.6, the plan sat
#: on v_min and P_max for 0.6 s, the real-time QP churned (p99 100 ms CPU) and the plant left
#: both limits for 82 ms; at 5 ms (the default NMPC's sample: its figures are unchanged)
MARGIN_TIME = 5e-3
#: the quantities checked at each (θ_d, K, τ): gas volumes, pressures, tensions, strokes
_CHECKED = ("v11", "v12", "v21", "v22", "P11", "P12", "P21", "P22", "T1", "T2", "x1", "x2")


def _chamber_volumes(force, k_act, p):
    """(v1, v2) of one actuator with net force F and stiffness K_j (isothermal, eq. 3–4 solved
    in closed form; nan when no positive pair exists, i.e. K_j C ≤ F²)."""
    S, C = param(p, "piston_area"), param(p, "gas_constant")
    d = force / (S * C)
    disc = 2 * k_act / (C * S**2) - d**2
    a = (-d + ca.sqrt(ca.fmax(disc, 0))) / 2
    nan = ca.DM(np.nan)
    return ca.if_else(disc > 0, 1 / a, nan), ca.if_else(disc > 0, 1 / (a + d), nan)


def _rest_oil(theta_d, stiffness, mean_force, p, c: ModelComponents):
    """The oil [va11 … va22] that makes θ_d the zero-moment equilibrium with stiffness K and
    co-contraction `mean_force` (as `models.joint.equilibrium_state`, symbolic)."""
    r = param(p, "pulley_radius")
    diff = -_gravity_moment(theta_d, p) / r
    k_act = stiffness / (2 * r**2)
    if c.cable is not None:  # the gas spring that gives k_act in series with the cable
        k_c = c.cable.stiffness
        k_act = ca.if_else(k_act < k_c, k_act * k_c / (k_c - k_act), ca.DM(np.nan))
    oil = []
    for force, pos in zip(
        (mean_force + diff / 2, mean_force - diff / 2), piston_positions(theta_d, p), strict=True
    ):
        if c.cable is not None:
            pos = pos + force / c.cable.stiffness
        v1, v2 = _chamber_volumes(force, k_act, p)
        oil += [*added_oil(pos, v1, v2, p)]
    return ca.vertcat(*oil)


def _deflected(theta_d, stiffness, oil, tau, p, c: ModelComponents):
    """The rest angle with the oil held under an external moment τ: τ_s(θ) + τ = 0."""
    theta = theta_d + tau / stiffness
    for _ in range(DEFLECTION_STEPS):
        tau_s, _, k_s = static_moment(theta, oil, p, c)
        theta = theta + (tau_s + tau) / k_s
    return theta


def _checked_at(theta, oil, p, c: ModelComponents):
    """The `_CHECKED` quantities of the joint at rest at θ with this oil."""
    a1, a2, pos = _actuators(theta, oil, p, c)
    T_pre = param(p, "cable_pretension")
    values = {
        "v11": a1["v1"],
        "v12": a1["v2"],
        "v21": a2["v1"],
        "v22": a2["v2"],
        "P11": a1["P1"],
        "P12": a1["P2"],
        "P21": a2["P1"],
        "P22": a2["P2"],
        "T1": T_pre + a1["F"],  # eq. 16 at rest
        "T2": T_pre + a2["F"],
        "x1": pos[0],
        "x2": pos[1],
    }
    return ca.vertcat(*(values[n] for n in _CHECKED))


@lru_cache(maxsize=16)
def _static_check(c: ModelComponents) -> ca.Function:
    """(θ_d, K, F_m, τ, p) -> the `_CHECKED` quantities at the deflection by τ."""
    theta_d, stiffness, mean_force, tau = (ca.SX.sym(n) for n in ("th", "K", "Fm", "tau"))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    oil = _rest_oil(theta_d, stiffness, mean_force, p, c)
    theta = _deflected(theta_d, stiffness, oil, tau, p, c)
    out = _checked_at(theta, oil, p, c)
    return ca.Function("governor_check", [theta_d, stiffness, mean_force, tau, p], [out])


@dataclass(frozen=True)
class FeasibleReferences:
    """The references a design can hold: for rest angles `theta` [rad], the feasible
    stiffness `stiffness_min` … `stiffness_max` [N m/rad] (nan where none is)."""

    theta: np.ndarray
    stiffness_min: np.ndarray
    stiffness_max: np.ndarray
    moment_bound: float

    @cached_property
    def theta_range(self) -> tuple[float, float]:
        """The rest angles at which some stiffness is feasible."""
        ok = np.isfinite(self.stiffness_min)
        if not ok.any():
            return float("nan"), float("nan")
        return float(self.theta[ok].min()), float(self.theta[ok].max())

    @cached_property
    def _feasible_grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ok = np.isfinite(self.stiffness_min)
        return self.theta[ok], self.stiffness_min[ok], self.stiffness_max[ok]

    @property
    def empty(self) -> bool:
        """No reference at all can be held (the design cannot meet the load)."""
        return not np.isfinite(self.stiffness_min).any()

    def bounds_at(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """K_lo(θ), K_hi(θ), interpolated between grid angles (θ clipped to `theta_range`)."""
        grid, k_min, k_max = self._feasible_grid
        th = np.clip(np.asarray(theta, dtype=float), *self.theta_range)
        return np.interp(th, grid, k_min), np.interp(th, grid, k_max)

    def govern(self, theta, stiffness) -> tuple[np.ndarray, np.ndarray]:
        """The references clipped into the feasible set: θ into `theta_range`, then K into
        [K_lo(θ), K_hi(θ)]."""
        th = np.clip(np.asarray(theta, dtype=float), *self.theta_range)
        lo, hi = self.bounds_at(th)
        return th, np.clip(np.asarray(stiffness, dtype=float), lo, np.maximum(lo, hi))


def _co_contraction(check, th, k, tau_b, p, lim: Limits, t_pre: float) -> np.ndarray:
    """The least mean piston force F_m [N] per (θ_d, K) that keeps both cables at T_min at
    the peak deflections by ±τ_b (two linear corrections: each side's tension moves with F_m
    one to one at rest)."""
    f_m = np.full(
        th.shape, lim.tension_min - t_pre + STEP_PEAK * tau_b / (2 * param(p, "pulley_radius"))
    )
    for _ in range(2):
        t_low = np.full(th.shape, np.inf)
        for tau in (-STEP_PEAK * tau_b, STEP_PEAK * tau_b):
            out = np.array(check(th, k, f_m, np.full(th.shape, tau), p))
            t_low = np.fmin(t_low, np.fmin(out[8], out[9]))
        f_m = f_m + np.where(np.isfinite(t_low), lim.tension_min - t_low, 0.0)
    return f_m


def _feasible(check, th, k, tau_b, p, lim: Limits, t_pre: float, gas_margin: float) -> np.ndarray:
    """Which (θ_d, K) pairs pass every check (module docstring)."""
    f_m = _co_contraction(check, th, k, tau_b, p, lim, t_pre)
    C = param(p, "gas_constant")
    ok = np.ones(th.shape, dtype=bool)
    for tau in (0.0, -tau_b, tau_b, -STEP_PEAK * tau_b, STEP_PEAK * tau_b):
        out = np.array(check(th, k, f_m, np.full(th.shape, tau), p))
        v, tension, x = out[0:4], out[8:10], out[10:12]
        v_low = v - gas_margin
        # P at v − m_v, by the slow gas law's P v = C (the pressures checked are isothermal)
        p_high = np.where(v_low > 0, C / np.where(v_low > 0, v_low, 1.0), np.inf)
        ok &= np.all(np.isfinite(out), axis=0)
        ok &= np.all(v_low >= lim.gas_volume_min, axis=0)
        ok &= np.all(v + gas_margin <= lim.gas_volume_max * (1 + 1e-12), axis=0)
        ok &= np.all(p_high <= lim.pressure_max, axis=0)
        ok &= np.all(tension >= lim.tension_min - 1e-9, axis=0)
        ok &= np.all((x >= lim.stroke_min) & (x <= lim.stroke_max), axis=0)
    return ok


def feasible_references(
    params: JointParameters,
    limits: Limits,
    moment_bound: float,
    sample_time: float,
    components: ModelComponents | str = "isothermal",
) -> FeasibleReferences:
    """The governor's feasible set for this design, its limits and a load of ±`moment_bound`
    [N m], with the gas margin of `sample_time` [s] of full flow (module docstring; the NMPC
    passes its sample time, at least `MARGIN_TIME`). Computed on a grid, each stiffness bound
    refined by bisection."""
    c = as_components(components)
    lim = limits.resolved(params, c)
    if params.polytropic_exponent != 1.0:
        raise ValueError("the reference governor assumes the slow gas law P v = C (n = 1)")
    check = _static_check(c).map(THETA_POINTS * STIFFNESS_POINTS)
    check_row = _static_check(c).map(THETA_POINTS)
    p = params.vector()
    tau_b, t_pre = abs(float(moment_bound)), params.cable_pretension
    margin = lim.flow_max * sample_time
    k_lo0, k_hi0 = stiffness_range(params, lim, components=c)
    r = params.pulley_radius
    room = min(params.mid_stroke - lim.stroke_min, lim.stroke_max - params.mid_stroke) / r
    thetas = params.theta_mid + np.linspace(-room, room, THETA_POINTS)
    ks = np.geomspace(k_lo0, k_hi0, STIFFNESS_POINTS)
    th_g, k_g = (a.ravel() for a in np.meshgrid(thetas, ks, indexing="ij"))
    ok = _feasible(check, th_g, k_g, tau_b, p, lim, t_pre, margin).reshape(th_g.size // ks.size, -1)

    def passes(k):
        return _feasible(check_row, thetas, k, tau_b, p, lim, t_pre, margin)

    any_ok = ok.any(axis=1)
    i_lo = np.where(any_ok, ok.argmax(axis=1), 0)
    i_hi = np.where(any_ok, ks.size - 1 - ok[:, ::-1].argmax(axis=1), 0)
    lo = _bisect(passes, ks[i_lo], ks[np.maximum(i_lo - 1, 0)], i_lo > 0)
    hi = _bisect(passes, ks[i_hi], ks[np.minimum(i_hi + 1, ks.size - 1)], i_hi < ks.size - 1)
    lo, hi = np.where(any_ok, lo, np.nan), np.where(any_ok, hi, np.nan)
    return FeasibleReferences(thetas, lo, hi, tau_b)


def _bisect(passes, inside: np.ndarray, outside: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Per angle, the feasible end of [inside, outside] found by bisection (geometric), where
    `active`; `inside` passes, `outside` does not."""
    a, b = inside.copy(), outside.copy()
    for _ in range(BISECTION_STEPS):
        mid = np.sqrt(a * b)
        good = passes(mid)
        a = np.where(active & good, mid, a)
        b = np.where(active & ~good, mid, b)
    return a


@dataclass(frozen=True)
class RateLimits:
    """How fast the valves can move the references (rigid cables, symmetric chambers,
    isothermal gas: the governor's model of the flow a reference asks for), within the
    reference's share of the flow (`REFERENCE_FLOW_SHARE`).

    * θ_eq moves by differential oil: d θ_eq/dt = q / (S r) per valve, so at full flow
      |θ̇| ≤ q_max / (S r) (`full_theta_rate`), and the reference |θ̇_ref| ≤ share · that;
    * K moves by common oil: with all four gas volumes at v(K) = 2 r S sqrt(C / K)
      (K_joint = 4 r² C S² / v², eq. 4 and 19), dK/dt = 2 K q / v(K); a valve that spends
      |θ̇_ref| S r of its flow on the angle has share · q_max − |θ̇_ref| S r for the stiffness.
    """

    flow_max: float  # q_max per valve [m³/s]
    piston_area: float
    pulley_radius: float
    gas_constant: float

    def full_theta_rate(self) -> float:
        """|θ̇_eq| [rad/s] the valves make at full flow."""
        return self.flow_max / (self.piston_area * self.pulley_radius)

    def theta_rate_max(self) -> float:
        """|θ̇_ref| [rad/s] a governed reference may ask for (the share of full flow)."""
        return REFERENCE_FLOW_SHARE * self.full_theta_rate()

    def stiffness_rate_max(self, stiffness, theta_rate) -> np.ndarray:
        """|K̇_ref| [N m/rad/s] a governed reference may ask for at stiffness K while the angle
        takes |θ̇_ref| [rad/s] of the flow."""
        free = np.clip(REFERENCE_FLOW_SHARE - np.abs(theta_rate) / self.full_theta_rate(), 0, 1)
        return self._stiffness_rate(np.asarray(stiffness, dtype=float), free)

    def _stiffness_rate(self, stiffness, free):
        """dK/dt = 2 K q / v(K) with q = `free` q_max, the flow the angle leaves of the
        reference's share; arithmetic only, for floats and arrays alike."""
        volume = 2 * self.pulley_radius * self.piston_area * (self.gas_constant / stiffness) ** 0.5
        return 2 * stiffness * free * self.flow_max / volume

    def follow(self, start: tuple[float, float], times, theta, stiffness) -> np.ndarray:
        """[θ; K] at `times` (times[0] is the start's), each step moving from the previous
        value towards the target (`theta`, `stiffness` at those times) by at most what the
        rates allow over the step (plain floats: it runs on every NMPC sample)."""
        w_max, w_full = self.theta_rate_max(), self.full_theta_rate()
        th, k = [float(start[0])], [float(start[1])]
        for i in range(1, len(times)):
            h = float(times[i] - times[i - 1])
            dth = min(max(float(theta[i]) - th[-1], -w_max * h), w_max * h)
            free = max(REFERENCE_FLOW_SHARE - abs(dth) / (w_full * h), 0.0) if h > 0 else 0.0
            dk_max = self._stiffness_rate(k[-1], free) * h
            th.append(th[-1] + dth)
            k.append(k[-1] + min(max(float(stiffness[i]) - k[-1], -dk_max), dk_max))
        return np.array([th, k])
