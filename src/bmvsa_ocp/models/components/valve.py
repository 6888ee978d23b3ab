"""Proportional valves with orifice flow (`model.valve: {type: orifice, …}`).

One valve per HPA line, as in the paper. The input becomes the spool command u_cmd ∈ [−1, 1];
the spool follows it with a first-order lag, τ_v u̇ = u_cmd − u, τ_v = 1/(2π f_bw) (`bandwidth`
in Hz; none: the spool is the command). A `deadband` d (fraction of the spool travel, overlap)
makes |u| ≤ d close the valve; beyond it the opening is (|u| − d)/(1 − d). Orifice law: u > 0
connects the line to the supply, q = K_v u √(P_s − P); u < 0 to the tank, q = K_v u √(P − P_t);
K_v = q_rated / √Δp_rated. Near Δp → 0 the root has a laminar region,
√Δp ≈ Δp / (Δp² + p_cr²)^¼, which keeps the law smooth and lets the flow reverse above the
supply pressure (a chamber cannot be charged above P_s: this caps the joint stiffness at
4 r² S² P_s² / C). The side is chosen smoothly, u (σ(u) √(P_s − P) + (1 − σ(u)) √(P − P_t)) with
σ(u) = (1 + tanh(u/ε))/2, so that u = 0 is exactly no flow.
"""

from __future__ import annotations

from typing import Literal

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from bmvsa_ocp.models.description import Variable, per_chamber

#: Width of the smooth supply/tank switch in spool units, and of the smooth deadband.
SPOOL_SMOOTHING = 1e-3
#: Pressure drop below which the orifice flow turns laminar [Pa].
LAMINAR_PRESSURE_DROP = 1e4


class IdealValve(BaseModel):
    """The paper's valve: an ideal flow source, the input is the flow q [m³/s]."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    type: Literal["ideal"] = "ideal"


class OrificeValve(BaseModel):
    """A proportional valve: spool command in, orifice flow out (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    type: Literal["orifice"] = "orifice"
    supply_pressure: float = Field(gt=0, description="P_s [Pa]")
    tank_pressure: float = Field(0.0, ge=0, description="P_t [Pa]")
    rated_flow: float = Field(gt=0, description="q_rated at full opening [m³/s]")
    rated_pressure_drop: float = Field(3.5e6, gt=0, description="Δp_rated [Pa]")
    bandwidth: float | None = Field(
        None, gt=0, description="spool bandwidth f_bw [Hz]; null: the spool is the command"
    )
    deadband: float = Field(0.0, ge=0, lt=0.5, description="spool overlap, fraction of travel")

    @property
    def flow_coefficient(self) -> float:
        """K_v = q_rated / √Δp_rated [m³/(s √Pa)]."""
        return self.rated_flow / np.sqrt(self.rated_pressure_drop)

    @property
    def time_constant(self) -> float | None:
        """τ_v = 1/(2π f_bw) [s], None without a spool lag."""
        return None if self.bandwidth is None else 1.0 / (2 * np.pi * self.bandwidth)

    @property
    def flow_max(self) -> float:
        """The largest flow the valve can pass [m³/s], full open against the tank pressure."""
        return self.flow_coefficient * np.sqrt(self.supply_pressure - self.tank_pressure)


def inputs():
    """Spool commands, one per line, bounded by construction."""
    return per_chamber("spool_cmd", "1", 1.0, "valve spool command", bounds=(-1.0, 1.0))


def states(valve: OrificeValve) -> tuple[Variable, ...]:
    """Spool positions when the spool lags its command; none otherwise."""
    return per_chamber("spool", "1", 1.0, "valve spool position") if valve.bandwidth else ()


def _smooth_max0(z):
    return 0.5 * (z + ca.sqrt(z**2 + SPOOL_SMOOTHING**2))


def opening(spool, deadband: float):
    """Effective opening of a spool position: the deadband removed, smoothly."""
    if deadband == 0:
        return spool
    return (_smooth_max0(spool - deadband) - _smooth_max0(-spool - deadband)) / (1 - deadband)


def _root(dp):
    """Signed √Δp with a laminar region below `LAMINAR_PRESSURE_DROP`."""
    return dp / (dp**2 + LAMINAR_PRESSURE_DROP**2) ** 0.25


def flow(valve: OrificeValve, spool, line_pressure):
    """Flow into the line [m³/s] at spool position u and line pressure P (module docstring)."""
    u = opening(spool, valve.deadband)
    side = 0.5 * (1 + ca.tanh(u / SPOOL_SMOOTHING))
    to_supply = _root(valve.supply_pressure - line_pressure)
    to_tank = _root(line_pressure - valve.tank_pressure)
    return valve.flow_coefficient * u * (side * to_supply + (1 - side) * to_tank)


def spool_rate(valve: OrificeValve, spool, command):
    """du/dt = (u_cmd − u)/τ_v [1/s]."""
    return (command - spool) / valve.time_constant


def spool_for_flow(valve: OrificeValve, flow_wanted, line_pressure) -> np.ndarray:
    """The steady spool command that passes `flow_wanted` at `line_pressure`: the orifice law
    inverted (turbulent region), the deadband added back, clipped to [−1, 1]. What a valve
    driver does for a controller that commands flows."""
    q = np.asarray(flow_wanted, dtype=float)
    P = np.asarray(line_pressure, dtype=float)
    drop = np.where(q >= 0, valve.supply_pressure - P, P - valve.tank_pressure)
    opening_needed = q / (valve.flow_coefficient * np.sqrt(np.maximum(drop, 1.0)))
    u = np.sign(opening_needed) * (
        np.abs(opening_needed) * (1 - valve.deadband)
        + valve.deadband * (np.abs(opening_needed) > 0)
    )
    return np.clip(u, -1.0, 1.0)
