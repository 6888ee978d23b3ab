"""Limit monitor: for every limit of DESIGN.md, the time a log spends outside it and the worst
excursion. The paper's controller has no constraint handling; this is where that shows."""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.verify import GAS_COLUMNS, INPUT_COLUMNS, PRESSURE_COLUMNS


def _excursions(table: dict, lim: Limits) -> dict[str, tuple[np.ndarray, str]]:
    """Per limit: the excursion at every row (≤ 0 inside) and its unit."""
    v = np.vstack([table[c] for c in GAS_COLUMNS])
    x = np.vstack([table["x1"], table["x2"]])
    q_cmd = np.vstack([table.get(f"{c}_cmd", table[c]) for c in INPUT_COLUMNS])
    T = np.vstack([table["T1"], table["T2"]])
    P = np.vstack([table[c] for c in PRESSURE_COLUMNS])
    return {
        "gas_volume_min": ((lim.gas_volume_min - v).max(axis=0), "m^3"),
        "gas_volume_max": ((v - lim.gas_volume_max).max(axis=0), "m^3"),
        "stroke_min": ((lim.stroke_min - x).max(axis=0), "m"),
        "stroke_max": ((x - lim.stroke_max).max(axis=0), "m"),
        "flow_max": ((np.abs(q_cmd) - lim.flow_max).max(axis=0), "m^3/s (commanded)"),
        "tension_min": ((lim.tension_min - T).max(axis=0), "N"),
        "pressure_max": ((P - lim.pressure_max).max(axis=0), "Pa"),
    }


def limit_report(table: dict, limits: Limits, params: JointParameters) -> dict[str, dict]:
    """{limit: {time_outside [s], worst_excursion, unit, first_time [s] or None}}."""
    lim = limits.resolved(params)
    t = np.asarray(table["t"], dtype=float)
    dt = np.append(np.diff(t), 0.0)  # row k stands for [t_k, t_k+1)
    report = {}
    for name, (exc, unit) in _excursions(table, lim).items():
        out = exc > 0
        report[name] = {
            "time_outside": float(np.sum(dt[out])),
            "worst_excursion": float(max(exc.max(), 0.0)),
            "unit": unit,
            "first_time": float(t[out][0]) if out.any() else None,
        }
    return report


def left(record: dict) -> bool:
    """Whether a log left the limit of this `limit_report` record at any row (also at its last
    row, which stands for no time: a run stopped there)."""
    return record["first_time"] is not None
