"""Seal friction of each piston (`model.friction: {coulomb, stribeck, stribeck_velocity,
viscous}`), a Stribeck law:

    F_f(ẋ) = [F_c + (F_s − F_c) exp(−(ẋ/v_s)²)] sgn(ẋ) + σ ẋ

with sgn smoothed as tanh(ẋ/ε) (`smoothing_velocity` ε, so that the OCP and the NMPC see a
smooth law; a plant may be given a smaller ε, a sharper law). F_s (`stribeck`) is the breakaway
force: a rigid-cable joint does not move under a moment below 2 r F_s. Hydraulic seals of
20 mm pistons have F_c ≈ 10–50 N, which is 2 r F_c ≈ 1–5 N m at the joint.
"""

from __future__ import annotations

import casadi as ca
from pydantic import BaseModel, ConfigDict, Field, model_validator


class SealFriction(BaseModel):
    """Friction of one piston's seals (module docstring); the same for both pistons."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    coulomb: float = Field(ge=0, description="F_c [N]")
    stribeck: float | None = Field(None, ge=0, description="breakaway F_s [N], default F_c")
    stribeck_velocity: float = Field(0.01, gt=0, description="v_s [m/s]")
    viscous: float = Field(0.0, ge=0, description="σ [N s/m]")
    smoothing_velocity: float = Field(1e-3, gt=0, description="ε of tanh(ẋ/ε) [m/s]")

    @model_validator(mode="after")
    def _breakaway_above_coulomb(self):
        if self.stribeck is not None and self.stribeck < self.coulomb:
            raise ValueError(f"stribeck ({self.stribeck} N) must be ≥ coulomb ({self.coulomb} N)")
        return self

    @property
    def breakaway(self) -> float:
        """F_s [N]."""
        return self.coulomb if self.stribeck is None else self.stribeck


def force(friction: SealFriction, velocity):
    """F_f(ẋ) [N], opposing the motion (module docstring)."""
    fc, fs = friction.coulomb, friction.breakaway
    level = fc + (fs - fc) * ca.exp(-((velocity / friction.stribeck_velocity) ** 2))
    return level * ca.tanh(velocity / friction.smoothing_velocity) + friction.viscous * velocity
