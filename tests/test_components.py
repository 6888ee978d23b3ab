"""The physics components (`models/components`) against closed forms: orifice flow and its
inverse, the spool lag, the thermal gas (adiabatic and isothermal limits, γ × K fast), seal
friction's breakaway, the hose's mass and damping, elastic pull-only cables in series, the
supply- and bladder-bounded stiffness range and the model card, the energy balance of the full
model, and the re-simulation check over every state the components add."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from bmvsa_ocp import info, verify
from bmvsa_ocp.models.components import ModelComponents, thermal
from bmvsa_ocp.models.components import valve as valve_mod
from bmvsa_ocp.models.components.line import HoseLine
from bmvsa_ocp.models.joint import (
    equilibrium_state,
    joint_model,
    rest_state,
    static_moment,
    stiffness_range,
)
from bmvsa_ocp.params import JointParameters, Limits

TABLE_I = JointParameters()
#: Elastic cables separate the link from the pistons: the link needs an inertia of its own.
ELASTIC = JointParameters(link_inertia=2e-3)
R_PULLEY, S_PISTON = TABLE_I.pulley_radius, TABLE_I.piston_area
C_GAS, V0 = TABLE_I.gas_constant, TABLE_I.hpa_volume
GAMMA, T_WALL = thermal.HEAT_CAPACITY_RATIO, thermal.WALL_TEMPERATURE
P_CR = valve_mod.LAMINAR_PRESSURE_DROP
ORIFICE = {
    "type": "orifice",
    "supply_pressure": 6e6,
    "tank_pressure": 0.0,
    "rated_flow": 3.3e-5,
    "rated_pressure_drop": 3.5e6,
}
K_V = 3.3e-5 / math.sqrt(3.5e6)  # q_rated / √Δp_rated
K_CABLE = 5e4  # N/m: soft enough that the series stiffness differs from the gas spring's
CHAMBERS = ("11", "12", "21", "22")
#: The full model of tests 8 and 9: every component at once.
FULL = ModelComponents(
    gas_law="thermal",
    thermal_time_constant=0.05,
    valve={**ORIFICE, "bandwidth": 30.0},
    friction={"coulomb": 10.0, "stribeck": 15.0, "viscous": 5.0},
    line={"length": 1.0, "diameter": 0.006},
    cable={"stiffness": K_CABLE},
)
#: ELASTIC with the full model's τ_th (an entry of the parameter vector).
FULL_PARAMS = FULL.into_parameters(ELASTIC)


def _simulate(model, x0, u, d, times, params, rtol=1e-10):
    """States at `times` (t0 = 0 first, x0 prepended) under constant u and d (CVODES)."""
    x = ca.SX.sym("x", model.nx)
    ode = model.ode(x, ca.DM(u), ca.DM(d), ca.DM(params.vector()))
    opts = {"abstol": 1e-13, "reltol": rtol}
    f = ca.integrator("f", "cvodes", {"x": x, "ode": ode}, 0.0, list(times[1:]), opts)
    return np.hstack([np.reshape(x0, (-1, 1)), np.array(f(x0=x0)["xf"])])


def _outputs(model, x, u, d, params) -> dict[str, float]:
    y = np.array(model.outputs(x, u, d, params.vector())).ravel()
    return dict(zip(model.output_names, y, strict=True))


def _rates(model, x, u, d, params) -> dict[str, float]:
    xdot = np.array(model.ode(x, u, d, params.vector())).ravel()
    return dict(zip(model.state_names, xdot, strict=True))


def _series(k_gas, k_cable=K_CABLE):
    return k_gas * k_cable / (k_gas + k_cable)


# ---------------------------------------------------------------- 1. orifice flow
@pytest.mark.parametrize("tank", [0.0, 5e5])
def test_orifice_flow_is_kv_u_root_of_the_pressure_drop(tank):
    """q = K_v u √(P_s − P) for u > 0, K_v u √(P − P_t) for u < 0; the laminar smoothing
    √Δp (1 + (p_cr/Δp)²)^(−¼) is below (p_cr/Δp)²/4 relative (≤ 1e-4 at Δp ≥ 1 MPa)."""
    v = ModelComponents(valve={**ORIFICE, "tank_pressure": tank}).orifice
    assert v.flow_coefficient == pytest.approx(K_V, rel=1e-14)
    for u in (1.0, 0.5, 0.05, -0.05, -0.3, -1.0):
        for P in (1.5e6, 2e6, 3e6, 4.5e6, 5e6):
            drop = 6e6 - P if u > 0 else P - tank
            exact = K_V * u * math.sqrt(drop)
            q = float(valve_mod.flow(v, u, P))
            assert abs(q / exact - 1) <= (P_CR / drop) ** 2 / 4 * (1 + 1e-6) + 1e-12, (u, P)
            assert q / exact - 1 == pytest.approx(-((P_CR / drop) ** 2) / 4, rel=1e-2, abs=1e-12)
    assert float(valve_mod.flow(v, 0.0, 3e6)) == 0.0  # exactly no flow, either side
    assert float(valve_mod.flow(v, 0.0, 7e6)) == 0.0
    # above the supply pressure an open supply side passes flow back (out of the line)
    q_back = float(valve_mod.flow(v, 0.5, 6.5e6))
    assert q_back < 0
    assert q_back == pytest.approx(-K_V * 0.5 * math.sqrt(0.5e6), rel=1e-3)
    assert v.flow_max == pytest.approx(K_V * math.sqrt(6e6 - tank), rel=1e-14)


def test_spool_for_flow_inverts_flow_with_a_deadband():
    """flow(spool_for_flow(q, P), P) = q within the smoothing of the deadband corners
    (≈ ε²/(2 o²) for an opening o, ε = 1e-3) and of the laminar region; the spool command
    starts at the deadband; inside the deadband the valve is closed."""
    d = 0.1
    v = ModelComponents(valve={**ORIFICE, "deadband": d}).orifice
    q = np.array([1e-5, -2e-5, 5e-6, -1e-6, 2e-5, 3.5e-5, -3e-5])
    P = np.array([2e6, 3e6, 4e6, 1e6, 2.5e6, 2e6, 4e6])
    u = valve_mod.spool_for_flow(v, q, P)
    assert np.all(np.abs(u) > d) and np.all(np.abs(u) <= 1) and np.all(np.sign(u) == np.sign(q))
    drop = np.where(q > 0, 6e6 - P, P)
    opening = (np.abs(u) - d) / (1 - d)
    assert opening == pytest.approx(np.abs(q) / (K_V * np.sqrt(drop)), rel=1e-12)
    back = np.array([float(valve_mod.flow(v, ui, Pi)) for ui, Pi in zip(u, P, strict=True)])
    eps = valve_mod.SPOOL_SMOOTHING
    tol = eps**2 / (2 * (np.abs(u) - d) ** 2) + (P_CR / drop) ** 2 / 4
    assert np.all(np.abs(back / q - 1) <= tol), back / q - 1
    assert np.max(np.abs(back / q - 1)) > 0  # (the smoothing is really there)
    for closed in (0.0, 0.05, -0.09):  # within the overlap only the corners' smoothing leaks,
        leak = eps**2 / (4 * (d - abs(closed))) / (1 - d)  # an opening ε²/(4 (d − |u|))
        q_full = K_V * math.sqrt(3e6)
        assert abs(float(valve_mod.flow(v, closed, 3e6))) <= leak * q_full * (1 + 1e-6)
    assert valve_mod.spool_for_flow(v, 0.0, 3e6) == 0.0
    assert valve_mod.spool_for_flow(v, 2 * v.flow_max, 3e6) == 1.0  # clipped to the travel
    assert valve_mod.spool_for_flow(v, -2 * v.flow_max, 3e6) == -1.0


def test_joint_flows_are_the_orifice_law_at_the_chamber_pressures():
    """The orifice joint's outputs q_jc are K_v u √(P_s − P_jc) / K_v u √(P_jc − P_t) at the
    chambers' own pressures, and the oil volumes grow at exactly those flows; a driver's
    spool_for_flow commands give the wanted flows."""
    c = ModelComponents(valve=ORIFICE)
    model = joint_model(c)
    assert model.input_names == tuple(f"spool_cmd{k}" for k in CHAMBERS)
    x = equilibrium_state(TABLE_I, TABLE_I.theta_mid, 60.0, 30.0, 0.4, c)
    u = np.array([0.3, -0.2, 0.7, -0.9])
    y = _outputs(model, x, u, 0.4, TABLE_I)
    rates = _rates(model, x, u, 0.4, TABLE_I)
    pressures = [y[f"P{k}"] for k in CHAMBERS]
    assert len(set(np.round(pressures, 3))) == 4  # four different chamber pressures
    for i, k in enumerate(CHAMBERS):
        drop = 6e6 - pressures[i] if u[i] > 0 else pressures[i]
        exact = K_V * u[i] * math.sqrt(drop)
        assert y[f"q{k}"] == pytest.approx(exact, rel=(P_CR / drop) ** 2 / 4 + 1e-12)
        assert rates[f"va{k}"] == y[f"q{k}"]
    wanted = np.array([1e-5, -5e-6, 2e-5, -1.5e-5])
    u_drv = valve_mod.spool_for_flow(c.orifice, wanted, np.array(pressures))
    y = _outputs(model, x, u_drv, 0.4, TABLE_I)
    drops = np.where(wanted > 0, 6e6 - np.array(pressures), np.array(pressures))
    assert np.all(np.abs(u_drv) < 1)  # not clipped
    assert [y[f"q{k}"] for k in CHAMBERS] == pytest.approx(wanted, rel=(P_CR / drops.min()) ** 2)


# ---------------------------------------------------------------- 2. spool lag
def test_spool_step_response_is_first_order_with_the_bandwidth():
    """τ_v u̇ = u_cmd − u, τ_v = 1/(2π f): a step from 0 gives u_cmd (1 − exp(−t/τ_v)),
    63.2 % at t = τ_v; the flow follows the spool, not the command."""
    f_bw = 20.0
    c = ModelComponents(valve={**ORIFICE, "bandwidth": f_bw})
    model = joint_model(c)
    tau_v = 1 / (2 * math.pi * f_bw)
    assert c.orifice.time_constant == pytest.approx(tau_v, rel=1e-14)
    assert model.state_names[-4:] == tuple(f"spool{k}" for k in CHAMBERS)
    x0 = equilibrium_state(TABLE_I, TABLE_I.theta_mid, 60.0, 0.0, 0.0, c)
    assert np.all(x0[-4:] == 0)
    cmd = np.array([0.5, 0.25, -0.5, 1.0])
    times = np.array([0.0, 0.5, 1.0, 2.0, 5.0]) * tau_v
    X = _simulate(model, x0, cmd, 0.0, times, TABLE_I)
    spools = X[-4:]
    expected = cmd[:, None] * (1 - np.exp(-times[None, :] / tau_v))
    assert spools == pytest.approx(expected, rel=1e-7, abs=1e-10)
    assert spools[0, 2] / 0.5 == pytest.approx(1 - math.exp(-1), rel=1e-7)  # 63.2 % at τ
    assert spools[0, 2] / 0.5 == pytest.approx(0.632, abs=5e-4)
    y = _outputs(model, X[:, 2], cmd, 0.0, TABLE_I)
    assert y["q11"] == pytest.approx(
        K_V * spools[0, 2] * math.sqrt(6e6 - y["P11"]), rel=(P_CR / (6e6 - y["P11"])) ** 2
    )


# ---------------------------------------------------------------- 3. thermal gas
@pytest.mark.parametrize(
    ("time_constant", "law"), [(1e4, "adiabatic"), (1e-5, "isothermal")], ids=["slow", "fast"]
)
def test_thermal_chamber_limits(time_constant, law):
    """A chamber compressed from v0 to v0/2 in 10 ms: with τ_th ≫ 10 ms the pressure is the
    adiabatic P0 (v0/v)^1.4, with τ_th ≪ 10 ms the isothermal C/v (the quasi-steady offset
    T − T_w ≈ (γ − 1) T |v̇/v| τ_th is 4e-4 relative here)."""
    duration = 0.01

    def volume(t):
        return V0 * (1 - 0.5 * t / duration)

    def rhs(t, T):
        return [thermal.temperature_rate(volume(t), -0.5 * V0 / duration, T[0], time_constant)]

    t = np.linspace(0.0, duration, 11)
    sol = solve_ivp(rhs, (0, duration), [T_WALL], "Radau", t_eval=t, rtol=1e-10, atol=1e-10)
    assert sol.success
    pressure = thermal.pressure(volume(t), sol.y[0], C_GAS)
    closed = C_GAS / V0 * (V0 / volume(t)) ** GAMMA if law == "adiabatic" else C_GAS / volume(t)
    assert pressure == pytest.approx(closed, rel=1e-3)
    assert pressure[-1] / (C_GAS / V0) == pytest.approx(
        2**GAMMA if law == "adiabatic" else 2, rel=1e-3
    )


def _thermal(time_constant, **more):
    return ModelComponents(gas_law="thermal", thermal_time_constant=time_constant, **more)


def test_thermal_joint_at_rest_and_its_fast_stiffness():
    """At rest the gas is at wall temperature and stays there; the fast (adiabatic) stiffness
    −dτ/dθ, temperatures moved along T v^0.4 = const, is γ K_joint = K_joint_fast, the slow one
    (temperatures at the wall) K_joint."""
    c = _thermal(0.5)
    params = c.into_parameters(TABLE_I)  # τ_th is an entry of the parameter vector
    model = joint_model(c)
    x = equilibrium_state(TABLE_I, TABLE_I.theta_mid + 0.1, 60.0, 15.0, 0.3, c)
    temps = [model.state_index(f"Tg{k}") for k in CHAMBERS]
    assert np.all(x[temps] == T_WALL)
    rates = np.array(model.ode(x, np.zeros(4), 0.3, params.vector())).ravel()
    assert np.all(rates[temps] == 0.0)
    assert np.max(np.abs(rates / model.state_scale)) < 1e-9
    y0 = _outputs(model, x, np.zeros(4), 0.3, params)
    assert y0["K_joint"] == pytest.approx(60.0, rel=1e-9)
    assert y0["K_joint_fast"] == pytest.approx(GAMMA * 60.0, rel=1e-9)
    v_rest = np.array([y0[f"v{k}"] for k in CHAMBERS])

    def moment(theta, adiabatic):
        xs = x.copy()
        xs[0] = theta
        if adiabatic:
            y = _outputs(model, xs, np.zeros(4), 0.3, params)
            v = np.array([y[f"v{k}"] for k in CHAMBERS])
            xs[temps] = T_WALL * (v_rest / v) ** (GAMMA - 1)
        return _outputs(model, xs, np.zeros(4), 0.3, params)["tau"]

    h = 1e-6
    for adiabatic, k in ((True, y0["K_joint_fast"]), (False, y0["K_joint"])):
        fd = -(moment(x[0] + h, adiabatic) - moment(x[0] - h, adiabatic)) / (2 * h)
        assert fd == pytest.approx(k, rel=1e-6)


@pytest.mark.parametrize(
    ("time_constant", "gain"), [(1e4, GAMMA), (1e-5, 1.0)], ids=["adiabatic", "isothermal"]
)
def test_thermal_joint_oscillates_at_the_fast_or_slow_stiffness(time_constant, gain):
    """A small free oscillation of the rigid joint, oil held: ω = √(γ K/J_eff) when the gas
    cannot exchange heat within a period, √(K/J_eff) when it exchanges it at once."""
    c = _thermal(time_constant)
    params = c.into_parameters(TABLE_I)
    model = joint_model(c)
    x0 = equilibrium_state(TABLE_I, TABLE_I.theta_mid, 60.0, 0.0, 0.0, c)
    x0[0] += 1e-3
    t = np.linspace(0.0, 0.2, 4001)
    omega = _simulate(model, x0, np.zeros(4), 0.0, t, params)[1]
    up = np.where((omega[:-1] < 0) & (omega[1:] >= 0))[0]
    crossings = t[up] - omega[up] * (t[up + 1] - t[up]) / (omega[up + 1] - omega[up])
    assert len(crossings) >= 3
    measured = 2 * math.pi / np.mean(np.diff(crossings))
    assert measured == pytest.approx(math.sqrt(gain * 60.0 / TABLE_I.effective_inertia), rel=1e-4)


def _settled_moment(model, x_rest, theta, params, adiabatic):
    """τ_cable at angle θ, oil held, pistons settled on their cables (no piston acceleration),
    the gas at wall temperature or moved adiabatically from the rest state."""
    pistons = [model.state_index(n) for n in ("x1", "x2")]
    temps = [model.state_index(f"Tg{k}") for k in CHAMBERS]
    u = np.zeros(4)
    y_rest = _outputs(model, x_rest, u, 0.0, params)
    v_rest = np.array([y_rest[f"v{k}"] for k in CHAMBERS])

    def state(pos):
        xs = x_rest.copy()
        xs[0], xs[pistons] = theta, pos
        if adiabatic:
            y = _outputs(model, xs, u, 0.0, params)
            v = np.array([y[f"v{k}"] for k in CHAMBERS])
            xs[temps] = T_WALL * (v_rest / v) ** (GAMMA - 1)
        return xs

    def piston_accelerations(pos):
        r = _rates(model, state(pos), u, 0.0, params)
        return [r["xd1"], r["xd2"]]

    pos = fsolve(piston_accelerations, x_rest[pistons], xtol=1e-12)
    return _outputs(model, state(pos), u, 0.0, params)["tau_cable"]


def test_fast_stiffness_with_elastic_cables_is_the_series_of_gamma_k():
    """With elastic cables the pistons settle on the cables: the slow stiffness is
    r² Σ K_j k_c/(K_j + k_c) (= K_joint), the fast one r² Σ γK_j k_c/(γK_j + k_c) — the cable
    is in series with the *adiabatic* gas spring, which is not γ × the series stiffness."""
    c = _thermal(1e4, cable={"stiffness": K_CABLE})
    params = c.into_parameters(ELASTIC)
    model = joint_model(c)
    x = equilibrium_state(ELASTIC, ELASTIC.theta_mid, 60.0, 20.0, 0.0, c)
    y = _outputs(model, x, np.zeros(4), 0.0, params)
    k_gas = (y["K1"], y["K2"])
    slow = R_PULLEY**2 * sum(_series(k) for k in k_gas)
    fast = R_PULLEY**2 * sum(_series(GAMMA * k) for k in k_gas)
    h = 1e-5
    for adiabatic, k in ((False, slow), (True, fast)):
        up = _settled_moment(model, x, x[0] + h, params, adiabatic)
        down = _settled_moment(model, x, x[0] - h, params, adiabatic)
        assert -(up - down) / (2 * h) == pytest.approx(k, rel=1e-6)
    assert y["K_joint"] == pytest.approx(slow, rel=1e-9)
    assert slow == pytest.approx(60.0, rel=1e-9)
    assert fast == pytest.approx(75.985, rel=1e-4)  # not γ × 60 = 84


def _thermal_on_cables():
    c = _thermal(1e4, cable={"stiffness": K_CABLE})
    x = equilibrium_state(ELASTIC, ELASTIC.theta_mid, 60.0, 20.0, 0.0, c)
    return c, _outputs(joint_model(c), x, np.zeros(4), 0.0, c.into_parameters(ELASTIC))


def test_k_joint_fast_output_includes_the_cables():
    """The model's K_joint_fast with elastic cables: the cable in series with the adiabatic
    gas spring (the physics: the test above)."""
    _, y = _thermal_on_cables()
    fast = R_PULLEY**2 * sum(_series(GAMMA * y[k]) for k in ("K1", "K2"))
    assert y["K_joint_fast"] == pytest.approx(fast, rel=1e-9)


def test_card_fast_range_includes_the_cables():
    """The card's fast range with elastic cables: 2 r² series(γ K_j(v), k_c) at v0 and v0/4."""
    c, _ = _thermal_on_cables()
    card_fast = info.card(ELASTIC, Limits(), c)["stiffness_range_fast"]
    k_gas = 2 * C_GAS * S_PISTON**2 / np.array([V0, V0 / 4]) ** 2
    expected = 2 * R_PULLEY**2 * _series(GAMMA * k_gas)
    assert (card_fast["min"], card_fast["max"]) == pytest.approx(tuple(expected), rel=1e-9)


# ---------------------------------------------------------------- 4. seal friction
FRICTION = {"coulomb": 20.0, "stribeck": 30.0, "smoothing_velocity": 1e-5}


def _step_response(components, tau_ext, duration=0.2, n=2001):
    model = joint_model(components)
    x0 = equilibrium_state(TABLE_I, TABLE_I.theta_mid, 60.0, 0.0, 0.0, components)
    t = np.linspace(0.0, duration, n)
    X = _simulate(model, x0, np.zeros(4), tau_ext, t, TABLE_I)
    return t, X[0] - x0[0], X[1]


@pytest.mark.parametrize("fraction", [0.5, 0.9])
def test_friction_holds_the_link_below_breakaway(fraction):
    """τ_ext below the breakaway moment 2 r F_s on a 60 N m/rad joint at rest (0.9 of it is
    above the Coulomb moment 2 r F_c: only the Stribeck peak holds it): without friction the
    link swings to ≈ 2 τ/K; with seal friction it stays — it creeps at most at the smooth
    law's velocity r ω = ε atanh(τ/(2 r F_s)) (1.2e-4 and 3.1e-4 rad/s) and moves < 1 % of
    τ/K in 0.2 s."""
    tau_s = 2 * R_PULLEY * FRICTION["stribeck"]
    tau = fraction * tau_s
    _, theta_free, _ = _step_response(ModelComponents(), tau)
    assert theta_free.max() == pytest.approx(2 * tau / 60.0, rel=1e-2)
    _, theta, omega = _step_response(ModelComponents(friction=FRICTION), tau)
    creep = FRICTION["smoothing_velocity"] / R_PULLEY * math.atanh(tau / tau_s)
    assert creep < 4e-4
    assert np.max(np.abs(omega)) <= creep * (1 + 1e-6)
    assert np.max(np.abs(omega)) > 0.9 * creep  # it does creep at that velocity
    assert np.max(np.abs(theta)) < 0.01 * tau / 60.0


def test_friction_breaks_away_above_and_sticks_at_the_first_stop():
    """τ_ext = 1.5 · 2 r F_s: the link breaks away, slides against the Coulomb moment
    τ_c = 2 r F_c, and first stops at 2 (τ − τ_c)/K (energy: the spring stores what the
    moment did beyond friction). There |τ − K θ| < 2 r F_s, so it sticks."""
    tau_s, tau_c = 2 * R_PULLEY * FRICTION["stribeck"], 2 * R_PULLEY * FRICTION["coulomb"]
    tau = 1.5 * tau_s
    t, theta, omega = _step_response(ModelComponents(friction=FRICTION), tau, duration=0.2)
    first_stop = np.argmax(omega[1:] < 0) + 1
    assert 0.02 < t[first_stop] < 0.035  # half a period of √(K/J_eff) = 115 rad/s: 27 ms
    stop = theta[: first_stop + 1].max()
    assert stop == pytest.approx(2 * (tau - tau_c) / 60.0, rel=1e-2)
    assert abs(tau - 60.0 * stop) < tau_s
    assert abs(theta[-1] - stop) < 1e-3 * stop
    assert np.max(np.abs(omega[t > 0.05])) < 1e-3


# ---------------------------------------------------------------- 5. hose
def test_hose_lumped_parameters():
    """R = 128 μ L/(π d⁴), I = ρ L/(π d²/4) with ISO VG32 oil (μ 0.028 Pa s, ρ 870 kg/m³)."""
    resistance, inertance = HoseLine(length=1, diameter=0.006).lumped
    assert resistance == pytest.approx(128 * 0.028 / (math.pi * 0.006**4), rel=1e-12)
    assert resistance == pytest.approx(8.8026e8, rel=1e-4)
    assert inertance == pytest.approx(870 / (math.pi * 0.006**2 / 4), rel=1e-12)
    assert inertance == pytest.approx(3.0770e7, rel=1e-4)
    assert HoseLine(resistance=2e9, inertance=1e6).lumped == (2e9, 1e6)


def test_hose_free_oscillation_frequency_and_decrement():
    """Rigid joint, oil held, hose of 1 m × 6 mm: a small free oscillation has
    ω_n = √(K/J), J = 2 r² (m + 2 S² I), ζ = B/(2 √(K J)), B = 2 r² (k_v + 2 S² R): the
    period 2π/(ω_n √(1 − ζ²)) and the logarithmic decrement 2π ζ/√(1 − ζ²); the model card's
    frequency uses the same J."""
    hose = HoseLine(length=1.0, diameter=0.006)
    R, inertance = hose.lumped
    c = ModelComponents(line={"resistance": R, "inertance": inertance})
    J = 2 * R_PULLEY**2 * (TABLE_I.piston_mass + 2 * S_PISTON**2 * inertance)
    B = 2 * R_PULLEY**2 * (TABLE_I.viscous_damping + 2 * S_PISTON**2 * R)
    K = 60.0
    w_n, zeta = math.sqrt(K / J), B / (2 * math.sqrt(K * J))
    assert 0.3 < zeta < 0.4  # the hose damps noticeably
    w_d, decrement = w_n * math.sqrt(1 - zeta**2), 2 * math.pi * zeta / math.sqrt(1 - zeta**2)
    model = joint_model(c)
    x0 = equilibrium_state(TABLE_I, TABLE_I.theta_mid, K, 0.0, 0.0, c)
    theta_eq, amplitude = x0[0], 0.01
    x0[0] += amplitude
    t = np.linspace(0.0, 0.5, 5001)
    y = _simulate(model, x0, np.zeros(4), 0.0, t, TABLE_I)[0] - theta_eq
    peaks = []
    for k in np.where((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]))[0] + 1:
        a, b, c0 = np.polyfit(t[k - 1 : k + 2] - t[k], y[k - 1 : k + 2], 2)
        peaks.append((t[k] - b / (2 * a), c0 - b**2 / (4 * a)))
    (t1, y1), (t2, y2) = peaks[:2]
    assert t2 - t1 == pytest.approx(2 * math.pi / w_d, rel=1e-3)
    assert math.log(y1 / y2) == pytest.approx(decrement, rel=1e-3)
    closed = amplitude * np.exp(-zeta * w_n * t)
    closed *= np.cos(w_d * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(w_d * t)
    assert np.max(np.abs(y - closed)) < 1e-4 * amplitude
    card = info.card(TABLE_I, Limits(), c)
    k_min = card["stiffness_range"]["min"]
    f_min = math.sqrt(k_min / J) / (2 * math.pi)
    assert card["natural_frequency"]["min"] == pytest.approx(f_min, rel=1e-12)


# ---------------------------------------------------------------- 6. elastic cables
def _gas_stiffness(state: dict, j: int, x_piston: float) -> float:
    v1 = V0 - state[f"va{j}1"] - S_PISTON * (x_piston - TABLE_I.mid_stroke)
    v2 = V0 - state[f"va{j}2"] + S_PISTON * (x_piston - TABLE_I.mid_stroke)
    return C_GAS * S_PISTON**2 * (1 / v1**2 + 1 / v2**2)


@pytest.mark.parametrize("offset", [0.0, 0.05, -0.08])
def test_cable_static_stiffness_is_the_series_of_gas_and_cable(offset):
    """static_moment's K_joint = r² Σ K_j k_c/(K_j + k_c) with K_j at the settled pistons,
    = −dτ_s/dθ (finite difference, oil held), at rest and off the equilibrium angle."""
    c = ModelComponents(cable={"stiffness": K_CABLE})
    model = joint_model(c)
    oil = equilibrium_state(ELASTIC, ELASTIC.theta_mid, 60.0, 20.0, 0.0, c)[2:6]
    theta = ELASTIC.theta_mid + offset
    p = ca.DM(ELASTIC.vector())
    _, k_joint, _ = static_moment(theta, ca.DM(oil), p, c)
    h = 1e-6
    fd = -(
        float(static_moment(theta + h, ca.DM(oil), p, c)[0])
        - float(static_moment(theta - h, ca.DM(oil), p, c)[0])
    ) / (2 * h)
    state = dict(zip(model.state_names, rest_state(ELASTIC, theta, oil, c), strict=True))
    closed = R_PULLEY**2 * sum(_series(_gas_stiffness(state, j, state[f"x{j}"])) for j in (1, 2))
    assert float(k_joint) == pytest.approx(closed, rel=1e-9)
    assert fd == pytest.approx(closed, rel=1e-5)
    rigid = R_PULLEY**2 * sum(_gas_stiffness(state, j, state[f"x{j}"]) for j in (1, 2))
    assert closed < 0.8 * rigid  # the cable matters at this k_c


def test_cable_stiffness_range_and_equilibrium():
    """stiffness_range with cables: 2 r² series(2 C S²/v², k_c) at v = v0 and v0/4; at
    equilibrium_state(60 N m/rad) nothing accelerates (up to the smooth max's ε²/(4 T)) and the
    joint's K_joint is 60."""
    c = ModelComponents(cable={"stiffness": K_CABLE})
    lo, hi = stiffness_range(ELASTIC, Limits(), components=c)
    k_gas = 2 * C_GAS * S_PISTON**2 / np.array([V0, V0 / 4]) ** 2
    assert (lo, hi) == pytest.approx(tuple(2 * R_PULLEY**2 * _series(k_gas)), rel=1e-12)
    assert hi == pytest.approx(124.886, rel=1e-5)  # (276.8 with rigid cables)
    model = joint_model(c)
    mean_force = 20.0
    x = equilibrium_state(ELASTIC, ELASTIC.theta_mid + 0.1, 60.0, mean_force, 0.5, c)
    rates = _rates(model, x, np.zeros(4), 0.5, ELASTIC)
    # the slacker cable carries T_pre + mean − τ_ext/(2 r) ≈ 15.8 N
    tension = ELASTIC.cable_pretension + mean_force - 0.5 / (2 * R_PULLEY)
    smooth = c.cable.smoothing**2 / (4 * tension)
    for name in ("xd1", "xd2"):
        assert abs(rates[name]) <= smooth / ELASTIC.piston_mass
    assert abs(rates["omega"]) <= R_PULLEY * smooth / ELASTIC.link_inertia  # 1.5e-5 rad/s²
    for name in ("theta", "x1", "x2", "va11", "va12", "va21", "va22"):
        assert rates[name] == 0.0
    y = _outputs(model, x, np.zeros(4), 0.5, ELASTIC)
    assert y["K_joint"] == pytest.approx(60.0, rel=1e-9)
    assert y["tau_cable"] == pytest.approx(-0.5, rel=1e-6)  # the cables hold the moment
    tau_s, k_joint, _ = static_moment(x[0], ca.DM(x[2:6]), ca.DM(ELASTIC.vector()), c)
    assert float(tau_s) == pytest.approx(-0.5, rel=1e-12)
    assert float(k_joint) == pytest.approx(60.0, rel=1e-9)
    # unloaded, the link would rest τ_ext/K away (to first order)
    assert y["theta_eq"] - x[0] == pytest.approx(-0.5 / 60.0, rel=1e-3)
    with pytest.raises(ValueError, match="stiffer than its cable allows"):
        equilibrium_state(ELASTIC, ELASTIC.theta_mid, 2.1 * K_CABLE * R_PULLEY**2, 0.0, 0.0, c)


def test_cables_only_pull_when_the_link_is_pushed_hard():
    """τ_ext = 5 N m on a joint whose cables are pre-loaded by 21 N: the rigid model's
    unloaded cable would push (T < 0); elastic pull-only cables slacken (T ≥ 0, the stretch
    below −T_pre/k_c) and the link is held by the other one."""
    c = ModelComponents(cable={"stiffness": K_CABLE})
    t = np.linspace(0.0, 0.3, 1501)
    tensions = {}
    for comp, params in ((c, ELASTIC), (ModelComponents(), ELASTIC)):
        model = joint_model(comp)
        x0 = equilibrium_state(params, params.theta_mid, 60.0, 20.0, 0.0, comp)
        X = _simulate(model, x0, np.zeros(4), 5.0, t, params)
        n = X.shape[1]
        y = model.evaluate_outputs(X, np.zeros((4, n)), np.full((1, n), 5.0), params.vector())
        tensions[comp.cable is None] = y
    rigid, elastic = tensions[True], tensions[False]
    assert min(rigid["T1"].min(), rigid["T2"].min()) < -10.0
    assert min(elastic["T1"].min(), elastic["T2"].min()) >= 0.0
    assert min(elastic["T1"].min(), elastic["T2"].min()) < 1e-3  # really slack
    slack = min(elastic["stretch1"].min(), elastic["stretch2"].min())
    assert slack < -ELASTIC.cable_pretension / K_CABLE - 1e-3


# ---------------------------------------------------------------- 7. stiffness range, card
def test_supply_capped_and_bladder_bounded_stiffness_range():
    """P ≤ P_s caps K at 4 r² S² P_s²/C = 155.7 N m/rad (v ≥ C/P_s = 5e-5 m³ > v0/4); the
    bladder's P ≥ 1.1 P0 raises K_min to 4 r² C S² (1.1/v0)² = 20.94 N m/rad."""
    c = ModelComponents(valve=ORIFICE)
    k_cap = 4 * R_PULLEY**2 * S_PISTON**2 * 6e6**2 / C_GAS
    k_bladder = 4 * R_PULLEY**2 * C_GAS * S_PISTON**2 * (1.1 / V0) ** 2
    assert k_cap == pytest.approx(155.7, abs=0.05)
    assert k_bladder == pytest.approx(20.94, abs=0.005)
    lo, hi = stiffness_range(TABLE_I, Limits(), components=c)
    assert hi == pytest.approx(k_cap, rel=1e-12)
    assert lo == pytest.approx(4 * R_PULLEY**2 * C_GAS * S_PISTON**2 / V0**2, rel=1e-12)
    assert stiffness_range(TABLE_I, Limits())[1] == pytest.approx(276.834, rel=1e-5)
    bladder = Limits(gas_pressure_min_ratio=1.1)
    lo, hi = stiffness_range(TABLE_I, bladder, components=c)
    assert (lo, hi) == pytest.approx((k_bladder, k_cap), rel=1e-12)
    card = info.card(TABLE_I, bladder, c)
    assert card["stiffness_range"] == {"min": lo, "max": hi, "unit": "N m/rad"}
    assert card["limits"]["pressure_max"] == 6e6
    assert card["limits"]["flow_max"] == pytest.approx(K_V * math.sqrt(6e6), rel=1e-12)
    assert card["limits"]["gas_volume_max"] == pytest.approx(V0 / 1.1, rel=1e-12)
    f_max = math.sqrt(k_cap / TABLE_I.effective_inertia) / (2 * math.pi)
    assert card["natural_frequency"]["max"] == pytest.approx(f_max, rel=1e-12)


def test_card_lists_what_each_component_adds():
    """`components.adds`: thermal → Tg11…Tg22; orifice with bandwidth → spool11…22 and the
    inputs spool_cmd11…22; cable → x1, xd1, x2, xd2; friction and hoses add no state. A thermal
    gas's card has the fast range γ × the slow one."""
    tg = [f"Tg{k}" for k in CHAMBERS]
    spools, cmds = [f"spool{k}" for k in CHAMBERS], [f"spool_cmd{k}" for k in CHAMBERS]
    cases = [
        (_thermal(0.05), tg, []),
        (ModelComponents(valve={**ORIFICE, "bandwidth": 30.0}), spools, cmds),
        (ModelComponents(valve=ORIFICE), [], cmds),
        (ModelComponents(cable={"stiffness": K_CABLE}), ["x1", "xd1", "x2", "xd2"], []),
        (ModelComponents(friction={"coulomb": 10.0}), [], []),
        (ModelComponents(line={"length": 1.0, "diameter": 0.006}), [], []),
        (FULL, ["x1", "xd1", "x2", "xd2", *tg, *spools], cmds),
    ]
    for comp, states, inputs in cases:
        card = info.card(ELASTIC, Limits(), comp)
        adds = card["components"]["adds"]
        assert adds["states"] == states, comp
        assert adds["inputs"] == inputs, comp
        assert list(card["states"]) == list(joint_model(comp).state_names)
        # (the ideal model's table already has the piston columns x1 … xd2)
        assert set(states) - {"x1", "xd1", "x2", "xd2"} | set(inputs) <= set(adds["columns"])
    card = info.card(TABLE_I, Limits(), _thermal(0.05))
    assert "K_joint_fast" in card["components"]["adds"]["columns"]
    slow, fast = card["stiffness_range"], card["stiffness_range_fast"]
    assert (fast["min"], fast["max"]) == pytest.approx((GAMMA * 17.3021, GAMMA * 276.834), rel=1e-5)
    assert slow["max"] == pytest.approx(276.834, rel=1e-5)
    friction_card = info.card(TABLE_I, Limits(), ModelComponents(friction={"coulomb": 10.0}))
    assert "F_friction1" in friction_card["components"]["adds"]["columns"]


# ---------------------------------------------------------------- 8. energy balance
def test_energy_balance_of_the_full_model():
    """Every component at once, from a perturbed equilibrium under spool commands and an
    external moment: E(T) − E(0) = ∫ (power_in − power_loss) dt, to 1e-4 of the energy moved
    (∫ |power_in| + |power_loss| dt; the loss includes the heat to the wall, negative when the
    gas is colder); the integrals are states of the same CVODES run."""
    model = joint_model(FULL)
    p = FULL_PARAMS.vector()
    x0 = equilibrium_state(ELASTIC, ELASTIC.theta_mid, 60.0, 20.0, 0.0, FULL)
    x0[model.state_index("theta")] += 0.01
    x0[model.state_index("Tg11")] += 2.0
    x0[model.state_index("spool12")] = -0.1
    u, tau = np.array([0.3, -0.2, 0.1, -0.4]), 0.8
    x = ca.SX.sym("x", model.nx)
    budget = ca.SX.sym("budget", 3)
    power = model.output_function(["power_in", "power_loss"])(x, u, tau, p)
    ode = ca.vertcat(
        model.ode(x, u, tau, p), power[0] - power[1], ca.fabs(power[0]), ca.fabs(power[1])
    )
    f = ca.integrator(
        "f",
        "cvodes",
        {"x": ca.vertcat(x, budget), "ode": ode},
        0.0,
        [0.3],
        {"abstol": 1e-12, "reltol": 1e-11},
    )
    end = np.array(f(x0=np.r_[x0, 0.0, 0.0, 0.0])["xf"]).ravel()
    net, moved, lost = end[-3:]
    energy = model.output_function(["energy"])
    delta = float(energy(end[: model.nx], u, tau, p)) - float(energy(x0, u, tau, p))
    assert moved > 5.0 and lost > 1.0  # a real exchange: valves, moment, and the losses
    assert abs(end[model.state_index("theta")] - x0[0]) > 0.05  # the link moved
    assert abs(delta - net) <= 1e-4 * (moved + lost)
    assert abs(delta - net) <= 1e-7 * (moved + lost)  # (it holds to the integrator's tolerance)


# ---------------------------------------------------------------- 9. re-simulation
def _disturbance(t):
    return 0.8 + 0.3 * np.sin(20 * np.asarray(t, dtype=float))


@pytest.fixture(scope="module")
def full_table():
    """A 0.12 s trajectory of the full model, piecewise-constant spool commands every 2 ms
    and a sinusoidal moment, integrated by CVODES (time as a state for the moment)."""
    model = joint_model(FULL)
    p = FULL_PARAMS.vector()
    x0 = equilibrium_state(ELASTIC, ELASTIC.theta_mid, 60.0, 20.0, 0.0, FULL)
    x0[model.state_index("theta")] += 0.01
    n, h = 60, 2e-3
    U = np.clip(0.3 * np.random.default_rng(7).standard_normal((4, n + 1)), -1, 1)
    x = ca.SX.sym("x", model.nx)
    time, u = ca.SX.sym("t"), ca.SX.sym("u", 4)
    ode = ca.vertcat(model.ode(x, u, 0.8 + 0.3 * ca.sin(20 * time), p), 1)
    step = ca.integrator(
        "step",
        "cvodes",
        {"x": ca.vertcat(x, time), "p": u, "ode": ode},
        0.0,
        h,
        {"abstol": 1e-12, "reltol": 1e-11},
    )
    rows = [np.r_[x0, 0.0]]
    for k in range(n):
        rows.append(np.array(step(x0=rows[-1], p=U[:, k])["xf"]).ravel())
    X = np.array(rows).T
    table = {name: X[i] for i, name in enumerate(model.state_names)}
    table.update({name: U[i] for i, name in enumerate(model.input_names)})
    table["t"] = np.arange(n + 1) * h
    return model, table


def test_resimulation_reproduces_every_component_state(full_table):
    """The RK4 re-simulation of a CVODES trajectory agrees on every state, the component
    states (pistons, gas temperatures, spools) within 1e-6 of their scales."""
    model, table = full_table
    assert model.state_names[6:] == (
        "x1",
        "xd1",
        "x2",
        "xd2",
        *(f"Tg{k}" for k in CHAMBERS),
        *(f"spool{k}" for k in CHAMBERS),
    )
    assert np.ptp(table["Tg11"]) > 0.1 and np.ptp(table["spool21"]) > 0.1  # they do move
    errors = verify.resimulation_errors(model, table, FULL_PARAMS, _disturbance)
    assert errors["resim_other_error"] < 1e-6
    assert errors["resim_theta_error"] < 1e-6
    assert errors["resim_oil_error"] < 1e-6 * ELASTIC.hpa_volume
    assert verify.resimulation_ok(errors, FULL_PARAMS, verify.Tolerances())


def test_resimulation_sees_a_wrong_component_state(full_table):
    """Perturbing any one added state at a late row by 1e-3 of its scale shows as
    resim_other_error ≈ 1e-3; Tg12 off by 1 K fails the default tolerance."""
    model, table = full_table
    for name in model.state_names[6:]:
        bad = {k: v.copy() for k, v in table.items()}
        bad[name][50] += 1e-3 * model.state_scale[model.state_index(name)]
        error = verify.resimulation_errors(model, bad, FULL_PARAMS, _disturbance)
        assert error["resim_other_error"] == pytest.approx(1e-3, rel=2e-3), name
    bad = {k: v.copy() for k, v in table.items()}
    bad["Tg12"][55] += 1.0
    errors = verify.resimulation_errors(model, bad, FULL_PARAMS, _disturbance)
    scale = model.state_scale[model.state_index("Tg12")]  # 1 K against the declared scale
    assert errors["resim_other_error"] == pytest.approx(1.0 / scale, rel=1e-3)
    assert not verify.resimulation_ok(errors, FULL_PARAMS, verify.Tolerances())
