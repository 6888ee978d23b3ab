"""Four physics fixes from review, each pinned by a test that failed before it:

1. the momentum observer balances gravity (τ_g) as the model does;
2. the closed-form chamber volumes reject a force the stiffness cannot carry (K C ≤ F²);
3. the exact controller's mean-pressure target is saturated at the precharge pressure;
4. `tau_cable` = r (T1 − T2) is eq. 18; `tau` = r (F1 − F2) is the pistons' pressure moment.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bmvsa_ocp.control.base import Measurement
from bmvsa_ocp.control.observer import MomentObserver
from bmvsa_ocp.control.paper import JointReference, PaperController
from bmvsa_ocp.models import JointModel, equilibrium_state
from bmvsa_ocp.models.joint import _chamber_volumes_isothermal
from bmvsa_ocp.params import JointParameters
from bmvsa_ocp.sim.closed_loop import Plant, PlantSettings
from bmvsa_ocp.sim.scenario import load_simulation
from bmvsa_ocp.spec import SpecError

GRAVITY_PARAMS = JointParameters(link_mass=0.5)
PRESSURES = ("P11", "P12", "P21", "P22")


def _pressures(model, params, x, tau_ext=0.0) -> np.ndarray:
    y = model.output_function(PRESSURES)(x, np.zeros(4), [tau_ext], params.vector())
    return np.array(y).ravel()


# ------------------------------------------------------------- 1. observer with gravity
def test_observer_sees_no_moment_in_a_gravity_equilibrium():
    """Held still where the springs balance the link's weight (τ_ext = 0), the estimate stays
    0; without τ_g in the observer it converged to −τ_g = m_l g l_c cos θ (0.13 N m here)."""
    p, theta, dt = GRAVITY_PARAMS, 1.2, 1e-3
    x = equilibrium_state(p, theta, 50.0)
    pressures = _pressures(JointModel(), p, x)
    observer = MomentObserver(p, dt)
    estimates = [observer.update(Measurement(k * dt, theta, 0.0, pressures)) for k in range(1000)]
    weight_moment = p.link_mass * p.gravity * p.link_com_distance * math.cos(theta)
    assert weight_moment > 0.1  # the test would see the missing gravity
    assert np.max(np.abs(estimates)) < 1e-6


def test_observer_converges_to_a_constant_moment_with_gravity():
    """The plant (oil held) deflected by a constant τ_ext from its gravity equilibrium: the
    estimate converges to τ_ext (the residual is the 1 ms rectangle rule on the joint's
    oscillation, ≈ 5e-3 N m; the missing gravity moment was 0.13 N m)."""
    p, dt, tau_ext = GRAVITY_PARAMS, 1e-3, 0.3
    x = equilibrium_state(p, 1.2, 50.0)
    plant, model = Plant(PlantSettings(p), dt), JointModel()
    observer = MomentObserver(p, dt)
    held, estimates = np.zeros(4), []
    for k in range(2000):
        m = Measurement(k * dt, x[0], x[1], _pressures(model, p, x, tau_ext))
        estimates.append(observer.update(m))
        x = plant.advance(x, held, lambda t: np.full_like(t, tau_ext), k * dt)
    late = np.array(estimates[1000:])
    assert abs(x[0] - 1.2) > 1e-3  # the link did move
    assert np.max(np.abs(late - tau_ext)) < 0.02
    assert abs(np.mean(late) - tau_ext) < 2e-3


# ------------------------------------------------------------- 2. chamber volumes
def test_chamber_volumes_reject_a_force_the_stiffness_cannot_carry():
    """F = 1300 N with K = 5000 N/m (Table I, C = 300 Pa m³): K C = 1.5e6 < F² = 1.69e6, so
    one gas volume would be negative; it used to be returned."""
    p = JointParameters()
    with pytest.raises(ValueError, match=r"K·C must exceed F²"):
        _chamber_volumes_isothermal(1300.0, 5000.0, p)
    k_joint = 5000.0 * 2 * p.pulley_radius**2  # K_j = K_joint / (2 r²)
    with pytest.raises(ValueError, match=r"sqrt\(K C\)"):
        equilibrium_state(p, p.theta_mid, k_joint, mean_force=1300.0)


@pytest.mark.parametrize("force", [300.0, -300.0, 0.0, 1200.0])
def test_chamber_volumes_reproduce_force_and_stiffness(force):
    p = JointParameters()
    S, C, k = p.piston_area, p.gas_constant, 5000.0
    v1, v2 = _chamber_volumes_isothermal(force, k, p)
    assert v1 > 0 and v2 > 0
    assert S * C * (1 / v2 - 1 / v1) == pytest.approx(force, rel=1e-9, abs=1e-9)
    assert C * S**2 * (1 / v1**2 + 1 / v2**2) == pytest.approx(k, rel=1e-9)


def test_scenario_with_an_impossible_preload_says_why(tmp_path):
    """sim/scenario.py turns the ValueError into a SpecError at scenario.initial."""
    p = JointParameters()
    k_joint = 5000.0 * 2 * p.pulley_radius**2
    path = tmp_path / "sim.yaml"
    path.write_text(
        "name: impossible_preload\n"
        "model: {parameters: lugo2019}\n"
        "scenario:\n"
        "  duration: 0.01\n"
        "  theta_ref: 1.5707963267948966\n"
        f"  stiffness_ref: {k_joint!r}\n"
        "  initial: {preload_force: 1300.0}\n"
        "controllers:\n"
        "  - {name: exact, type: exact, sample_time: 0.001}\n",
        encoding="utf-8",
    )
    with pytest.raises(SpecError) as info:
        load_simulation(path)
    assert info.value.path == "scenario.initial"
    assert "K·C must exceed F²" in info.value.message


# ------------------------------------------------------------- 3. exact mean-pressure target
def _exact_controller() -> PaperController:
    def const(value):
        return lambda t: np.full(np.shape(t), value, dtype=float)

    ref = JointReference(theta=const(math.pi / 2), stiffness=const(50.0))
    return PaperController(ref, variant="exact")


def _exact_call(force, force_rate, k_ref, kd_ref):
    p = JointParameters()
    P = p.precharge_pressure
    # gauges and piston state are not used by the target: any valid values
    return _exact_controller()._exact_inputs(
        P, P, p.mid_stroke, 0.0, force, force_rate, k_ref, kd_ref
    )


@pytest.mark.parametrize(
    "force,k_ref",
    [
        (2000.0, 5000.0),  # F*² = 4e6 > 2 K* C = 3e6: the formula has no solution at all
        (-2000.0, 5000.0),
        (100.0, 3810.0),  # near the lowest stiffness: the formula would put P1 below P0
    ],
)
def test_exact_mean_pressure_saturates_at_the_precharge(force, k_ref):
    p = JointParameters()
    S, C, P0 = p.piston_area, p.gas_constant, p.precharge_pressure
    dp, dpd = force / S, 40.0 / S
    out = _exact_call(force, 40.0, k_ref, 7.0)
    assert out[6] == pytest.approx(abs(dp) / 2 + P0, rel=1e-12)
    assert out[6] > 1e6  # not the old 1 Pa floor
    assert out[7] == pytest.approx(np.sign(dp) * dpd / 2, rel=1e-12)
    # the lower chamber is at P0 (gas volume v0); the stiffness obtained is above K*
    lower, upper = out[6] - abs(dp) / 2, out[6] + abs(dp) / 2
    assert lower == pytest.approx(P0, rel=1e-12)
    assert S**2 / C * (lower**2 + upper**2) > k_ref


def test_exact_mean_pressure_formula_branch():
    """An ordinary target: P̄² = K* C/(2 S²) − (u*/S)²/4 and its time derivative."""
    p = JointParameters()
    S, C, P0 = p.piston_area, p.gas_constant, p.precharge_pressure
    force, force_rate, k_ref, kd_ref = 100.0, 40.0, 20000.0, 700.0
    dp, dpd = force / S, force_rate / S
    expected = math.sqrt(k_ref * C / (2 * S**2) - dp**2 / 4)
    assert expected > abs(dp) / 2 + P0
    out = _exact_call(force, force_rate, k_ref, kd_ref)
    assert out[6] == pytest.approx(expected, rel=1e-12)
    rate = (kd_ref * C / (2 * S**2) - dp * dpd / 2) / (2 * expected)
    assert out[7] == pytest.approx(rate, rel=1e-12)


# ------------------------------------------------------------- 4. tau and tau_cable
def test_tau_cable_is_eq18_and_balances_the_link(rng):
    p = JointParameters(link_inertia=0.01, link_mass=0.5)
    model = JointModel()
    r, k_v, m = p.pulley_radius, p.viscous_damping, p.piston_mass
    for _ in range(5):
        x = equilibrium_state(p, rng.uniform(1.2, 1.9), rng.uniform(30.0, 80.0))
        x[1] = rng.uniform(-2.0, 2.0)
        x[2:] += rng.uniform(-2e-6, 2e-6, 4)  # off equilibrium: θ̈ ≠ 0
        tau_ext = rng.uniform(-0.5, 0.5)
        y = np.array(model.outputs(x, np.zeros(4), [tau_ext], p.vector())).ravel()
        o = dict(zip(model.output_names, y, strict=True))
        acc, omega = o["omega_dot"], x[1]
        assert abs(acc) > 1.0 and abs(omega) > 1e-3
        assert o["tau_cable"] == pytest.approx(r * (o["T1"] - o["T2"]), rel=1e-12, abs=1e-12)
        balance = o["tau_cable"] + tau_ext + o["tau_gravity"]
        assert p.link_inertia * acc == pytest.approx(balance, rel=1e-9, abs=1e-12)
        assert o["tau"] == pytest.approx(r * (o["F1"] - o["F2"]), rel=1e-12)
        gap = 2 * k_v * r**2 * omega + 2 * m * r**2 * acc
        assert o["tau"] - o["tau_cable"] == pytest.approx(gap, rel=1e-9, abs=1e-12)


def test_tau_cable_is_a_table_column_with_a_unit():
    from bmvsa_ocp.models.joint import TABLE_OUTPUTS, joint_model
    from bmvsa_ocp.ocp.result import column_units

    assert TABLE_OUTPUTS[TABLE_OUTPUTS.index("tau") + 1] == "tau_cable"
    assert column_units(joint_model())["tau_cable"] == "N m"
