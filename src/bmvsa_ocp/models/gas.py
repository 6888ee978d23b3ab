"""Pressure laws of the gas fraction in a hydropneumatic accumulator (eq. 2).

Both laws share C = P0 v0, so `isothermal` equals `polytropic` with n = 1 (the paper):
    isothermal:  P = C / v                       (eq. 2)
    polytropic:  P = P0 (v0 / v)^n,  P0 = C / v0
Every function works on CasADi symbols and on floats alike.
"""

from __future__ import annotations

import casadi as ca

GAS_LAWS = ("isothermal", "polytropic")
#: Why the polytropic exponent n is no design field (of a study or a co-design): only the
#: retired polytropic law reads it. How close the gas stays to isothermal (n = 1) or adiabatic
#: (n = γ = 1.4, nitrogen) is set by the accumulator's heat exchange, τ_th of gas_law: thermal
#: (docs/physics.md#the-gas-as-a-design-choice).
EXPONENT_NOT_A_DESIGN = (
    "polytropic_exponent is no design field: no gas law of an input file uses it (the "
    "polytropic law is retired). How close the gas stays to isothermal (n = 1) or adiabatic "
    "(n = γ = 1.4, nitrogen) is the accumulator's heat exchange: vary thermal_time_constant [s] "
    "(in a design study whose task has gas_law: thermal, or as a co-design variable with "
    "model.gas_law: thermal)"
)


def _check(law: str) -> None:
    if law not in GAS_LAWS:
        raise ValueError(f"unknown gas law {law!r}; expected one of {GAS_LAWS}")


def gas_pressure(volume, C, v0, n, law: str = "isothermal"):
    """Gas pressure [Pa] at gas volume `volume` [m³]."""
    _check(law)
    if law == "isothermal":
        return C / volume
    return (C / v0) * (v0 / volume) ** n


def gas_stiffness_term(volume, C, v0, n, law: str = "isothermal"):
    """−dP/dv [Pa/m³]: n P / v. Multiplied by S² it is one chamber's share of K (eq. 4)."""
    _check(law)
    if law == "isothermal":
        return C / volume**2
    return n * gas_pressure(volume, C, v0, n, law) / volume


def gas_energy(volume, C, v0, n, law: str = "isothermal"):
    """Potential energy stored in the gas, U(v) with dU/dv = −P, up to a constant [J].

    Isothermal: U = −C ln v (docs/physics.md#one-actuator); polytropic (n ≠ 1): U = C v0^(n−1)
    v^(1−n) / (n − 1).
    """
    _check(law)
    if law == "isothermal":
        return -C * ca.log(volume)
    return C * v0 ** (n - 1) * volume ** (1 - n) / (n - 1)


def gas_volume(pressure, C, v0, n, law: str = "isothermal"):
    """Inverse of `gas_pressure`: the gas volume [m³] at `pressure` [Pa]."""
    _check(law)
    if law == "isothermal":
        return C / pressure
    return v0 * ((C / v0) / pressure) ** (1.0 / n)
