"""The limits checked on a trajectory table, declared once, and their excursion at every row.

`LIMIT_CHECKS` says, for every limit of docs/physics.md#limits checked on a table (named as the
`Limits` field that holds its bound), which table columns it reads
(docs/outputs.md#trajectory-tables), its unit and on which side the bound is; `limit_excursions`
gives, per limit, the signed excursion at every row:
the worst over the limit's columns, positive outside the limit, zero exactly on it, negative
inside (its negative is the margin). Everything that reports limits is built on it: the trust
checks (`verify.limit_violations`, `gas_volume_margin`, `stroke_margin`), the closed-loop limit
monitor (`sim.monitor.limit_report`) and the OCP's active limits (`ocp.result.active_limits`).

The flow limit reads the flows applied (`q11`…`q22`) or, with `commanded=True`, what the
controller commanded (`q11_cmd`…, the closed-loop log's columns) where the table has them: a
table without commanded columns (an OCP table) is checked on its applied flows.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from bmvsa_ocp.params import Limits

GAS_COLUMNS = ("v11", "v12", "v21", "v22")
STROKE_COLUMNS = ("x1", "x2")
FLOW_COLUMNS = ("q11", "q12", "q21", "q22")
TENSION_COLUMNS = ("T1", "T2")
PRESSURE_COLUMNS = ("P11", "P12", "P21", "P22")


@dataclass(frozen=True)
class LimitCheck:
    """One limit checked on a table.

    `name` is the `Limits` field of the bound; `columns` the table columns it bounds; `side`
    `"min"` (values must stay ≥ the bound: excursion bound − value) or `"max"` (≤ the bound:
    value − bound); `magnitude` bounds |value| instead (the flows, either direction);
    `commanded` the columns that hold the commanded values, used instead of `columns` where a
    table has them and the caller asks for them.
    """

    name: str
    columns: tuple[str, ...]
    unit: str
    side: str
    magnitude: bool = False
    commanded: tuple[str, ...] | None = None

    def values(self, table: dict, commanded: bool = False) -> np.ndarray:
        """The bounded values, one row per column (|value| for a magnitude limit)."""
        names = self.columns
        if commanded and self.commanded is not None:
            pairs = zip(names, self.commanded, strict=True)
            names = tuple(cmd if cmd in table else name for name, cmd in pairs)
        missing = [n for n in names if n not in table]
        if missing:
            raise KeyError(f"limit {self.name!r} needs table column(s) {', '.join(missing)}")
        values = np.vstack([table[n] for n in names])
        return np.abs(values) if self.magnitude else values

    def excursion(self, table: dict, bound: float, commanded: bool = False) -> np.ndarray:
        """Signed excursion at every row, the worst over the columns (> 0 outside)."""
        values = self.values(table, commanded)
        exc = bound - values if self.side == "min" else values - bound
        return exc.max(axis=0)


#: Every limit checked on a table, in the order every report lists them.
LIMIT_CHECKS: tuple[LimitCheck, ...] = (
    LimitCheck("gas_volume_min", GAS_COLUMNS, "m^3", "min"),
    LimitCheck("gas_volume_max", GAS_COLUMNS, "m^3", "max"),
    LimitCheck("stroke_min", STROKE_COLUMNS, "m", "min"),
    LimitCheck("stroke_max", STROKE_COLUMNS, "m", "max"),
    LimitCheck(
        "flow_max",
        FLOW_COLUMNS,
        "m^3/s",
        "max",
        magnitude=True,
        commanded=tuple(f"{c}_cmd" for c in FLOW_COLUMNS),
    ),
    LimitCheck("tension_min", TENSION_COLUMNS, "N", "min"),
    LimitCheck("pressure_max", PRESSURE_COLUMNS, "Pa", "max"),
)

#: The checks by limit name.
LIMITS_BY_NAME: dict[str, LimitCheck] = {c.name: c for c in LIMIT_CHECKS}

#: Unit of every checked limit's excursion (that of its bound and its columns).
LIMIT_UNITS: dict[str, str] = {c.name: c.unit for c in LIMIT_CHECKS}


def limit_excursions(
    table: dict,
    limits: Limits,
    names: Iterable[str] | None = None,
    commanded: bool = False,
) -> dict[str, np.ndarray]:
    """{limit: signed excursion at every row} for `names` (default: every limit of
    `LIMIT_CHECKS`, in its order), from `limits` resolved (`Limits.resolved`). Only the columns
    of the limits asked for are read; `commanded`: the flow limit on the commanded flows where
    the table has them (module docstring)."""
    checks = LIMIT_CHECKS if names is None else tuple(_check(n) for n in names)
    out = {}
    for check in checks:
        bound = getattr(limits, check.name)
        if bound is None:
            raise ValueError(f"limit {check.name!r} is not resolved (use Limits.resolved)")
        out[check.name] = check.excursion(table, bound, commanded)
    return out


def worst(excursion: np.ndarray) -> float:
    """The largest excursion over all rows (> 0: the table leaves the limit somewhere)."""
    return float(np.max(excursion))


def margin(excursions: dict[str, np.ndarray], *names: str) -> float:
    """Smallest distance to the named limits over all rows (< 0: outside one of them): the
    negative of the worst excursion, exactly (+0.0 where a limit is exactly met)."""
    return float(min(0.0 - np.max(excursions[n]) for n in names))


def _check(name: str) -> LimitCheck:
    try:
        return LIMITS_BY_NAME[name]
    except KeyError:
        known = ", ".join(LIMITS_BY_NAME)
        raise KeyError(f"unknown limit {name!r}; known: {known}") from None
