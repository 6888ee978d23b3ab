"""Static figures of one design (no optimisation): what its accumulators, piston and pulley
allow at rest — the numbers behind the paper's Figs. 5 and 6, and how passive deflection
shrinks the reachable stiffness range (`models.joint.stiffness_range`)."""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.models.components import IDEAL, ModelComponents
from bmvsa_ocp.models.gas import gas_pressure, gas_volume
from bmvsa_ocp.models.joint import stiffness_range, symmetric_actuator_stiffness
from bmvsa_ocp.params import JointParameters, Limits


def static_figures(
    params: JointParameters,
    limits: Limits,
    deflections=(),
    components: ModelComponents = IDEAL,
) -> dict:
    """One summary row: stiffness ranges (one actuator, joint with one and with two actuators),
    the largest passive deflection any stiffness survives, volumes and pressures. The model's
    components bound them too: a supply pressure caps the pressure (so the gas volume's floor
    rises to the volume at P_s), a bladder bound caps the gas volume, elastic cables are in
    series with the joint's springs."""
    lim = limits.resolved(params, components)
    r, S = params.pulley_radius, params.piston_area
    v_floor = max(
        lim.gas_volume_min,
        float(
            gas_volume(
                lim.pressure_max,
                params.gas_constant,
                params.hpa_volume,
                params.polytropic_exponent,
                components.static_gas_law,
            )
        ),
    )
    k_act = symmetric_actuator_stiffness(params, np.array([lim.gas_volume_max, v_floor]))
    lo, hi = stiffness_range(params, lim, components=components)
    room = (lim.gas_volume_max - v_floor) / (2 * S * r)
    x_room = min(params.mid_stroke - lim.stroke_min, lim.stroke_max - params.mid_stroke) / r
    row = {
        "actuator_stiffness_min": float(k_act[0]),
        "actuator_stiffness_max": float(k_act[1]),
        "joint_stiffness_min": lo,
        "joint_stiffness_max": hi,
        "joint_one_actuator_min": float(r**2 * k_act[0]),
        "joint_one_actuator_max": float(r**2 * k_act[1]),
        "stiffness_ratio": hi / lo,
        "passive_deflection_max": float(min(room, x_room)),
        "total_hpa_volume": 4 * params.hpa_volume,
        "precharge_pressure": params.precharge_pressure,
        "pressure_peak": float(
            gas_pressure(
                v_floor,
                params.gas_constant,
                params.hpa_volume,
                params.polytropic_exponent,
                "polytropic",
            )
        ),
    }
    for delta in deflections:
        d_lo, d_hi = stiffness_range(params, lim, delta, components)
        row[f"joint_stiffness_min@{delta:g}rad"] = d_lo
        row[f"joint_stiffness_max@{delta:g}rad"] = d_hi
    return row


def stiffness_curves(params: JointParameters, limits: Limits, points: int = 101) -> dict:
    """Figs. 5 and 6: stiffness against the compressed gas volume v0 − v (both chambers alike,
    mid-stroke) from 0 to v0 − v_min: one actuator K_j, the joint with one (r² K_j) and with two
    actuators (2 r² K_j)."""
    lim = limits.resolved(params)
    v0, r = params.hpa_volume, params.pulley_radius
    compressed = np.linspace(v0 - lim.gas_volume_max, v0 - lim.gas_volume_min, points)
    k = symmetric_actuator_stiffness(params, v0 - compressed)
    return {
        "compressed_volume": compressed,
        "actuator_stiffness": k,
        "joint_stiffness_one": r**2 * k,
        "joint_stiffness_two": 2 * r**2 * k,
    }
