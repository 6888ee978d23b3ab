"""The reference governor against closed forms and the model it stands for: the feasible set
without a load is Fig. 6's reachable range, a load narrows it where the model says the limits
are met, and the valves' rate limits are the model's dK/dt at full flow."""

from __future__ import annotations

import numpy as np
import pytest

from bmvsa_ocp.control.governor import (
    REFERENCE_FLOW_SHARE,
    STEP_PEAK,
    RateLimits,
    feasible_references,
)
from bmvsa_ocp.models import JointModel, equilibrium_state
from bmvsa_ocp.models.joint import OIL, deflected_state, stiffness_range
from bmvsa_ocp.params import JointParameters, Limits

P = JointParameters()
BOTTOM = P.with_values(hpa_volume=3e-4, gas_constant=450.0, piston_area=2.5e-4, pulley_radius=0.04)
VOLUMES = ("v11", "v12", "v21", "v22")


def test_without_a_load_the_set_is_the_reachable_range():
    """τ_b = 0 and no gas margin (dt = 0): K_lo, K_hi at every angle inside the stroke are
    Fig. 6's 17.30–276.8 N m/rad to the bisection's resolution (the cables at T_pre ≥ T_min
    need no co-contraction)."""
    feasible = feasible_references(P, Limits(), 0.0, 0.0)
    lo, hi = stiffness_range(P, Limits())
    inside = np.abs(feasible.theta - P.theta_mid) < 1.0
    np.testing.assert_allclose(feasible.stiffness_min[inside], lo, rtol=2e-3)
    np.testing.assert_allclose(feasible.stiffness_max[inside], hi, rtol=2e-3)
    assert feasible.stiffness_min[inside].min() >= lo * (1 - 1e-9)  # never outside


@pytest.mark.parametrize("params, tension_min, tau_b", [(P, 0.0, 0.5), (BOTTOM, 0.5, 0.3)])
def test_the_lower_bound_is_where_the_deflected_gas_meets_v_max(params, tension_min, tau_b):
    """At K_lo under ±τ_b (the swing's peak, STEP_PEAK τ_b) the joint built by the model's
    own equilibrium and deflection solvers keeps every gas volume ≤ v_max − q_max dt and
    both cables ≥ T_min, with the governor's co-contraction; 3 % below K_lo the same
    co-contraction cannot keep them (the bound is not conservative by more than that)."""
    dt = 5e-3
    lim = Limits(tension_min=tension_min).resolved(params)
    feasible = feasible_references(params, lim, tau_b, dt)
    theta = params.theta_mid
    k_lo, _ = feasible.bounds_at(theta)
    model = JointModel()
    out = model.output_function((*VOLUMES, "T1", "T2"))
    margin = lim.flow_max * dt
    r = params.pulley_radius

    def worst(stiffness):
        f_m = lim.tension_min - params.cable_pretension + STEP_PEAK * tau_b / (2 * r)
        x0 = equilibrium_state(params, theta, stiffness, mean_force=f_m)
        v_top, t_low = 0.0, np.inf
        for tau in (-STEP_PEAK * tau_b, STEP_PEAK * tau_b):
            x = deflected_state(params, x0, tau)
            y = np.array(out(x, np.zeros(4), [tau], params.vector())).ravel()
            v_top, t_low = max(v_top, y[:4].max()), min(t_low, y[4:].min())
        return v_top, t_low, x0[OIL]

    v_top, t_low, _ = worst(float(k_lo))
    assert v_top <= lim.gas_volume_max - margin + 1e-3 * margin
    assert t_low >= lim.tension_min - 0.05
    v_below, _, _ = worst(0.97 * float(k_lo))
    assert v_below > lim.gas_volume_max - margin


def test_the_stiffness_rate_is_the_models_dk_dt_at_full_flow():
    """All four valves at q into the symmetric joint at rest: dK_joint/dt from the model
    (finite difference in the oil) equals 2 K q / v(K), the governor's rate before its flow
    share; half the flow spent on the angle halves it."""
    q = Limits().flow_max
    rates = RateLimits(q, P.piston_area, P.pulley_radius, P.gas_constant)
    k_out = JointModel().output_function(("K_joint",))
    for stiffness in (25.0, 80.0, 250.0):
        x = equilibrium_state(P, P.theta_mid, stiffness)
        h = 1e-9
        x_plus = x.copy()
        x_plus[OIL] += q * h
        k0, k1 = (float(k_out(s, np.zeros(4), [0.0], P.vector())[0]) for s in (x, x_plus))
        model_rate = (k1 - k0) / h
        governor_rate = rates.stiffness_rate_max(stiffness, 0.0) / REFERENCE_FLOW_SHARE
        assert governor_rate == pytest.approx(model_rate, rel=1e-3)
        # the angle and the stiffness share the reference's flow: half of it on the angle
        # leaves half for the stiffness, all of it none
        half = rates.stiffness_rate_max(stiffness, 0.5 * rates.theta_rate_max())
        assert half == pytest.approx(0.5 * rates.stiffness_rate_max(stiffness, 0.0))
        assert rates.stiffness_rate_max(stiffness, rates.theta_rate_max()) == 0.0


def test_follow_moves_no_faster_than_the_rates_and_reaches_a_still_target():
    """A step of the stiffness reference is followed at the rate limit and then held; the
    angle moves at most the reference's share of q_max/(S r) per second."""
    rates = RateLimits(Limits().flow_max, P.piston_area, P.pulley_radius, P.gas_constant)
    times = np.arange(0, 4.0, 5e-3)
    theta = np.full(times.size, P.theta_mid + 0.3)
    stiffness = np.full(times.size, 120.0)
    th, k = rates.follow((P.theta_mid, 40.0), times, theta, stiffness)
    assert rates.theta_rate_max() == pytest.approx(
        REFERENCE_FLOW_SHARE * Limits().flow_max / (P.piston_area * P.pulley_radius)
    )
    assert np.all(np.abs(np.diff(th)) <= rates.theta_rate_max() * 5e-3 * (1 + 1e-12))
    allowed = rates.stiffness_rate_max(k[:-1], np.diff(th) / 5e-3) * 5e-3
    assert np.all(np.abs(np.diff(k)) <= allowed * (1 + 1e-9))
    assert th[-1] == pytest.approx(theta[-1]) and k[-1] == pytest.approx(120.0)


def test_a_design_that_cannot_carry_the_load_is_refused():
    """A moment the cables cannot carry within the gas limits leaves no reference: the
    NMPC refuses to start, saying which setting and what to change."""
    from bmvsa_ocp.control.nmpc import NmpcController, NmpcSettings
    from bmvsa_ocp.control.paper import JointReference
    from bmvsa_ocp.signals import make_signal

    feasible = feasible_references(P, Limits(), 60.0, 5e-3)
    assert feasible.empty
    ref = JointReference(make_signal(1.5), make_signal(50.0))
    with pytest.raises(ValueError, match="moment_bound"):
        NmpcController(ref, P, Limits(), NmpcSettings(moment_bound=60.0))
