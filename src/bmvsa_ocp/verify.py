"""Trust checks on any trajectory table: limits at every row, and re-simulation.

`resimulate` integrates the model from the table's first state with the table's piecewise-
constant flows, independently of the collocation equations and of the closed-loop plant's
CVODES: by default with classical RK4 in substeps of at most 50 µs, shorter where the model is
stiffer (`stable_substep`: a sharp friction law, a stiff cable) (stage-exact disturbance,
one compiled `mapaccum` call for the whole table), or with scipy's DOP853 (order 8, rtol 1e-10,
restarted at every control switch; slower, `method="dop853"`).
The tables' columns follow docs/outputs.md#trajectory-tables.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from bmvsa_ocp.excursions import FLOW_COLUMNS, limit_excursions, margin
from bmvsa_ocp.excursions import GAS_COLUMNS as GAS_COLUMNS
from bmvsa_ocp.excursions import PRESSURE_COLUMNS as PRESSURE_COLUMNS
from bmvsa_ocp.params import JointParameters, Limits

#: The paper model's states and inputs (a model's own are `model.state_names`, `input_names`).
STATE_COLUMNS = ("theta", "omega", "va11", "va12", "va21", "va22")
INPUT_COLUMNS = FLOW_COLUMNS  # the valve flows q11, q12, q21, q22


@dataclass(frozen=True)
class Tolerances:
    """How far a table may be from a limit or from its re-simulation and still count as valid.

    Limits: gas volume as a fraction of v0, stroke in m, flow as a fraction of q_max, tension in
    N, pressure as a fraction of P_max. Re-simulation: θ in rad, θ̇ in rad/s, oil volumes as a
    fraction of v0.
    """

    gas_volume: float = 1e-6
    stroke: float = 1e-6
    flow: float = 1e-6
    tension: float = 1e-4
    pressure: float = 1e-6
    resim_theta: float = 1e-4
    resim_omega: float = 1e-2
    resim_oil: float = 1e-6
    resim_other: float = 1e-4

    def per_interval(self, factor: float = 0.1) -> Tolerances:
        """The re-simulation tolerances of an interval-by-interval check (one sample from each
        logged state: no error accumulates, so `factor` times the whole-trajectory ones)."""
        return replace(
            self,
            resim_theta=self.resim_theta * factor,
            resim_omega=self.resim_omega * factor,
            resim_oil=self.resim_oil * factor,
            resim_other=self.resim_other * factor,
        )


def limit_violations(table: dict, limits: Limits, params: JointParameters) -> dict[str, float]:
    """Worst excursion beyond each limit over all rows, in the limit's own unit (0 = inside);
    the flows applied (`excursions.limit_excursions`)."""
    exc = limit_excursions(table, limits.resolved(params))
    return {name: max(0.0, float(np.max(e))) for name, e in exc.items()}


def gas_volume_margin(table: dict, lim: Limits) -> float:
    """Smallest distance of any gas volume to [v_min, v_max] over all rows [m³] (< 0: outside);
    `lim` resolved."""
    names = ("gas_volume_min", "gas_volume_max")
    return margin(limit_excursions(table, lim, names), *names)


def stroke_margin(table: dict, lim: Limits) -> float:
    """Smallest distance of either piston to [x_min, x_max] over all rows [m]."""
    names = ("stroke_min", "stroke_max")
    return margin(limit_excursions(table, lim, names), *names)


def limits_hold(violations: dict[str, float], limits: Limits, params, tol: Tolerances) -> bool:
    """Whether every excursion is within its tolerance."""
    lim = limits.resolved(params)
    allowed = {
        "gas_volume_min": tol.gas_volume * params.hpa_volume,
        "gas_volume_max": tol.gas_volume * params.hpa_volume,
        "stroke_min": tol.stroke,
        "stroke_max": tol.stroke,
        "flow_max": tol.flow * lim.flow_max,
        "tension_min": tol.tension,
        "pressure_max": tol.pressure * lim.pressure_max,
    }
    return all(violations[k] <= allowed[k] for k in allowed)


def resimulate(
    model,
    table: dict,
    params: JointParameters,
    disturbance,
    method: str = "rk4",
    per_interval: bool = False,
):
    """States at the table's times from an independent integration (see module docstring).

    `disturbance(t)` gives τ_ext at any time (the problem's signal, not the sampled column).
    A signal step at t_k+1 belongs to the next control interval [t_k+1, t_k+2).

    `per_interval` (RK4 only): every interval starts again from the table's own state at its
    start, so that row k+1 is checked against one interval integrated from row k. That is the
    check of a closed-loop log: each row was reached from the logged one before it under the
    logged input, and a replay of the whole run open loop would instead measure how the
    joint's dynamics amplify round-off over seconds (a correct log would fail it).
    """
    if method == "dop853":
        if per_interval:
            raise ValueError("per_interval re-simulation is RK4 only")
        return _resimulate_dop853(model, table, params, disturbance)
    if method != "rk4":
        raise ValueError(f"method must be 'rk4' or 'dop853', got {method!r}")
    return _resimulate_rk4(model, table, params, disturbance, per_interval)


#: Longest RK4 substep of the re-simulation [s]: local error ~(ω h)^5/120 < 1e-10 for the
#: joint's fastest mode (ω ≈ 250 rad/s at 277 N m/rad).
RK4_SUBSTEP = 5e-5


#: RK4 is stable for h |λ| up to 2.78 on the negative real axis; substeps keep h ρ ≤ this.
RK4_STABLE_STEP = 1.5
#: ... and resolve the fastest oscillation accurately: h ω ≤ this (ω = the largest |Im λ|).
#: Measured on an elastic steel-rope cable (k_c = 1e6 N/m, its mode at 2.1e3 rad/s): the
#: interval error falls as h² and is 24 times smaller at 10 µs than at 50 µs.
RK4_PHASE_STEP = 0.02


@cache
def _jacobian(ode: ca.Function) -> ca.Function:
    x, u = ca.SX.sym("x", ode.size1_in(0)), ca.SX.sym("u", ode.size1_in(1))
    d, p = ca.SX.sym("d", ode.size1_in(2)), ca.SX.sym("p", ode.size1_in(3))
    return ca.Function("ode_jacobian", [x, u, d, p], [ca.jacobian(ode(x, u, d, p), x)])


def stable_substep(model, X, U, D, params, samples: int = 25) -> float:
    """The RK4 substep: `RK4_SUBSTEP`, or shorter where the model is stiffer: h ρ ≤
    `RK4_STABLE_STEP` (stability; a sharp friction law) and h ω ≤ `RK4_PHASE_STEP` (accuracy;
    a stiff cable), with ρ the largest |eigenvalue| and ω the largest |imaginary part| of
    ∂f/∂x at `samples` rows of the table. For the paper's joint (ρ ≈ ω ≈ 250 1/s) it is
    `RK4_SUBSTEP`."""
    jac = _jacobian(model.ode)
    D = np.atleast_2d(np.asarray(D, dtype=float))
    p = params.vector()
    rho = omega = 0.0
    for k in np.unique(np.linspace(0, X.shape[1] - 1, samples).astype(int)):
        eig = np.linalg.eigvals(np.array(jac(X[:, k], U[:, k], D[:, k], p)))
        rho = max(rho, float(np.max(np.abs(eig))))
        omega = max(omega, float(np.max(np.abs(eig.imag))))
    h = RK4_SUBSTEP
    if rho > 0:
        h = min(h, RK4_STABLE_STEP / rho)
    if omega > 0:
        h = min(h, RK4_PHASE_STEP / omega)
    return h


@cache
def _rk4_interval(ode: ca.Function, substeps: int) -> ca.Function:
    """x_{k+1} from x_k over one control interval: `substeps` classical RK4 steps, the
    disturbance sampled at each stage time (start, middle, end of every substep)."""
    nx, nu, nd, npar = (ode.size1_in(i) for i in range(4))
    x, u, p, h = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar), ca.SX.sym("h")
    D = ca.SX.sym("D", nd, 3 * substeps)
    dt = h / substeps
    xs = x
    for s in range(substeps):
        d0, dm, d1 = D[:, 3 * s], D[:, 3 * s + 1], D[:, 3 * s + 2]
        k1 = ode(xs, u, d0, p)
        k2 = ode(xs + dt / 2 * k1, u, dm, p)
        k3 = ode(xs + dt / 2 * k2, u, dm, p)
        k4 = ode(xs + dt * k3, u, d1, p)
        xs = xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_interval", [x, u, ca.vec(D), p, h], [xs])


def _resimulate_rk4(model, table, params, disturbance, per_interval: bool = False):
    t = np.asarray(table["t"], dtype=float)
    X, U = _states_and_inputs(model, table)
    if len(t) < 2:  # a run stopped at its first row: no interval to integrate
        return X.copy()
    h = np.diff(t)
    m = max(1, int(np.ceil(h.max() / stable_substep(model, X, U, disturbance(t), params))))
    c = np.linspace(0.0, 1.0, 2 * m + 1)  # stage fractions of the interval
    stages = np.concatenate([[c[2 * s], c[2 * s + 1], c[2 * s + 2]] for s in range(m)])
    stages = np.minimum(stages, 1.0 - 1e-9)  # the interval's own side of a step at t_k+1
    times = t[:-1, None] + h[:, None] * stages[None, :]
    D = np.atleast_2d(np.asarray(disturbance(times.ravel()), dtype=float))
    nd = model.nd
    D = D.reshape(nd, len(h), 3 * m).transpose(0, 2, 1).reshape(nd * 3 * m, len(h), order="F")
    P = np.repeat(params.vector()[:, None], len(h), axis=1)
    if per_interval:
        step = _rk4_interval(model.ode, m).map(len(h))
        traj = np.array(step(X[:, :-1], U[:, :-1], D, P, h[None, :]))
    else:
        step = _rk4_interval(model.ode, m).mapaccum(len(h))
        traj = np.array(step(X[:, 0], U[:, :-1], D, P, h[None, :]))
    return np.hstack([X[:, :1], traj])


def _resimulate_dop853(model, table, params, disturbance, rtol: float = 1e-10):
    t = np.asarray(table["t"], dtype=float)
    X, U = _states_and_inputs(model, table)
    p = params.vector()
    ode = model.ode
    atol = np.asarray(model.state_scale, dtype=float) * rtol * 10

    def rhs(time, x, u, t_end):
        t_in = min(time, t_end - 1e-9 * max(1.0, abs(t_end)))
        d = np.atleast_1d(disturbance(np.array([t_in]))).ravel()
        return np.array(ode(x, u, d, p)).ravel()

    out = np.zeros_like(X)
    out[:, 0] = X[:, 0]
    x = X[:, 0].copy()
    for k in range(len(t) - 1):
        sol = solve_ivp(
            rhs,
            (t[k], t[k + 1]),
            x,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            args=(U[:, k], t[k + 1]),
        )
        if not sol.success:  # pragma: no cover - DOP853 on this smooth ODE does not fail
            raise RuntimeError(f"re-simulation failed at t = {t[k]}: {sol.message}")
        x = sol.y[:, -1]
        out[:, k + 1] = x
    return out


def _states_and_inputs(model, table) -> tuple[np.ndarray, np.ndarray]:
    """The model's states and inputs from a table's columns (the model declares them)."""
    X = np.vstack([table[c] for c in model.state_names])
    U = np.vstack([table[c] for c in model.input_names])
    return X, U


def resimulation_errors(
    model, table, params, disturbance, per_interval: bool = False
) -> dict[str, float]:
    """Largest difference between table and re-simulation: θ [rad], θ̇ [rad/s], oil [m³], and
    for the states the components add (pistons on elastic cables, gas temperatures, spools),
    the largest relative to each state's declared scale (`resim_other_error`)."""
    X, _ = _states_and_inputs(model, table)
    R = resimulate(model, table, params, disturbance, per_interval=per_interval)
    err = np.abs(R - X)
    out = {
        "resim_theta_error": float(err[0].max()),
        "resim_omega_error": float(err[1].max()),
        "resim_oil_error": float(err[2:6].max()),
    }
    if model.nx > 6:
        scale = np.asarray(model.state_scale, dtype=float)[6:, None]
        out["resim_other_error"] = float((err[6:] / scale).max())
    return out


def _interval_ratios(model, table, params, disturbance, tol: Tolerances):
    """|interval-by-interval re-simulation − table| / tolerance, nx × rows (row 0 is zero),
    and the absolute errors."""
    X, _ = _states_and_inputs(model, table)
    R = resimulate(model, table, params, disturbance, per_interval=True)
    err = np.abs(R - X)
    return err / state_tolerances(model, params, tol)[:, None], err


def state_tolerances(model, params: JointParameters, tol: Tolerances) -> np.ndarray:
    """The re-simulation tolerance of every state (nx): θ, θ̇, the oil volumes (a fraction of
    v0), the others relative to their scale."""
    allowed = np.full(model.nx, tol.resim_oil * params.hpa_volume)
    allowed[0], allowed[1] = tol.resim_theta, tol.resim_omega
    if model.nx > 6:
        allowed[6:] = tol.resim_other * np.asarray(model.state_scale, dtype=float)[6:]
    return allowed


def interval_errors(model, table, params, disturbance, tol: Tolerances) -> np.ndarray:
    """The error each interval of a table makes, normalised by the re-simulation tolerances:
    interval k integrated alone from row k under its flow (`resimulate(per_interval=True)`),
    its end compared with row k+1, the largest |difference| / tolerance over the states
    (θ by `resim_theta`, θ̇ by `resim_omega`, oil by `resim_oil` v0, others by `resim_other`
    times their scale). One number per interval (N): the local error that a whole-trajectory
    re-simulation accumulates, and where mesh refinement (`ocp/refine.py`) splits."""
    ratio, _ = _interval_ratios(model, table, params, disturbance, tol)
    return ratio[:, 1:].max(axis=0)


def worst_interval(model, table, params, disturbance, tol: Tolerances) -> dict:
    """Where an interval-by-interval re-simulation disagrees most with a log, relative to the
    tolerances: {"row", "time", "state", "error"} (the row reached at the end of that interval).
    A corrupted row shows up here, at its own time."""
    ratio, err = _interval_ratios(model, table, params, disturbance, tol)
    i, k = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return {
        "row": int(k),
        "time": float(np.asarray(table["t"])[k]),
        "state": model.state_names[i],
        "error": float(err[i, k]),
        "error_over_tolerance": float(ratio[i, k]),
    }


def resimulation_ok(errors: dict[str, float], params: JointParameters, tol: Tolerances) -> bool:
    """Whether the re-simulation errors are within the tolerances."""
    return (
        errors["resim_theta_error"] <= tol.resim_theta
        and errors["resim_omega_error"] <= tol.resim_omega
        and errors["resim_oil_error"] <= tol.resim_oil * params.hpa_volume
        and errors.get("resim_other_error", 0.0) <= tol.resim_other
    )


def resimulation_ratio(errors: dict[str, float], params: JointParameters, tol: Tolerances) -> float:
    """The largest re-simulation error over its tolerance (`resimulation_ok` is ratio ≤ 1)."""
    return max(
        errors["resim_theta_error"] / tol.resim_theta,
        errors["resim_omega_error"] / tol.resim_omega,
        errors["resim_oil_error"] / (tol.resim_oil * params.hpa_volume),
        errors.get("resim_other_error", 0.0) / tol.resim_other,
    )
