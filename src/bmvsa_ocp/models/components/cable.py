"""Elastic, pull-only cables (`model.cable: {stiffness}`).

The pistons and the link become separate degrees of freedom. Cable j's stretch beyond the
rigid kinematics (eq. 17) is s1 = x1 − x0 − r (θ − θ0), s2 = x2 − x0 + r (θ − θ0); its tension
T_j = max(T_pre + k_c s_j, 0) (a cable only pulls; smoothed by `smoothing` [N] in the model,
so that it has derivatives). Piston j: m ẍ_j = F_j − k_v ẋ_j − F_f − (T_j − T_pre), link:
J_link θ̈ = r (T1 − T2) + τ_ext + τ_g: the link needs its own inertia. With the oil held, each
side is the gas spring in series with the cable, 1/K_side = 1/(r² K_j) + 1/(k_c r²); k_c → ∞ is
the paper's rigid cable. Steel rope ≈ 1e6 N/m, synthetic cord ≈ 1e5 N/m.
"""

from __future__ import annotations

import casadi as ca
from pydantic import BaseModel, ConfigDict, Field

from bmvsa_ocp.models.description import Variable


class ElasticCable(BaseModel):
    """Both cables (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    stiffness: float = Field(gt=0, description="k_c [N/m]")
    smoothing: float = Field(0.01, gt=0, description="width of the smooth max(T, 0) [N]")


def states() -> tuple[Variable, ...]:
    """Piston positions and velocities, now degrees of freedom of their own."""
    return (
        Variable("x1", "m", 0.1, "piston 1 position"),
        Variable("xd1", "m/s", 0.1, "piston 1 velocity"),
        Variable("x2", "m", 0.1, "piston 2 position"),
        Variable("xd2", "m/s", 0.1, "piston 2 velocity"),
    )


def tension(cable: ElasticCable, stretch, pretension):
    """T = max(T_pre + k_c s, 0), smooth [N]."""
    z = pretension + cable.stiffness * stretch
    return 0.5 * (z + ca.sqrt(z**2 + cable.smoothing**2))


def series(gas_stiffness, cable: ElasticCable):
    """A gas spring K_j [N/m] in series with the cable: K_j k_c / (K_j + k_c) [N/m]."""
    return gas_stiffness * cable.stiffness / (gas_stiffness + cable.stiffness)
