"""Limit monitor: for every limit (docs/physics.md#limits), the time a log spends outside it and the
worst excursion. The paper's controller has no constraint handling; this is where that shows."""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.excursions import LIMIT_UNITS, LIMITS_BY_NAME, limit_excursions
from bmvsa_ocp.params import JointParameters, Limits


def _excursions(table: dict, lim: Limits) -> dict[str, tuple[np.ndarray, str]]:
    """Per limit: the excursion at every row (≤ 0 inside) and its unit; the flow limit on the
    flows commanded where the log has them (`excursions.limit_excursions`)."""
    exc = limit_excursions(table, lim, commanded=True)
    return {name: (e, _unit(name)) for name, e in exc.items()}


def _unit(name: str) -> str:
    commanded = LIMITS_BY_NAME[name].commanded is not None
    return LIMIT_UNITS[name] + (" (commanded)" if commanded else "")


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
