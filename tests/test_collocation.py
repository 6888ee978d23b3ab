"""The transcription against closed-form answers (rockit's habit: one analytic problem, every
scheme checked against it), on a generic model and on the linearised joint."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from bmvsa_ocp.models import JointModel, equilibrium_state
from bmvsa_ocp.models.base import OdeModel
from bmvsa_ocp.ocp import CollocationScheme, DirectCollocation, OcpData, OcpStructure
from bmvsa_ocp.ocp.problems import WEIGHT_NAMES, joint_structure
from bmvsa_ocp.params import JointParameters


def double_integrator() -> tuple[OdeModel, list]:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    d, p = ca.SX.sym("d", 0), ca.SX.sym("p", 0)
    args = [x, u, d, p]
    model = OdeModel(
        "double_integrator",
        ("s", "v"),
        ("a",),
        (),
        (),
        ("s",),
        ca.Function("f", args, [ca.vertcat(x[1], u)]),
        ca.Function("y", args, [x[0]]),
        np.ones(2),
        np.ones(1),
    )
    return model, [x, u, d, ca.SX.sym("r", 0), p]


def rest_to_rest(free_time: bool, energy_weight: float = 1.0) -> OcpStructure:
    model, (x, u, d, r, p) = double_integrator()
    w = ca.SX.sym("w", 0)
    return OcpStructure(
        model=model,
        reference_names=(),
        weight_names=(),
        stage_cost=ca.Function("L", [x, u, d, r, p, w], [energy_weight * u**2]),
        path=ca.Function("g", [x, u, d, r, p], [x[1]]),
        path_names=("v",),
        path_scale=np.ones(1),
        terminal=ca.Function("t", [x, u, d, r, p], [x]),
        terminal_names=("s", "v"),
        terminal_scale=np.ones(2),
        free_time=free_time,
    )


def di_data(u_max: float, free_time: bool) -> OcpData:
    empty = lambda t: np.zeros((0, len(t)))  # noqa: E731
    return OcpData(
        x_init=np.zeros(2),
        params=np.zeros(0),
        weights=np.zeros(0),
        duration=1.0,
        disturbance=empty,
        reference=empty,
        path_lb=[-np.inf],
        path_ub=[np.inf],
        input_lb=[-u_max],
        input_ub=[u_max],
        terminal_lb=[1, 0],
        terminal_ub=[1, 0],
        duration_bounds=(0.1, 10.0) if free_time else None,
    )


def discrete_min_energy(N: int, T: float = 1.0) -> float:
    """Exact optimum of Σ h u_k² moving a double integrator 0 → 1 at rest with piecewise-
    constant u (least-norm solution of the 2×N linear end conditions)."""
    h = T / N
    k = np.arange(N)
    A = np.vstack([h**2 / 2 + h * (T - (k + 1) * h), np.full(N, h)])  # position, velocity at T
    u = A.T @ np.linalg.solve(A @ A.T, np.array([1.0, 0.0]))
    return float(h * u @ u)


@pytest.mark.parametrize("points", ["radau", "legendre"])
@pytest.mark.parametrize("degree", [2, 3, 4, 5])
def test_min_energy_double_integrator_exact(points, degree):
    """Collocation of degree ≥ 2 integrates piecewise-constant inputs exactly: the NLP optimum
    equals the discrete closed form, which tends to the continuous 12 (u = 6 − 12 t)."""
    N = 40
    dc = DirectCollocation(rest_to_rest(False), N, CollocationScheme(points, degree))
    sol = dc.solve(di_data(100.0, False), np.zeros(dc.n_var))
    assert sol.success
    assert sol.objective == pytest.approx(discrete_min_energy(N), rel=1e-9)
    assert sol.objective == pytest.approx(12.0, rel=2 / N**2)
    assert_allclose(sol.inputs[0], 6 - 12 * (sol.times[:-1] + 0.5 / N), atol=0.02)


@pytest.mark.parametrize("points", ["radau", "legendre"])
def test_minimum_time_double_integrator(points):
    """|u| ≤ 1, 0 → 1 at rest: bang-bang, T* = 2 √1 = 2 s (free final time)."""
    dc = DirectCollocation(rest_to_rest(True, 1e-8), 20, CollocationScheme(points, 3))
    guess = np.zeros(dc.n_var)
    guess[dc._offsets["T"][0] : dc._offsets["T"][1]] = 1.0
    sol = dc.solve(di_data(1.0, True), guess)
    assert sol.success
    assert sol.duration == pytest.approx(2.0, rel=1e-6)
    assert_allclose(sol.inputs[0, :10], 1.0, atol=1e-5)
    assert_allclose(sol.inputs[0, 10:], -1.0, atol=1e-5)


def test_scheme_validation():
    with pytest.raises(ValueError, match="degree"):
        CollocationScheme("radau", 6)
    with pytest.raises(ValueError, match="points"):
        CollocationScheme("gauss", 3)


def test_quadrature_and_end_weights():
    for points in ("radau", "legendre"):
        for d in range(1, 6):
            C, D, B = CollocationScheme(points, d).coefficients()
            assert B.sum() == pytest.approx(1.0)
            assert D.sum() == pytest.approx(1.0)
            assert_allclose(C.sum(axis=0)[1:], 0.0, atol=1e-9)  # derivative of a constant


# ------------------------------------------------------------ the joint, linearised and free
def free_oscillation(N, degree, duration, params: JointParameters, points="radau", amp=1e-3):
    """Collocation with all flows fixed at zero: the NLP's only feasible point is the free
    motion from a displaced, at-rest state (θ0 + amp, stiffness 100 N m/rad)."""
    model = JointModel()
    st = joint_structure(model, free_time=False, terminal=False, stiffness_row=False)
    dc = DirectCollocation(st, N, CollocationScheme(points, degree))
    x_init = equilibrium_state(params, np.pi / 2, 100.0)
    x_init[0] += amp
    data = OcpData(
        x_init=x_init,
        params=params.vector(),
        weights=np.zeros(len(WEIGHT_NAMES)),
        duration=duration,
        disturbance=lambda t: np.zeros((1, len(t))),
        reference=lambda t: np.vstack([np.full(len(t), np.pi / 2), np.full(len(t), 100.0)]),
        path_lb=np.full(8, -np.inf),
        path_ub=np.full(8, np.inf),
        input_lb=np.zeros(4),
        input_ub=np.zeros(4),
    )
    xs = np.repeat(x_init[:, None], N + 1, axis=1)
    guess = dc.pack_guess(xs, np.repeat(xs[:, :N, None], degree, axis=2), np.zeros((4, N)), 1.0)
    sol = dc.solve(data, guess)
    assert sol.success
    return sol, x_init


def test_linearised_joint_oscillation_closed_form(params):
    """Small free oscillation: θ − θ0 = A e^{−ζωt} (cos ω_d t + ζ/√(1−ζ²) sin ω_d t) with
    ω_n² = K_joint / J_eff and 2 ζ ω_n = 2 k_v r² / J_eff."""
    sol, _ = free_oscillation(200, 3, 0.2, params)
    J = params.effective_inertia
    wn = np.sqrt(100.0 / J)
    zeta = params.viscous_damping * params.pulley_radius**2 / (J * wn)
    wd = wn * np.sqrt(1 - zeta**2)
    t = sol.times
    exact = (
        1e-3
        * np.exp(-zeta * wn * t)
        * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    )
    # the remaining difference is the gas's nonlinearity at 1 mrad (second order): < 1 %
    assert_allclose(sol.states[0] - np.pi / 2, exact, atol=1e-5)


@pytest.mark.parametrize("points,order", [("radau", 5), ("legendre", 6)])
def test_collocation_converges_at_its_order(params, points, order):
    """Against an independent integrator the error falls as h^(2d−1) (Radau) / h^(2d)
    (Legendre) at the interval ends; halving h must gain at least 2^(order − 1)."""
    model = JointModel()
    errors = []
    for N in (10, 20):
        sol, x_init = free_oscillation(N, 3, 0.1, params, points, amp=0.1)

        def rhs(t, x):
            return np.array(model.ode(x, np.zeros(4), [0.0], params.vector())).ravel()

        ref = solve_ivp(
            rhs, (0, 0.1), x_init, method="DOP853", rtol=1e-12, atol=1e-15, t_eval=sol.times
        )
        errors.append(np.max(np.abs(ref.y[0] - sol.states[0])))
    assert 2 ** (order - 1) < errors[0] / errors[1] < 2 ** (order + 1.5), errors


@pytest.mark.parametrize(("degree", "expected"), [(1, 0.632), (2, 0.975)])
def test_one_step_amplification_behind_the_nmpc_degree(degree, expected):
    """The NMPC's choice of Radau degree 2 (control/nmpc.py NmpcSettings): on the joint's
    fastest mode, 39 Hz at 277 N m/rad, with h = 5 ms (z = iωh, ωh = 1.22), one collocation
    step scales an undamped oscillation by |R(z)| — 0.632 for degree 1 (implicit Euler,
    1/√(1+(ωh)²)) and 0.975 for degree 2 (Radau IIA, (1 + z/3)/(1 − 2z/3 + z²/6)); the
    collocation equations Σ_r C[r, j] x_r = z x_j solved for x_1..x_d, end value Σ D[r] x_r."""
    C, D, _B = CollocationScheme("radau", degree).coefficients()
    z = 1j * 2 * np.pi * 39.0 * 5e-3
    M = C[1:, 1:].T - z * np.eye(degree)  # rows j: Σ_{r≥1} C[r, j] x_r − z x_j = −C[0, j] x_0
    xs = np.linalg.solve(M, -C[0, 1:])
    amplification = abs(D[0] + D[1:] @ xs)
    assert amplification == pytest.approx(expected, abs=1e-3)
    closed = 1 / abs(1 - z) if degree == 1 else abs((1 + z / 3) / (1 - 2 * z / 3 + z**2 / 6))
    assert amplification == pytest.approx(closed, rel=1e-12)
