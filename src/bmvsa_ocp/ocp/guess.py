"""Initial guesses from a forward simulation: the model integrated under a simple flow law.

The law steers each line's oil volume to the static equilibrium of the references at the next
grid point (dead-beat on the pure integrator vȧ = q, clipped to the valve limit); the joint
follows the moving spring equilibrium. The states it produces satisfy the dynamics (to the RK4
accuracy), so IPOPT starts from a physically consistent trajectory instead of zeros.
"""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np

from bmvsa_ocp.models.components.valve import spool_for_flow
from bmvsa_ocp.models.joint import OIL, equilibrium_state, stiffness_range


def min_jerk(s) -> np.ndarray:
    """Minimum-jerk profile 10 s³ − 15 s⁴ + 6 s⁵ on s ∈ [0, 1] (held outside)."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


@cache
def _rk4_step(model_name: str, ode: ca.Function) -> ca.Function:
    """One classical RK4 step of `ode` with step length `dt` as an input."""
    nx, nu, nd, npar = (ode.size1_in(i) for i in range(4))
    x, u, d, p = (ca.SX.sym(n, k) for n, k in zip("xudp", (nx, nu, nd, npar), strict=True))
    dt = ca.SX.sym("dt")
    k1 = ode(x, u, d, p)
    k2 = ode(x + dt / 2 * k1, u, d, p)
    k3 = ode(x + dt / 2 * k2, u, d, p)
    k4 = ode(x + dt * k3, u, d, p)
    return ca.Function(
        f"rk4_{model_name}", [x, u, d, p, dt], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)]
    )


def forward_guess(ocp, dc, data, max_substep: float = 5e-4):
    """Boundary states (nx × N+1), collocation states (nx × N × d) and inputs (nu × N)."""
    N, d = dc.N, dc.scheme.degree
    fractions = dc.interval_fractions(data.interval_fractions)  # None: the uniform grid
    tb, _tc = dc.times(dc.horizon(data), fractions)
    # interval lengths: T/N on the uniform grid (as the NLP has it; phases: each its own),
    # else the mesh's
    hs = dc.interval_lengths(dc.horizon(data)) if fractions is None else np.diff(tb)
    step = _rk4_step(dc.model.name, dc.model.ode)
    tau = dc.scheme.tau
    q_min, q_max = (
        np.broadcast_to(np.asarray(v, dtype=float).reshape(dc.nu, -1), (dc.nu, N))
        for v in (data.input_lb, data.input_ub)
    )
    refs_b = ocp.reference(tb)
    dist_b = ocp.disturbance(tb)
    lo, hi = _reachable(ocp)
    preload = ocp.preload_force()

    def target(k: int) -> np.ndarray:
        stiffness = float(np.clip(refs_b[1, k], lo, hi))
        eq = equilibrium_state(
            ocp.params, refs_b[0, k], stiffness, preload, dist_b[0, k], ocp.components
        )
        return eq[OIL]

    xs_b = np.zeros((dc.nx, N + 1))
    xs_c = np.zeros((dc.nx, N, d))
    us = np.zeros((dc.nu, N))
    x = np.asarray(data.x_init, dtype=float).copy()
    xs_b[:, 0] = x
    for k in range(N):
        h = hs[k]
        q = valve_input(ocp, x, (target(k + 1) - x[OIL]) / h, dist_b[:, k], data.params)
        q = np.clip(q, q_min[:, k], q_max[:, k])
        us[:, k] = q
        for j in range(1, d + 1):
            span = (tau[j] - tau[j - 1]) * h
            n_sub = max(1, int(np.ceil(span / max_substep)))
            for _ in range(n_sub):
                x = np.array(step(x, q, dist_b[:, k], data.params, span / n_sub)).ravel()
            xs_c[:, k, j - 1] = x
        if tau[-1] < 1.0:  # Legendre: integrate on to the interval end
            span = (1.0 - tau[-1]) * h
            n_sub = max(1, int(np.ceil(span / max_substep)))
            for _ in range(n_sub):
                x = np.array(step(x, q, dist_b[:, k], data.params, span / n_sub)).ravel()
        xs_b[:, k + 1] = x
    return xs_b, xs_c, us


def valve_input(ocp, x, flows, disturbance, params) -> np.ndarray:
    """The model's input that passes `flows` [m³/s] into the four lines at state `x`: the
    flows themselves for ideal valves, the steady spool commands of orifice valves."""
    valve = ocp.components.orifice
    if valve is None:
        return flows
    model = ocp.model
    pressures = model.output_function(("P11", "P12", "P21", "P22"))
    P = np.array(pressures(x, np.zeros(model.nu), disturbance, params)).ravel()
    return spool_for_flow(valve, flows, P)


def _reachable(ocp) -> tuple[float, float]:
    lo, hi = stiffness_range(ocp.params, ocp.limits, components=ocp.components)
    margin = 1e-3 * (hi - lo)
    return lo + margin, hi - margin
