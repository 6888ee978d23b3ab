"""One biphasic-media variable stiffness actuator (eq. 1–4), symbolic.

Sign convention (docs/physics.md#sign-conventions): x is the piston position from the left end of
the cylinder, pointing away from the pulley; a positive net pressure force F = S (P2 − P1)
pulls the cable.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from bmvsa_ocp.models.base import OdeModel
from bmvsa_ocp.models.gas import gas_pressure, gas_stiffness_term
from bmvsa_ocp.models.kinematics import gas_volumes, param
from bmvsa_ocp.params import PARAMETER_NAMES

#: Typical magnitudes used for scaling: oil volumes ~1e-5 m³, flows ~1e-5 m³/s.
OIL_VOLUME_SCALE = 1e-5
FLOW_SCALE = 1e-5


def actuator_state(position, added_oil_1, added_oil_2, p, law: str, gas_scale=(1, 1)) -> dict:
    """Gas volumes, pressures, net force and stiffness of one BMVSA.

    v1 = v0 − va1 − S (x − x0),  v2 = v0 − va2 + S (x − x0)        (eq. 3, about mid-stroke)
    F  = S (P2 − P1)                                                (pressure force along +x)
    K  = −∂F/∂x = S² (−dP1/dv1 − dP2/dv2) = C S² (1/v1² + 1/v2²)    (eq. 4, isothermal)

    `gas_scale`: the two chambers' C_c / C, 1 but in a leaking plant (`models/leak.py`).
    """
    S, C, v0 = param(p, "piston_area"), param(p, "gas_constant"), param(p, "hpa_volume")
    n = param(p, "polytropic_exponent")
    C1, C2 = C * gas_scale[0], C * gas_scale[1]
    v1, v2 = gas_volumes(position, added_oil_1, added_oil_2, p)
    P1 = gas_pressure(v1, C1, v0, n, law)
    P2 = gas_pressure(v2, C2, v0, n, law)
    K = S**2 * (gas_stiffness_term(v1, C1, v0, n, law) + gas_stiffness_term(v2, C2, v0, n, law))
    return {"v1": v1, "v2": v2, "P1": P1, "P2": P2, "F": S * (P2 - P1), "K": K}


class ActuatorModel(OdeModel):
    """One BMVSA on its own: state [x, ẋ, va1, va2], input [q1, q2], disturbance [F_ext].

    m ẍ + k_v ẋ − F = F_ext   (eq. 1);   d va_c / dt = q_c.
    """

    def __init__(self, gas_law: str = "isothermal") -> None:
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u", 2)
        d = ca.SX.sym("d", 1)
        p = ca.SX.sym("p", len(PARAMETER_NAMES))
        a = actuator_state(x[0], x[2], x[3], p, gas_law)
        m, k_v = param(p, "piston_mass"), param(p, "viscous_damping")
        acc = (a["F"] - k_v * x[1] + d[0]) / m
        xdot = ca.vertcat(x[1], acc, u[0], u[1])
        names = ("v1", "v2", "P1", "P2", "F", "K")
        y = ca.vertcat(*[a[k] for k in names])
        super().__init__(
            name=f"bmvsa_{gas_law}",
            state_names=("x", "xd", "va1", "va2"),
            input_names=("q1", "q2"),
            disturbance_names=("F_ext",),
            parameter_names=PARAMETER_NAMES,
            output_names=names,
            ode=ca.Function("ode", [x, u, d, p], [xdot], ["x", "u", "d", "p"], ["xdot"]),
            outputs=ca.Function("outputs", [x, u, d, p], [y], ["x", "u", "d", "p"], ["y"]),
            state_scale=np.array([0.1, 0.1, OIL_VOLUME_SCALE, OIL_VOLUME_SCALE]),
            input_scale=np.array([FLOW_SCALE, FLOW_SCALE]),
        )
        object.__setattr__(self, "gas_law", gas_law)
