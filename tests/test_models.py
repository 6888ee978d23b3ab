"""The symbolic models against closed forms, CasADi's own derivatives, energy and the paper."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from bmvsa_ocp.models import ActuatorModel, JointModel, equilibrium_state
from bmvsa_ocp.models.gas import gas_energy, gas_pressure
from bmvsa_ocp.models.joint import stiffness_range
from bmvsa_ocp.params import JointParameters, Limits
from reference_model import gas_volumes, joint_rhs


def random_state(rng, params: JointParameters) -> np.ndarray:
    """A joint state with every gas volume inside (0.3 v0, 0.95 v0)."""
    theta = params.theta_mid + rng.uniform(-0.3, 0.3)
    r, S, v0, x0 = params.pulley_radius, params.piston_area, params.hpa_volume, params.mid_stroke
    xs = (x0 + r * (theta - params.theta_mid), x0 - r * (theta - params.theta_mid))
    v = rng.uniform(0.3 * v0, 0.95 * v0, 4)
    va = [
        v0 - v[0] - S * (xs[0] - x0),
        v0 - v[1] + S * (xs[0] - x0),
        v0 - v[2] - S * (xs[1] - x0),
        v0 - v[3] + S * (xs[1] - x0),
    ]
    return np.array([theta, rng.uniform(-2, 2), *va])


def outputs(model, x, u=None, d=0.0, params=None):
    params = params or JointParameters()
    u = np.zeros(model.nu) if u is None else u
    y = np.array(model.outputs(x, u, [d], params.vector())).ravel()
    return dict(zip(model.output_names, y, strict=True))


# ----------------------------------------------------------------------------- one BMVSA
@pytest.mark.parametrize("law,n", [("isothermal", 1.0), ("polytropic", 1.3)])
def test_actuator_stiffness_is_minus_dF_dx(law, n, rng):
    """Eq. 4: K = −∂F/∂x, checked against CasADi's derivative of F."""
    model = ActuatorModel(law)
    params = JointParameters(polytropic_exponent=n)
    x = ca.SX.sym("x", 4)
    p = ca.DM(params.vector())
    y = model.outputs(x, ca.DM.zeros(2), 0, p)
    F, K = y[model.output_index("F")], y[model.output_index("K")]
    dF_dx = ca.Function("dF", [x], [ca.jacobian(F, x)[0]])
    K_fun = ca.Function("K", [x], [K])
    for _ in range(20):
        state = np.array([rng.uniform(0.02, 0.13), 0.0, *rng.uniform(-2e-5, 6e-5, 2)])
        assert_allclose(float(K_fun(state)), -float(dF_dx(state)), rtol=1e-10)


def test_actuator_stiffness_closed_form(actuator, params, rng):
    """Eq. 4 isothermal: K = C S² (1/v1² + 1/v2²)."""
    for _ in range(10):
        state = np.array([rng.uniform(0.02, 0.13), 0.1, *rng.uniform(-2e-5, 6e-5, 2)])
        y = outputs(actuator, state)
        C, S = params.gas_constant, params.piston_area
        assert_allclose(y["K"], C * S**2 * (1 / y["v1"] ** 2 + 1 / y["v2"] ** 2), rtol=1e-12)
        assert_allclose(y["F"], S * (C / y["v2"] - C / y["v1"]), rtol=1e-12)


def test_fig5_actuator_stiffness_range(actuator):
    """docs/physics.md#table-i-parameters / Fig. 5: one actuator spans 3802 N/m (va = 0) to 60835
    N/m (va = ¾ v0)."""
    v0 = JointParameters().hpa_volume
    k_low = outputs(actuator, np.array([0.075, 0, 0, 0]))["K"]
    k_high = outputs(actuator, np.array([0.075, 0, 0.75 * v0, 0.75 * v0]))["K"]
    assert k_low == pytest.approx(3802, abs=1)
    assert k_high == pytest.approx(60835, abs=1)


def test_fig6_joint_stiffness_range(joint, params):
    """Fig. 6: the joint spans 17.3–276.8 N m/rad with two actuators, 8.65–138.4 with one."""
    v0 = params.hpa_volume
    low = outputs(joint, np.array([np.pi / 2, 0, 0, 0, 0, 0]))
    high = outputs(joint, np.array([np.pi / 2, 0, *[0.75 * v0] * 4]))
    assert low["K_joint"] == pytest.approx(17.3, abs=0.05)
    assert high["K_joint"] == pytest.approx(276.8, abs=0.1)
    r2 = params.pulley_radius**2
    assert r2 * low["K1"] == pytest.approx(8.65, abs=0.01)
    assert r2 * high["K1"] == pytest.approx(138.4, abs=0.1)
    lo, hi = stiffness_range(params, Limits())
    assert (lo, hi) == pytest.approx((low["K_joint"], high["K_joint"]), rel=1e-12)


# ------------------------------------------------------------------------------- the joint
def test_joint_ode_matches_independent_implementation(joint, params, rng):
    for _ in range(20):
        x = random_state(rng, params)
        q = rng.uniform(-3e-5, 3e-5, 4)
        tau = rng.uniform(-1, 1)
        ours = np.array(joint.ode(x, q, [tau], params.vector())).ravel()
        assert_allclose(ours, joint_rhs(x, q, tau), rtol=1e-11, atol=1e-12)
        y = outputs(joint, x, q, tau)
        assert_allclose([y[f"v{c}"] for c in ("11", "12", "21", "22")], gas_volumes(x), rtol=1e-12)


def test_kinematics_eq17(joint, params, rng):
    for _ in range(10):
        x = random_state(rng, params)
        y = outputs(joint, x)
        assert y["x1"] + y["x2"] == pytest.approx(2 * params.mid_stroke, abs=1e-15)
        dx = params.pulley_radius * (x[0] - params.theta_mid)
        assert y["x1"] - params.mid_stroke == pytest.approx(dx, rel=1e-12)
        assert y["xd1"] == pytest.approx(params.pulley_radius * x[1], rel=1e-12)


def test_torque_eq18_and_joint_stiffness_eq19(joint, params, rng):
    """τ = r (F1 − F2), the pistons' pressure moment (eq. 18 is tau_cable = r (T1 − T2)), and
    K_joint = r² (K1 + K2) = −∂τ/∂θ (eq. 19)."""
    x = ca.SX.sym("x", 6)
    y = joint.outputs(x, ca.DM.zeros(4), 0, ca.DM(params.vector()))
    tau = y[joint.output_index("tau")]
    dtau = ca.Function("dtau", [x], [ca.jacobian(tau, x)[0]])
    r = params.pulley_radius
    for _ in range(10):
        state = random_state(rng, params)
        o = outputs(joint, state)
        assert o["tau"] == pytest.approx(r * (o["F1"] - o["F2"]), rel=1e-12)
        assert o["K_joint"] == pytest.approx(r**2 * (o["K1"] + o["K2"]), rel=1e-12)
        assert o["K_joint"] == pytest.approx(-float(dtau(state)), rel=1e-9)


def test_cable_tensions_balance_the_link(joint, params, rng):
    """Eq. 16 with the Lagrange dynamics: the massless link sees r (T1 − T2) + τ_ext = 0,
    and the tensions are T_pre + (F1 + F2)/2 ∓ τ_ext/(2r) (docs/physics.md#cable-pre-load)."""
    r = params.pulley_radius
    for _ in range(10):
        state = random_state(rng, params)
        tau_ext = rng.uniform(-1, 1)
        o = outputs(joint, state, d=tau_ext)
        assert r * (o["T1"] - o["T2"]) + tau_ext == pytest.approx(0, abs=1e-10)
        mean = params.cable_pretension + (o["F1"] + o["F2"]) / 2
        assert o["T1"] == pytest.approx(mean - tau_ext / (2 * r), rel=1e-9, abs=1e-9)


def test_preload_needed_for_half_newton_metre():
    """docs/physics.md#cable-pre-load: carrying 0.5 N m takes (F1 + F2)/2 ≥ 4.24 N of
    co-contraction."""
    p = JointParameters()
    assert 0.5 / (2 * p.pulley_radius) - p.cable_pretension == pytest.approx(4.24, abs=0.01)


def energy_rate_closed_form(o, x, q, tau_ext, params):
    """dE/dt = −2 k_v r² θ̇² + τ_ext θ̇ + Σ P_jc q_jc (oil pushed into an HPA does work on it)."""
    P = [o["P11"], o["P12"], o["P21"], o["P22"]]
    r, k_v = params.pulley_radius, params.viscous_damping
    return -2 * k_v * r**2 * x[1] ** 2 + tau_ext * x[1] + float(np.dot(P, q))


@pytest.mark.parametrize("law,n", [("isothermal", 1.0), ("polytropic", 1.25)])
def test_energy_balance(law, n, rng):
    """∇E · f equals the power balance at random states, flows and moments."""
    model = JointModel(law)
    params = JointParameters(polytropic_exponent=n)
    x, u, d = ca.SX.sym("x", 6), ca.SX.sym("u", 4), ca.SX.sym("d", 1)
    p = ca.DM(params.vector())
    E = model.outputs(x, u, d, p)[model.output_index("energy")]
    rate = ca.Function("rate", [x, u, d], [ca.jtimes(E, x, model.ode(x, u, d, p))])
    for _ in range(10):
        state = random_state(rng, params)
        q = rng.uniform(-3e-5, 3e-5, 4)
        tau = rng.uniform(-1, 1)
        o = outputs(model, state, q, tau, params)
        expected = energy_rate_closed_form(o, state, q, tau, params)
        assert float(rate(state, q, tau)) == pytest.approx(expected, rel=1e-8, abs=1e-9)


@pytest.mark.parametrize("law,n", [("isothermal", 1.0), ("polytropic", 1.4)])
def test_energy_conserved_without_flow_damping_or_load(law, n):
    """q = 0, k_v = 0, τ_ext = 0: ½ J θ̇² + Σ U(v) stays constant over 0.5 s of oscillation."""
    params = JointParameters(viscous_damping=0.0, polytropic_exponent=n)
    model = JointModel(law)
    x0 = equilibrium_state(params, np.pi / 2, 80.0, gas_law=law)
    x0[1] = 3.0  # kick
    p = params.vector()

    def rhs(t, x):
        return np.array(model.ode(x, np.zeros(4), [0.0], p)).ravel()

    sol = solve_ivp(rhs, (0, 0.5), x0, method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)
    t = np.linspace(0, 0.5, 200)
    energy = [outputs(model, sol.sol(ti), params=params)["energy"] for ti in t]
    kinetic0 = 0.5 * params.effective_inertia * 9.0
    assert np.ptp(energy) < 1e-8 * kinetic0 * 1e3
    assert np.ptp(sol.sol(t)[0]) > 0.02  # it did move


def test_polytropic_with_n_one_is_isothermal(rng):
    params = JointParameters()
    iso, poly = JointModel("isothermal"), JointModel("polytropic")
    for _ in range(5):
        x = random_state(rng, params)
        a = np.array(iso.outputs(x, np.zeros(4), [0.1], params.vector())).ravel()
        b = np.array(poly.outputs(x, np.zeros(4), [0.1], params.vector())).ravel()
        names = iso.output_names
        keep = [i for i, nm in enumerate(names) if nm != "energy"]  # U differs by a constant
        assert_allclose(a[keep], b[keep], rtol=1e-12, atol=1e-12)


def test_gas_energy_derivative_is_minus_pressure():
    v = ca.SX.sym("v")
    for law, n in (("isothermal", 1.0), ("polytropic", 1.3)):
        U = gas_energy(v, 300.0, 1.5e-4, n, law)
        dU = ca.Function("dU", [v], [ca.gradient(U, v)])
        for vol in (4e-5, 9e-5, 1.4e-4):
            assert float(dU(vol)) == pytest.approx(-gas_pressure(vol, 300.0, 1.5e-4, n, law))


@pytest.mark.parametrize("law,n", [("isothermal", 1.0), ("polytropic", 1.3)])
def test_equilibrium_state_has_the_requested_stiffness_and_rest(law, n):
    params = JointParameters(polytropic_exponent=n)
    model = JointModel(law)
    for theta, k, preload, tau in ((1.2, 40.0, 0.0, 0.0), (1.9, 150.0, 5.0, 0.5)):
        x = equilibrium_state(params, theta, k, preload, tau, law)
        o = outputs(model, x, d=tau, params=params)
        assert o["K_joint"] == pytest.approx(k, rel=1e-8)
        assert o["omega_dot"] == pytest.approx(0, abs=1e-6)
        assert (o["F1"] + o["F2"]) / 2 == pytest.approx(preload, abs=1e-6)
        assert o["K1"] == pytest.approx(o["K2"], rel=1e-8)
