"""How far the ideal-gas law is from real nitrogen, with CoolProp (optional: `pip install
bmvsa-ocp[realgas]`).

Every gas law of the model is ideal, P v = m R T. Nitrogen departs from it by its
compressibility Z = P v / (m R T): at 20 °C, Z = 0.996 at 2 and at 8 MPa and 1.052 at 20 MPa
(CoolProp), so the ideal law's pressure at a given volume and temperature is off by Z − 1: a
few per cent at the top of a 20 MPa accumulator, under half a per cent below 10 MPa. The model
card (`bmvsa-ocp info`) reports it at the file's highest pressure.
"""

from __future__ import annotations

from bmvsa_ocp.models.components.thermal import WALL_TEMPERATURE


def compressibility(pressure: float, temperature: float = WALL_TEMPERATURE) -> float | None:
    """Z of nitrogen at `pressure` [Pa] and `temperature` [K]; None without CoolProp."""
    try:
        from CoolProp.CoolProp import PropsSI
    except ImportError:
        return None
    return float(PropsSI("Z", "P", float(pressure), "T", float(temperature), "Nitrogen"))


def ideal_gas_error(pressure: float, temperature: float = WALL_TEMPERATURE) -> dict:
    """The ideal law's relative pressure error Z − 1 at (pressure, temperature), or why it
    cannot be given (CoolProp missing)."""
    z = compressibility(pressure, temperature)
    if z is None:
        return {"available": False, "note": "install CoolProp: pip install bmvsa-ocp[realgas]"}
    return {
        "available": True,
        "pressure": float(pressure),
        "temperature": float(temperature),
        "compressibility": z,
        "ideal_gas_error": z - 1.0,
    }
