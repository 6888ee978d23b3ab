"""Gas with heat transfer to the accumulator wall (`model.gas_law: thermal`).

The gas temperature T of each chamber is a state (Pourmovahed & Otis' thermal time constant
model; docs/physics.md#gas-with-heat-transfer):

    dT/dt = (T_w − T)/τ_th − (γ − 1) (T / v) dv/dt,     P = C T / (T_w v)

with C = P0 v0 at the wall temperature T_w (so that at T = T_w the law is the paper's eq. 2)
and γ = 1.4 for nitrogen. τ_th → 0 gives the isothermal law (T stays T_w), τ_th → ∞ the
adiabatic one (P v^γ constant). Slow charging through the valves is then isothermal and fast
piston motion adiabatic: the fast stiffness is γ times the slow one, the slow one is eq. 4.
The energy stored is the gas's internal energy C T / (T_w (γ − 1)); the heat it gives to the
wall is C (T − T_w) / (T_w (γ − 1) τ_th) per second (`heat_flow`).
"""

from __future__ import annotations

from bmvsa_ocp.models.description import per_chamber

#: Ratio of specific heats of nitrogen, the precharge gas.
HEAT_CAPACITY_RATIO = 1.4
#: Wall (and precharge) temperature [K]: the temperature at which C = P0 v0 holds.
WALL_TEMPERATURE = 293.15


def states():
    """The four gas temperatures, one per chamber. Scaled by 10 K, the size of their
    excursions, not by their level (~300 K): scaled by the level, the SQP-RTI NMPC's first
    QP fails on a thermal model (measured, eigen-clip convexification)."""
    return per_chamber("Tg", "K", 10.0, "gas temperature")


def pressure(volume, temperature, C):
    """P = C T / (T_w v) [Pa]."""
    return C * temperature / (WALL_TEMPERATURE * volume)


def stiffness_term(volume, temperature, C):
    """−∂P/∂v at constant temperature [Pa/m³] (the slow, heat-exchanging stiffness)."""
    return C * temperature / (WALL_TEMPERATURE * volume**2)


def temperature_rate(volume, volume_rate, temperature, time_constant):
    """dT/dt [K/s] of one chamber (module docstring)."""
    relax = (WALL_TEMPERATURE - temperature) / time_constant
    return relax - (HEAT_CAPACITY_RATIO - 1) * temperature * volume_rate / volume


def internal_energy(temperature, C):
    """U = m c_v T = C T / (T_w (γ − 1)) [J], up to a constant."""
    return C * temperature / (WALL_TEMPERATURE * (HEAT_CAPACITY_RATIO - 1))


def heat_flow(temperature, C, time_constant):
    """Heat the gas gives to the wall [W]: −dU/dt of the relaxation term."""
    return (
        C * (temperature - WALL_TEMPERATURE) / (WALL_TEMPERATURE * (HEAT_CAPACITY_RATIO - 1))
    ) / time_constant


def effective_exponent(angular_frequency: float, time_constant: float) -> complex:
    """The polytropic exponent the gas shows to a small volume oscillation at
    `angular_frequency` [rad/s]: δP/P = −n δv/v with the temperature law linearised about the
    wall temperature, n = 1 + (γ − 1) jωτ_th/(1 + jωτ_th)
    (docs/physics.md#the-gas-as-a-design-choice). |n| runs from 1 (ωτ_th ≪ 1, isothermal) to
    γ (ωτ_th ≫ 1, adiabatic); Im n, the heat lost per cycle, is largest, (γ − 1)/2, at
    ωτ_th = 1."""
    s = 1j * angular_frequency * time_constant
    return 1 + (HEAT_CAPACITY_RATIO - 1) * s / (1 + s)
