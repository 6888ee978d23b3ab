"""The cable-driven revolute joint of two BMVSAs with rigid cables (eq. 16–19, DESIGN.md §1).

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
Equilibrium angle θ_eq (DESIGN.md §5): where the link would rest with the oil held and no
external moment, r (F1 − F2) + τ_g = 0; K_joint_eq = K_joint there: the stiffness a slow external
moment meets while the oil is held (`static_moment`, `equilibrium_angle`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from bmvsa_ocp.models.actuator import FLOW_SCALE, OIL_VOLUME_SCALE, actuator_state, param
from bmvsa_ocp.models.base import OdeModel
from bmvsa_ocp.models.gas import gas_energy, gas_pressure, gas_stiffness_term
from bmvsa_ocp.params import PARAMETER_NAMES, JointParameters, Limits

#: Columns of the reference tables that the model computes (DESIGN.md §2), in order.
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
#: Further outputs, not exported: link acceleration, stored energy, gravity torque.
EXTRA_OUTPUTS = ("omega_dot", "energy", "tau_gravity")


def _link_weight(p):
    """m_l g l_c [N m], symbolic (`JointParameters.link_weight_moment` in numbers)."""
    return param(p, "link_mass") * param(p, "gravity") * param(p, "link_com_distance")


def _gravity_moment(theta, p):
    """τ_g = −m_l g l_c cos θ: the link's weight about the pulley axis [N m]."""
    return -_link_weight(p) * ca.cos(theta)


def _actuators(theta, oil, p, law: str) -> tuple[dict, dict, tuple]:
    """Both actuators at joint angle θ with oil volumes `oil` = [va11, va12, va21, va22]
    (rigid cables, eq. 17), and the piston positions."""
    r, x0, th0 = param(p, "pulley_radius"), param(p, "mid_stroke"), param(p, "theta_mid")
    pos = (x0 + r * (theta - th0), x0 - r * (theta - th0))  # eq. 17
    a1 = actuator_state(pos[0], oil[0], oil[1], p, law)
    a2 = actuator_state(pos[1], oil[2], oil[3], p, law)
    return a1, a2, pos


def static_moment(theta, oil, p, law: str) -> tuple:
    """The static moment on the link at angle θ with the oil held, and its stiffness.

    Returns (τ_s, K_joint, K_s): τ_s = r (F1 − F2) + τ_g, the moment of the gas springs and of
    gravity (zero at the equilibrium angle θ_eq); K_joint = r² (K1 + K2) (eq. 19), the gas
    springs' stiffness; K_s = −dτ_s/dθ = K_joint − m_l g l_c sin θ, gravity's share included.
    """
    a1, a2, _ = _actuators(theta, oil, p, law)
    r = param(p, "pulley_radius")
    k_joint = r**2 * (a1["K"] + a2["K"])
    tau_s = r * (a1["F"] - a2["F"]) + _gravity_moment(theta, p)
    return tau_s, k_joint, k_joint - _link_weight(p) * ca.sin(theta)


#: Newton steps from θ to the equilibrium angle (quadratic convergence: from a deflection of
#: 0.2 rad the error after four steps is below 1e-12 rad on the Table I joint, tested).
EQUILIBRIUM_NEWTON_STEPS = 4


def equilibrium_angle(theta, oil, p, law: str, steps: int = EQUILIBRIUM_NEWTON_STEPS):
    """θ_eq(oil): the angle at which the link rests with these oil volumes and no external
    moment, τ_s(θ_eq) = 0 (DESIGN.md §5), by `steps` Newton steps θ ← θ + τ_s/K_s from θ."""
    for _ in range(steps):
        tau_s, _, k_s = static_moment(theta, oil, p, law)
        theta = theta + tau_s / k_s
    return theta


def equilibrium_errors(theta_ref, oil, p, law: str) -> tuple:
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


def _joint_expressions(x, u, d, p, law: str) -> tuple[ca.SX, dict]:
    r, m, k_v = param(p, "pulley_radius"), param(p, "piston_mass"), param(p, "viscous_damping")
    C, v0, n = param(p, "gas_constant"), param(p, "hpa_volume"), param(p, "polytropic_exponent")
    J_eff = param(p, "link_inertia") + 2 * m * r**2
    theta, omega = x[0], x[1]
    tau_ext = d[0]
    a1, a2, pos = _actuators(theta, x[2:6], p, law)
    vel = (r * omega, -r * omega)
    tau_g = _gravity_moment(theta, p)
    tau = r * (a1["F"] - a2["F"])  # pressure moment of the pistons (eq. 18 is tau_cable)
    omega_dot = (tau - 2 * k_v * r**2 * omega + tau_ext + tau_g) / J_eff
    acc = (r * omega_dot, -r * omega_dot)
    T_pre = param(p, "cable_pretension")
    T1 = T_pre + a1["F"] - k_v * vel[0] - m * acc[0]  # eq. 16
    T2 = T_pre + a2["F"] - k_v * vel[1] - m * acc[1]
    vols = (a1["v1"], a1["v2"], a2["v1"], a2["v2"])
    theta_eq = equilibrium_angle(theta, x[2:6], p, law)
    energy = 0.5 * J_eff * omega**2 + sum(gas_energy(v, C, v0, n, law) for v in vols)
    out = {
        "x1": pos[0],
        "x2": pos[1],
        "xd1": vel[0],
        "xd2": vel[1],
        "v11": a1["v1"],
        "v12": a1["v2"],
        "v21": a2["v1"],
        "v22": a2["v2"],
        "P11": a1["P1"],
        "P12": a1["P2"],
        "P21": a2["P1"],
        "P22": a2["P2"],
        "F1": a1["F"],
        "F2": a2["F"],
        "T1": T1,
        "T2": T2,
        "tau": tau,
        "tau_cable": r * (T1 - T2),  # eq. 18
        "tau_ext": tau_ext,
        "K1": a1["K"],
        "K2": a2["K"],
        "K_joint": r**2 * (a1["K"] + a2["K"]),  # eq. 19
        "theta_eq": theta_eq,
        "K_joint_eq": static_moment(theta_eq, x[2:6], p, law)[1],
        "omega_dot": omega_dot,
        "energy": energy,
        "tau_gravity": tau_g,
    }
    xdot = ca.vertcat(omega, omega_dot, u[0], u[1], u[2], u[3])
    return xdot, out


class JointModel(OdeModel):
    """Rigid-cable joint of two identical BMVSAs (the paper's model), symbolic in all parameters."""

    def __init__(self, gas_law: str = "isothermal") -> None:
        x = ca.SX.sym("x", 6)
        u = ca.SX.sym("u", 4)
        d = ca.SX.sym("d", 1)
        p = ca.SX.sym("p", len(PARAMETER_NAMES))
        xdot, out = _joint_expressions(x, u, d, p, gas_law)
        names = TABLE_OUTPUTS + EXTRA_OUTPUTS
        args, arg_names = [x, u, d, p], ["x", "u", "d", "p"]
        super().__init__(
            name=f"joint_rigid_{gas_law}",
            state_names=("theta", "omega", "va11", "va12", "va21", "va22"),
            input_names=("q11", "q12", "q21", "q22"),
            disturbance_names=("tau_ext",),
            parameter_names=PARAMETER_NAMES,
            output_names=names,
            ode=ca.Function("ode", args, [xdot], arg_names, ["xdot"]),
            outputs=ca.Function("outputs", args, [ca.vertcat(*[out[k] for k in names])]),
            state_scale=np.array([1.0, 10.0] + [OIL_VOLUME_SCALE] * 4),
            input_scale=np.array([FLOW_SCALE] * 4),
        )
        object.__setattr__(self, "gas_law", gas_law)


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


def equilibrium_state(
    params: JointParameters,
    theta: float,
    joint_stiffness: float,
    mean_force: float = 0.0,
    tau_ext: float = 0.0,
    gas_law: str = "isothermal",
) -> np.ndarray:
    """A static equilibrium [θ, 0, va11, va12, va21, va22] with the given joint stiffness.

    Both actuators get K_j = K_joint / (2 r²) (the RJC's split, eq. 19); their forces balance
    the external and gravity moments, F1 − F2 = −(τ_ext + τ_g)/r, and share the co-contraction
    (F1 + F2)/2 = `mean_force` that pre-loads the cables.
    """
    r = params.pulley_radius
    diff = -(tau_ext + params.gravity_moment(theta)) / r
    forces = (mean_force + diff / 2, mean_force - diff / 2)
    k_act = joint_stiffness / (2 * r**2)
    S, v0, x0 = params.piston_area, params.hpa_volume, params.mid_stroke
    positions = (x0 + r * (theta - params.theta_mid), x0 - r * (theta - params.theta_mid))
    va = []
    for force, pos in zip(forces, positions, strict=True):
        v1, v2 = _chamber_volumes(force, k_act, params, gas_law)
        va += [v0 - v1 - S * (pos - x0), v0 - v2 + S * (pos - x0)]
    return np.array([theta, 0.0, *va])


def deflected_state(
    params: JointParameters, state: np.ndarray, tau_ext: float, gas_law: str = "isothermal"
) -> np.ndarray:
    """`state` with the link moved, oil held, to where the springs and gravity balance a
    constant external moment: τ_s(θ) + τ_ext = 0 (Newton from the state's angle)."""
    theta = ca.SX.sym("theta")
    tau_s, _, _ = static_moment(theta, ca.DM(state[2:6]), ca.DM(params.vector()), gas_law)
    balance = ca.Function("balance", [theta], [tau_s + tau_ext])
    solver = ca.rootfinder("deflection", "newton", balance)
    out = np.array(state, dtype=float).copy()
    out[0], out[1] = float(solver(state[0])), 0.0
    return out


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
    params: JointParameters, limits: Limits, deflection: float = 0.0
) -> tuple[float, float]:
    """Joint stiffness range [N m/rad], both actuators, zero net force, all gas volumes within
    [v_min, v_max] (Fig. 6): K_joint = 2 r² K_j(v) for v from v_max down to v_min.

    With a passive `deflection` δ [rad] (oil held, the joint pushed away from the equilibrium),
    every chamber's volume moves by ± S r δ, so only v ∈ [v_min + S r δ, v_max − S r δ] keeps
    all four inside: the reachable range shrinks, and is empty (nan, nan) once 2 S r δ exceeds
    v_max − v_min or r δ leaves the stroke.
    """
    lim = limits.resolved(params)
    r, S = params.pulley_radius, params.piston_area
    dv = S * r * abs(deflection)
    lo_v, hi_v = lim.gas_volume_min + dv, lim.gas_volume_max - dv
    x_room = min(params.mid_stroke - lim.stroke_min, lim.stroke_max - params.mid_stroke)
    if lo_v > hi_v or r * abs(deflection) > x_room:
        return float("nan"), float("nan")
    k = 2 * r**2 * symmetric_actuator_stiffness(params, np.array([hi_v, lo_v]))
    return float(k[0]), float(k[1])
