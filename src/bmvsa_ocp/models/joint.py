"""The cable-driven revolute joint of two BMVSAs (eq. 16–19, docs/physics.md#the-joint), composed
from its physics components (`models/components`).

The paper's model (all components ideal, the default):
State  x = [θ, θ̇, va11, va12, va21, va22]   (6)
Input  u = [q11, q12, q21, q22]             (4)   valve flows, q_jc = d va_jc / dt
Signal d = [τ_ext]                          (1)   external moment on the link

Kinematics (eq. 17, fixed cable length): x1 = x0 + r (θ − θ0), x2 = x0 − r (θ − θ0).
Dynamics (Lagrange, piston masses reflected through the pulley):
    (J_link + 2 m r²) θ̈ = r (F1 − F2) − 2 k_v r² θ̇ + τ_ext + τ_g,   τ_g = −m_l g l_c cos θ.
Pressure moment τ = r (F1 − F2) (the pistons' net pressure forces about the pulley axis);
cable moment (eq. 18) τ_cable = r (T1 − T2) = τ − 2 k_v r² θ̇ − 2 m r² θ̈, so that
J_link θ̈ = τ_cable + τ_ext + τ_g; joint stiffness (eq. 19) K_joint = r² (K1 + K2).
Cable tension (eq. 16) T_j = T_pre + F_j − k_v ẋ_j − m ẍ_j.
Equilibrium angle θ_eq: where the link would rest with the oil held and no external moment,
r (F1 − F2) + τ_g = 0; K_joint_eq = K_joint there: the stiffness a slow external moment meets
while the oil is held (`static_moment`, `equilibrium_angle`).

Components add to this (each in its own module): a thermal gas adds the four gas temperatures
(states `Tg11…`); orifice valves make the inputs spool commands (`spool_cmd11…`) and the flows
outputs, and add the spool positions (`spool11…`) when the spool lags; seal friction adds a
force on each piston; hoses add damping and mass on each piston; elastic cables make the
pistons degrees of freedom (`x1, xd1, x2, xd2`) and K_joint the series stiffness. The states
are ordered: the paper's six, then cable, gas and valve states.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from bmvsa_ocp.models.actuator import FLOW_SCALE, OIL_VOLUME_SCALE, actuator_state
from bmvsa_ocp.models.base import OdeModel
from bmvsa_ocp.models.components import ModelComponents, as_components, thermal
from bmvsa_ocp.models.components import cable as cable_mod
from bmvsa_ocp.models.components import friction as friction_mod
from bmvsa_ocp.models.components import line as line_mod
from bmvsa_ocp.models.components import valve as valve_mod
from bmvsa_ocp.models.description import Variable, names, per_chamber
from bmvsa_ocp.models.gas import gas_energy, gas_pressure, gas_stiffness_term, gas_volume
from bmvsa_ocp.models.kinematics import (
    added_oil,
    gas_volumes,
    param,
    piston_positions,
    piston_velocities,
)
from bmvsa_ocp.models.leak import CLOCK, GAS_CONSTANT_OUTPUTS, GasLeak, gas_factors
from bmvsa_ocp.params import PARAMETER_NAMES, JointParameters, Limits

#: Columns of the reference tables that every joint model computes, in order.
TABLE_OUTPUTS = (
    "x1",
    "x2",
    "xd1",
    "xd2",
    "v11",
    "v12",
    "v21",
    "v22",
    "P11",
    "P12",
    "P21",
    "P22",
    "F1",
    "F2",
    "T1",
    "T2",
    "tau",
    "tau_cable",
    "tau_ext",
    "K1",
    "K2",
    "K_joint",
    "theta_eq",
    "K_joint_eq",
)
#: Further outputs, not exported: link acceleration, stored energy, gravity torque, and the
#: power balance (power put in by the valves and the external moment, power dissipated).
EXTRA_OUTPUTS = ("omega_dot", "energy", "tau_gravity", "power_in", "power_loss")

#: Unit of every output a joint model may have.
OUTPUT_UNITS: dict[str, str] = {
    **dict.fromkeys(("x1", "x2"), "m"),
    **dict.fromkeys(("xd1", "xd2"), "m/s"),
    **dict.fromkeys(("v11", "v12", "v21", "v22"), "m^3"),
    **dict.fromkeys(("P11", "P12", "P21", "P22"), "Pa"),
    **dict.fromkeys(("F1", "F2", "T1", "T2", "F_friction1", "F_friction2"), "N"),
    **dict.fromkeys(("tau", "tau_cable", "tau_ext", "tau_gravity"), "N m"),
    **dict.fromkeys(("K1", "K2"), "N/m"),
    **dict.fromkeys(("K_joint", "K_joint_eq", "K_joint_fast"), "N m/rad"),
    **dict.fromkeys(("q11", "q12", "q21", "q22"), "m^3/s"),
    **dict.fromkeys(("stretch1", "stretch2"), "m"),
    **dict.fromkeys(GAS_CONSTANT_OUTPUTS, "Pa m^3"),
    "theta_eq": "rad",
    "omega_dot": "rad/s^2",
    "energy": "J",
    "power_in": "W",
    "power_loss": "W",
}

#: The paper's six states and four inputs.
BASE_STATES = (
    Variable("theta", "rad", 1.0, "joint angle"),
    Variable("omega", "rad/s", 10.0, "joint rate"),
    *per_chamber("va", "m^3", OIL_VOLUME_SCALE, "oil added to the line"),
)
FLOW_INPUTS = per_chamber("q", "m^3/s", FLOW_SCALE, "valve flow into the line")
#: Where the oil volumes are in every joint model's state (the paper's order, kept first).
OIL = slice(2, 6)


def _link_weight(p):
    """m_l g l_c [N m], symbolic (`JointParameters.link_weight_moment` in numbers)."""
    return param(p, "link_mass") * param(p, "gravity") * param(p, "link_com_distance")


def _gravity_moment(theta, p):
    """τ_g = −m_l g l_c cos θ: the link's weight about the pulley axis [N m]."""
    return -_link_weight(p) * ca.cos(theta)


# ------------------------------------------------------------------ static relations
#: Newton steps that settle a piston on an elastic cable (x = x_rigid + F(x)/k_c); from the
#: rigid position the correction F/k_c is ≤ 1 mm, and three steps reach round-off.
SETTLE_STEPS = 3


def _settled_position(x_rigid, oil_1, oil_2, p, law: str, cable, gas_scale=(1, 1)):
    """A piston at rest on an elastic cable: its pressure force balances the stretch,
    F(x) = k_c (x − x_rigid) (Newton from the rigid position)."""
    x = x_rigid
    for _ in range(SETTLE_STEPS):
        a = actuator_state(x, oil_1, oil_2, p, law, gas_scale)
        x = x - (x - x_rigid - a["F"] / cable.stiffness) / (1 + a["K"] / cable.stiffness)
    return x


def _actuators(theta, oil, p, law, gas_scale=None) -> tuple[dict, dict, tuple]:
    """Both actuators at rest at joint angle θ with oil volumes `oil` = [va11 … va22] and the
    piston positions: rigid cables (eq. 17), or pistons settled on elastic ones. `law` is a
    gas-law name or `ModelComponents` (its slow gas law is used: a thermal gas at rest is at
    wall temperature). `gas_scale`: C_c / C of the four chambers (a leak), default all 1."""
    c = as_components(law)
    gas = c.static_gas_law
    s = (1, 1, 1, 1) if gas_scale is None else gas_scale
    pos = piston_positions(theta, p)
    if c.cable is not None:
        pos = (
            _settled_position(pos[0], oil[0], oil[1], p, gas, c.cable, s[:2]),
            _settled_position(pos[1], oil[2], oil[3], p, gas, c.cable, s[2:]),
        )
    a1 = actuator_state(pos[0], oil[0], oil[1], p, gas, s[:2])
    a2 = actuator_state(pos[1], oil[2], oil[3], p, gas, s[2:])
    if c.cable is not None:  # the side's stiffness is the gas spring in series with the cable
        for a in (a1, a2):
            a["K"] = cable_mod.series(a["K"], c.cable)
    return a1, a2, pos


def static_moment(theta, oil, p, law, gas_scale=None) -> tuple:
    """The static moment on the link at angle θ with the oil held, and its stiffness.

    Returns (τ_s, K_joint, K_s): τ_s = r (F1 − F2) + τ_g, the moment of the gas springs and of
    gravity (zero at the equilibrium angle θ_eq); K_joint = r² (K1 + K2) (eq. 19), the gas
    springs' stiffness (in series with elastic cables); K_s = −dτ_s/dθ = K_joint − m_l g l_c
    sin θ, gravity's share included. Seal friction is not a spring and is left out.
    `gas_scale`: C_c / C of the four chambers (a leaking plant), default all 1.
    """
    a1, a2, _ = _actuators(theta, oil, p, law, gas_scale)
    r = param(p, "pulley_radius")
    k_joint = r**2 * (a1["K"] + a2["K"])
    tau_s = r * (a1["F"] - a2["F"]) + _gravity_moment(theta, p)
    return tau_s, k_joint, k_joint - _link_weight(p) * ca.sin(theta)


#: Newton steps from θ to the equilibrium angle (quadratic convergence: from a deflection of
#: 0.2 rad the error after four steps is below 1e-12 rad on the Table I joint, tested).
EQUILIBRIUM_NEWTON_STEPS = 4


def equilibrium_angle(theta, oil, p, law, steps: int = EQUILIBRIUM_NEWTON_STEPS, gas_scale=None):
    """θ_eq(oil): the angle at which the link rests with these oil volumes and no external
    moment, τ_s(θ_eq) = 0, by `steps` Newton steps θ ← θ + τ_s/K_s from θ."""
    for _ in range(steps):
        tau_s, _, k_s = static_moment(theta, oil, p, law, gas_scale)
        theta = theta + tau_s / k_s
    return theta


def equilibrium_errors(theta_ref, oil, p, law) -> tuple:
    """What an `equilibrium` objective tracks, explicit in the oil volumes: (e_θ, K_eq) with
    e_θ ≈ θ_eq − θ_ref and K_eq ≈ K_joint(θ_eq).

    e_θ = τ_s(θ_ref)/K_s(θ_ref) is one Newton step from θ_ref towards θ_eq (exact to second
    order in θ_eq − θ_ref); K_eq is the gas springs' stiffness at θ_ref + e_θ. Both are smooth
    functions of the oil alone, so an OCP cost on them asks the joint to *rest* at θ_ref with
    stiffness K_ref and leaves the deflection under a moment to the springs."""
    tau_s, _, k_s = static_moment(theta_ref, oil, p, law)
    e_theta = tau_s / k_s
    _, k_eq, _ = static_moment(theta_ref + e_theta, oil, p, law)
    return e_theta, k_eq


# ------------------------------------------------------------------ the dynamic model
def state_variables(
    components: ModelComponents, gas_leaks: tuple[GasLeak, ...] = ()
) -> tuple[Variable, ...]:
    """The states of the joint with these components, in order (module docstring); a
    leaking plant's clock last (`models/leak.py`)."""
    c = components
    extra = cable_mod.states() if c.cable is not None else ()
    extra += thermal.states() if c.gas_law == "thermal" else ()
    extra += valve_mod.states(c.orifice) if c.orifice is not None else ()
    extra += (CLOCK,) if gas_leaks else ()
    return BASE_STATES + extra


def input_variables(components: ModelComponents) -> tuple[Variable, ...]:
    """The inputs: the four valve flows, or the four spool commands of orifice valves."""
    return valve_mod.inputs() if components.orifice is not None else FLOW_INPUTS


def output_names(components: ModelComponents, gas_leaks: tuple[GasLeak, ...] = ()) -> tuple:
    """The outputs of the joint with these components: the table's, then the extras (a
    leaking plant's: each chamber's gas constant C11 … C22)."""
    c = components
    extra = ("q11", "q12", "q21", "q22") if c.orifice is not None else ()
    extra += ("K_joint_fast",) if c.gas_law == "thermal" else ()
    extra += ("F_friction1", "F_friction2") if c.friction is not None else ()
    extra += ("stretch1", "stretch2") if c.cable is not None else ()
    extra += GAS_CONSTANT_OUTPUTS if gas_leaks else ()
    return TABLE_OUTPUTS + extra + EXTRA_OUTPUTS


def _gas(c: ModelComponents, vols, xs: dict, Cs, p) -> tuple[list, list]:
    """Gas pressures and −∂P/∂v of the four chambers (the slow stiffness of a thermal gas),
    whose gas constants are `Cs`."""
    v0, n = param(p, "hpa_volume"), param(p, "polytropic_exponent")
    if c.gas_law == "thermal":
        temps = [xs[f"Tg{k}"] for k in ("11", "12", "21", "22")]
        return (
            [thermal.pressure(v, T, C) for v, T, C in zip(vols, temps, Cs, strict=True)],
            [thermal.stiffness_term(v, T, C) for v, T, C in zip(vols, temps, Cs, strict=True)],
        )
    law = c.gas_law
    return (
        [gas_pressure(v, C, v0, n, law) for v, C in zip(vols, Cs, strict=True)],
        [gas_stiffness_term(v, C, v0, n, law) for v, C in zip(vols, Cs, strict=True)],
    )


def _gas_energy(c: ModelComponents, vols, xs: dict, Cs, p):
    v0, n = param(p, "hpa_volume"), param(p, "polytropic_exponent")
    if c.gas_law == "thermal":
        keys = ("11", "12", "21", "22")
        return sum(thermal.internal_energy(xs[f"Tg{k}"], C) for k, C in zip(keys, Cs, strict=True))
    return sum(gas_energy(v, C, v0, n, c.gas_law) for v, C in zip(vols, Cs, strict=True))


def _flows(c: ModelComponents, u, xs: dict, pressures) -> tuple[list, dict]:
    """Flows into the four lines and the spool-state derivatives."""
    v = c.orifice
    if v is None:
        return [u[i] for i in range(4)], {}
    keys = ("11", "12", "21", "22")
    spools = [xs[f"spool{k}"] for k in keys] if v.bandwidth else [u[i] for i in range(4)]
    q = [valve_mod.flow(v, s, P) for s, P in zip(spools, pressures, strict=True)]
    rates = (
        {f"spool{k}": valve_mod.spool_rate(v, spools[i], u[i]) for i, k in enumerate(keys)}
        if v.bandwidth
        else {}
    )
    return q, rates


def _cable_energy(cable, stretch, pretension):
    """∫ T ds of the smooth pull-only cable (`cable.tension`), from s = 0 [J]."""
    k, dlt = cable.stiffness, cable.smoothing

    def prim(z):
        root = ca.sqrt(z**2 + dlt**2)
        return 0.25 * (z**2 + z * root + dlt**2 * ca.asinh(z / dlt)) / k

    return prim(pretension + k * stretch) - prim(pretension)


def _joint_expressions(x, u, d, p, c: ModelComponents, leaks=()) -> tuple[ca.SX, dict]:
    xs = {name: x[i] for i, name in enumerate(names(state_variables(c, leaks)))}
    r, m, k_v = param(p, "pulley_radius"), param(p, "piston_mass"), param(p, "viscous_damping")
    S, T_pre = param(p, "piston_area"), param(p, "cable_pretension")
    theta, omega, oil = x[0], x[1], x[OIL]
    tau_ext, tau_g = d[0], _gravity_moment(theta, p)
    rigid_pos = piston_positions(theta, p)
    if c.cable is not None:
        pos, vel = (xs["x1"], xs["x2"]), (xs["xd1"], xs["xd2"])
    else:
        pos, vel = rigid_pos, piston_velocities(omega, p)
    vols = [*gas_volumes(pos[0], oil[0], oil[1], p), *gas_volumes(pos[1], oil[2], oil[3], p)]
    C = param(p, "gas_constant")
    scale = gas_factors(leaks, xs[CLOCK.name]) if leaks else None  # C_c / C of a leak
    Cs = [C] * 4 if scale is None else [C * f for f in scale]
    P, kterm = _gas(c, vols, xs, Cs, p)
    q, spool_rates = _flows(c, u, xs, P)
    vol_rates = [-q[0] - S * vel[0], -q[1] + S * vel[0], -q[2] - S * vel[1], -q[3] + S * vel[1]]
    F = (S * (P[1] - P[0]), S * (P[3] - P[2]))
    K = (S**2 * (kterm[0] + kterm[1]), S**2 * (kterm[2] + kterm[3]))
    damping, mass = k_v, m
    if c.line is not None:
        hose_damping, hose_mass = line_mod.piston_damping_and_mass(c.line, S)
        damping, mass = k_v + hose_damping, m + hose_mass
    f_fric = (
        (friction_mod.force(c.friction, vel[0]), friction_mod.force(c.friction, vel[1]))
        if c.friction is not None
        else (0.0, 0.0)
    )
    out: dict = {}
    rates: dict = {}
    if c.cable is not None:
        stretch = (pos[0] - rigid_pos[0], pos[1] - rigid_pos[1])
        T = tuple(cable_mod.tension(c.cable, s, T_pre) for s in stretch)
        acc = tuple((F[j] - damping * vel[j] - f_fric[j] - (T[j] - T_pre)) / mass for j in range(2))
        omega_dot = (r * (T[0] - T[1]) + tau_ext + tau_g) / param(p, "link_inertia")
        rates.update({"x1": vel[0], "xd1": acc[0], "x2": vel[1], "xd2": acc[1]})
        k_side = tuple(cable_mod.series(K[j], c.cable) for j in range(2))
        kinetic = 0.5 * param(p, "link_inertia") * omega**2
        kinetic += 0.5 * mass * (vel[0] ** 2 + vel[1] ** 2)
        springs = sum(_cable_energy(c.cable, s, T_pre) for s in stretch)
        springs -= T_pre * (pos[0] + pos[1])  # the pretension's source does work on the pistons
        out.update({"stretch1": stretch[0], "stretch2": stretch[1]})
    else:
        J_eff = param(p, "link_inertia") + 2 * mass * r**2
        tau_fric = -r * (f_fric[0] - f_fric[1])
        omega_dot = r * (F[0] - F[1]) + tau_fric - 2 * damping * r**2 * omega + tau_ext + tau_g
        omega_dot = omega_dot / J_eff
        acc = (r * omega_dot, -r * omega_dot)
        T = tuple(T_pre + F[j] - damping * vel[j] - f_fric[j] - mass * acc[j] for j in range(2))
        k_side = K
        kinetic, springs = 0.5 * J_eff * omega**2, 0.0
    potential = _gas_energy(c, vols, xs, Cs, p) + _link_weight(p) * ca.sin(theta) + springs
    loss = sum(damping * vel[j] ** 2 + f_fric[j] * vel[j] for j in range(2))
    if c.gas_law == "thermal":
        tau_th = param(p, "thermal_time_constant")  # a parameter: a co-design may vary it
        for i, k in enumerate(("11", "12", "21", "22")):
            T_gas = xs[f"Tg{k}"]
            rates[f"Tg{k}"] = thermal.temperature_rate(vols[i], vol_rates[i], T_gas, tau_th)
            loss += thermal.heat_flow(T_gas, Cs[i], tau_th)
        fast = tuple(thermal.HEAT_CAPACITY_RATIO * K[j] for j in range(2))  # adiabatic springs
        if c.cable is not None:
            fast = tuple(cable_mod.series(k, c.cable) for k in fast)
        out["K_joint_fast"] = r**2 * (fast[0] + fast[1])
    rates.update(spool_rates)
    if leaks:
        rates[CLOCK.name] = 1
        out.update({name: Cs[i] for i, name in enumerate(GAS_CONSTANT_OUTPUTS)})
    theta_eq = equilibrium_angle(theta, oil, p, c, gas_scale=scale)
    out.update(
        {
            "x1": pos[0],
            "x2": pos[1],
            "xd1": vel[0],
            "xd2": vel[1],
            **{f"v{k}": vols[i] for i, k in enumerate(("11", "12", "21", "22"))},
            **{f"P{k}": P[i] for i, k in enumerate(("11", "12", "21", "22"))},
            "F1": F[0],
            "F2": F[1],
            "T1": T[0],
            "T2": T[1],
            "tau": r * (F[0] - F[1]),  # pressure moment of the pistons (eq. 18 is tau_cable)
            "tau_cable": r * (T[0] - T[1]),  # eq. 18
            "tau_ext": tau_ext,
            "K1": K[0],
            "K2": K[1],
            "K_joint": r**2 * (k_side[0] + k_side[1]),  # eq. 19 (series with elastic cables)
            "theta_eq": theta_eq,
            "K_joint_eq": static_moment(theta_eq, oil, p, c, scale)[1],
            "omega_dot": omega_dot,
            "energy": kinetic + potential,
            "tau_gravity": tau_g,
            "power_in": sum(P[i] * q[i] for i in range(4)) + tau_ext * omega,
            "power_loss": loss,
        }
    )
    if c.orifice is not None:
        out.update({f"q{k}": q[i] for i, k in enumerate(("11", "12", "21", "22"))})
    if c.friction is not None:
        out.update({"F_friction1": f_fric[0], "F_friction2": f_fric[1]})
    rates.update({f"va{k}": q[i] for i, k in enumerate(("11", "12", "21", "22"))})
    rates.update({"theta": omega, "omega": omega_dot})
    xdot = ca.vertcat(*[rates[n] for n in xs])
    return xdot, out


class JointModel(OdeModel):
    """The joint of two identical BMVSAs with the given physics components (the paper's
    model by default), symbolic in all parameters. `components` may be a `ModelComponents`
    or, as before, a gas-law name. `gas_leaks` (a simulated plant's faults, never a
    controller's model) add the clock state and the per-chamber gas constants
    (`models/leak.py`)."""

    def __init__(
        self, components: ModelComponents | str = "isothermal", gas_leaks: tuple = ()
    ) -> None:
        c = as_components(components)
        leaks = tuple(gas_leaks)
        states, inputs = state_variables(c, leaks), input_variables(c)
        x = ca.SX.sym("x", len(states))
        u = ca.SX.sym("u", len(inputs))
        d = ca.SX.sym("d", 1)
        p = ca.SX.sym("p", len(PARAMETER_NAMES))
        xdot, out = _joint_expressions(x, u, d, p, c, leaks)
        outputs = output_names(c, leaks)
        args, arg_names = [x, u, d, p], ["x", "u", "d", "p"]
        name = "joint_rigid_" + c.gas_law if c.ideal else "joint_" + _tag(c)
        super().__init__(
            name=name + ("_gas_leak" if leaks else ""),
            state_names=names(states),
            input_names=names(inputs),
            disturbance_names=("tau_ext",),
            parameter_names=PARAMETER_NAMES,
            output_names=outputs,
            ode=ca.Function("ode", args, [xdot], arg_names, ["xdot"]),
            outputs=ca.Function("outputs", args, [ca.vertcat(*[out[k] for k in outputs])]),
            state_scale=np.array([s.scale for s in states]),
            input_scale=np.array([v.scale for v in inputs]),
            states=states,
            inputs=inputs,
            output_units={k: OUTPUT_UNITS[k] for k in outputs},
        )
        object.__setattr__(self, "components", c)
        object.__setattr__(self, "gas_law", c.gas_law)
        object.__setattr__(self, "gas_leaks", leaks)

    @property
    def table_columns(self) -> tuple[str, ...]:
        """The columns of a reference table of this model, in order: states, inputs, then the
        table outputs that are not states (the declared order; units in `column_units`)."""
        own = set(self.state_names) | set(self.input_names)
        extra = tuple(n for n in self.output_names if n not in EXTRA_OUTPUTS)
        return self.state_names + self.input_names + tuple(n for n in extra if n not in own)

    @property
    def table_outputs(self) -> tuple[str, ...]:
        """The outputs written to tables (those of `table_columns` that are outputs)."""
        own = set(self.state_names) | set(self.input_names)
        return tuple(n for n in self.output_names if n not in EXTRA_OUTPUTS and n not in own)

    def column_units(self) -> dict[str, str]:
        """Unit of every table column of this model."""
        units = {v.name: v.unit for v in self.states + self.inputs}
        return {n: units.get(n, self.output_units.get(n, "")) for n in self.table_columns}

    def input_bounds(self, limits: Limits, params: JointParameters) -> tuple[np.ndarray, ...]:
        """Lower and upper input bounds: ±q_max for flows, the spool's own travel otherwise."""
        lo, hi = [], []
        q_max = limits.resolved(params, self.components).flow_max
        for v in self.inputs:
            b = v.bounds if v.bounds is not None else (-q_max, q_max)
            lo.append(b[0])
            hi.append(b[1])
        return np.array(lo), np.array(hi)


def joint_model(
    components: ModelComponents | str = "isothermal", gas_leaks: tuple = ()
) -> JointModel:
    """The joint model with these components (and a plant's gas leaks), built once per process
    and shared (however the components are spelt: a gas-law name or `ModelComponents`)."""
    return _shared_joint_model(as_components(components), tuple(gas_leaks))


@functools.lru_cache(maxsize=32)
def _shared_joint_model(components: ModelComponents, gas_leaks: tuple) -> JointModel:
    return JointModel(components, gas_leaks)


def _tag(c: ModelComponents) -> str:
    parts = [c.gas_law]
    parts += ["orifice"] if c.orifice is not None else []
    parts += ["friction"] if c.friction is not None else []
    parts += ["hose"] if c.line is not None else []
    parts += ["elastic"] if c.cable is not None else []
    return "_".join(parts)


# --------------------------------------------------------------- states at rest
def _chamber_volumes_isothermal(force: float, stiffness: float, params: JointParameters):
    """Closed form of eq. 3–4 solved for (v1, v2) given F and K (isothermal gas).

    With a = 1/v1, b = 1/v2: F = S C (b − a), K = C S² (a² + b²). Both volumes are positive
    (a, b > 0) only when K C > F²: (b − a)² < a² + b² ⟺ ab > 0, and the root taken has
    a + b > 0. Otherwise ValueError.
    """
    S, C = params.piston_area, params.gas_constant
    if stiffness * C <= force**2:
        raise ValueError(
            f"no gas state gives F = {force:g} N with K = {stiffness:g} N/m: K·C must exceed F² "
            f"for both gas volumes to be positive, i.e. |F| < sqrt(K C) = "
            f"{np.sqrt(max(stiffness * C, 0.0)):.4g} N (C = {C:g} Pa m³)"
        )
    d = force / (S * C)
    s2 = stiffness / (C * S**2)
    disc = 2 * s2 - d**2  # > s2 > 0 when K C > F²
    a = (-d + np.sqrt(disc)) / 2
    return 1.0 / a, 1.0 / (a + d)


def _chamber_volumes(force, stiffness, params: JointParameters, law: str):
    v1, v2 = _chamber_volumes_isothermal(force, stiffness, params)
    if law == "isothermal" or params.polytropic_exponent == 1.0:
        return v1, v2
    # polytropic: Newton from the isothermal solution
    vs = ca.SX.sym("vs", 2)
    S, C, v0, n = (
        params.piston_area,
        params.gas_constant,
        params.hpa_volume,
        params.polytropic_exponent,
    )
    F = S * (gas_pressure(vs[1], C, v0, n, law) - gas_pressure(vs[0], C, v0, n, law))
    K = S**2 * (gas_stiffness_term(vs[0], C, v0, n, law) + gas_stiffness_term(vs[1], C, v0, n, law))
    res = ca.vertcat((F - force) / max(abs(stiffness) * 1e-3, 1.0), (K - stiffness) / stiffness)
    solver = ca.rootfinder("chambers", "newton", ca.Function("res", [vs], [res]))
    sol = np.array(solver(ca.DM([v1, v2]))).ravel()
    return float(sol[0]), float(sol[1])


def rest_state(
    params: JointParameters, theta: float, oil, components: ModelComponents | str = "isothermal"
) -> np.ndarray:
    """The full state of a joint at rest at angle θ with these oil volumes: pistons settled on
    elastic cables, gas at wall temperature, spools closed."""
    c = as_components(components)
    p = params.vector()
    values = {"theta": theta, "omega": 0.0}
    values.update({f"va{k}": float(oil[i]) for i, k in enumerate(("11", "12", "21", "22"))})
    if c.cable is not None:
        _, _, pos = _actuators(theta, ca.DM(oil), ca.DM(p), c)
        values.update({"x1": float(pos[0]), "x2": float(pos[1]), "xd1": 0.0, "xd2": 0.0})
    values.update({f"Tg{k}": thermal.WALL_TEMPERATURE for k in ("11", "12", "21", "22")})
    values.update({f"spool{k}": 0.0 for k in ("11", "12", "21", "22")})
    return np.array([values[n] for n in names(state_variables(c))], dtype=float)


#: the tension [N] above T_min that a co-contraction chosen for a load keeps on the lighter cable
PRELOAD_MARGIN = 1.0


def least_preload(
    params: JointParameters, moment: float, tension_min: float = 0.0, margin: float = PRELOAD_MARGIN
) -> float:
    """The co-contraction (F1 + F2)/2 [N] a static `moment` [N m] on the link (external plus
    gravity) needs at rest: none while the cables' pre-tension alone keeps both at or above
    `tension_min`, else enough for `tension_min` + `margin` on the lighter one (not exactly on
    the floor, where round-off would put it below).

    At rest the pistons' forces split as F_j = F_m ∓ moment/(2r) (`equilibrium_state`), and
    each cable carries T_j = T_pre + F_j (eq. 16 at rest), so the lighter one sits at
    T_pre + F_m − |moment|/(2r)."""
    need = abs(moment) / (2 * params.pulley_radius) - params.cable_pretension + tension_min
    return 0.0 if need < 0 else float(need + margin)


def equilibrium_state(
    params: JointParameters,
    theta: float,
    joint_stiffness: float,
    mean_force: float = 0.0,
    tau_ext: float = 0.0,
    gas_law: ModelComponents | str = "isothermal",
) -> np.ndarray:
    """A static equilibrium at θ (at rest) with the given joint stiffness, as a full state.

    Both actuators get K_j = K_joint / (2 r²) (the RJC's split, eq. 19) — with elastic
    cables the gas springs are stiffer, so that in series with the cables they give it; their
    forces balance the external and gravity moments, F1 − F2 = −(τ_ext + τ_g)/r, and share the
    co-contraction (F1 + F2)/2 = `mean_force` that pre-loads the cables.
    """
    c = as_components(gas_law)
    r = params.pulley_radius
    diff = -(tau_ext + params.gravity_moment(theta)) / r
    forces = (mean_force + diff / 2, mean_force - diff / 2)
    k_act = joint_stiffness / (2 * r**2)
    if c.cable is not None:
        k_c = c.cable.stiffness
        if k_act >= k_c:
            raise ValueError(
                f"a joint stiffness of {joint_stiffness:g} N m/rad needs each side stiffer than "
                f"its cable allows (k_c r² = {k_c * r**2:g} N m/rad per side)"
            )
        k_act = k_act * k_c / (k_c - k_act)
    p = params.vector()
    va = []
    for force, pos in zip(forces, piston_positions(theta, p), strict=True):
        if c.cable is not None:  # the stretch that carries the force
            pos = pos + force / c.cable.stiffness
        v1, v2 = _chamber_volumes(force, k_act, params, c.static_gas_law)
        va += [*added_oil(pos, v1, v2, p)]  # eq. 3 solved for the oil
    return rest_state(params, theta, va, c)


def deflected_state(
    params: JointParameters,
    state: np.ndarray,
    tau_ext: float,
    gas_law: ModelComponents | str = "isothermal",
) -> np.ndarray:
    """`state` with the link moved, oil held, to where the springs and gravity balance a
    constant external moment: τ_s(θ) + τ_ext = 0 (Newton from the state's angle)."""
    theta = ca.SX.sym("theta")
    oil = np.asarray(state, dtype=float)[OIL]
    tau_s, _, _ = static_moment(theta, ca.DM(oil), ca.DM(params.vector()), gas_law)
    balance = ca.Function("balance", [theta], [tau_s + tau_ext])
    solver = ca.rootfinder("deflection", "newton", balance)
    return rest_state(params, float(solver(state[0])), oil, gas_law)


def symmetric_actuator_stiffness(params: JointParameters, volume) -> np.ndarray:
    """K_j [N/m] of one actuator at mid-stroke with both gas volumes equal to `volume` (eq. 4,
    polytropic form): K_j = 2 n S² P(v) / v; C S² · 2/v² when isothermal (Fig. 5)."""
    S, C, v0, n = (
        params.piston_area,
        params.gas_constant,
        params.hpa_volume,
        params.polytropic_exponent,
    )
    v = np.asarray(volume, dtype=float)
    return 2 * n * S**2 * (C / v0) * (v0 / v) ** n / v


def stiffness_range(
    params: JointParameters,
    limits: Limits,
    deflection: float = 0.0,
    components: ModelComponents | str = "isothermal",
) -> tuple[float, float]:
    """Joint stiffness range [N m/rad], both actuators, zero net force, all gas volumes within
    [v_min, v_max] (Fig. 6): K_joint = 2 r² K_j(v) for v from v_max down to v_min.

    The resolved limits carry the components' bounds: a supply pressure P_s caps the pressure
    (v ≥ C/P_s: K_max = 4 r² S² P_s² / C), a bladder bound raises v's floor. Elastic cables put
    each side in series with k_c r². With a passive `deflection` δ [rad] (oil held, the joint
    pushed away from the equilibrium), every chamber's volume moves by ± S r δ, so only
    v ∈ [v_min + S r δ, v_max − S r δ] keeps all four inside: the reachable range shrinks, and
    is empty (nan, nan) once 2 S r δ exceeds v_max − v_min or r δ leaves the stroke.
    """
    c = as_components(components)
    lim = limits.resolved(params, c)
    r, S = params.pulley_radius, params.piston_area
    dv = S * r * abs(deflection)
    # the pressure cap (P_max, P_s) as a volume floor, through the slow gas law
    v_cap = gas_volume(
        lim.pressure_max,
        params.gas_constant,
        params.hpa_volume,
        params.polytropic_exponent,
        c.static_gas_law,
    )
    lo_v = max(lim.gas_volume_min, float(v_cap)) + dv
    hi_v = lim.gas_volume_max - dv
    x_room = min(params.mid_stroke - lim.stroke_min, lim.stroke_max - params.mid_stroke)
    if lo_v > hi_v or r * abs(deflection) > x_room:
        return float("nan"), float("nan")
    k_act = symmetric_actuator_stiffness(params, np.array([hi_v, lo_v]))
    if c.cable is not None:
        k_act = k_act * c.cable.stiffness / (k_act + c.cable.stiffness)
    k = 2 * r**2 * k_act
    return float(k[0]), float(k[1])
