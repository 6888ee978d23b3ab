"""The one declaration of the limits checked on a table (`excursions`) and its consumers: the
trust checks (`verify`), the closed-loop monitor (`sim.monitor`) and the OCP's active limits
(`ocp.result`), on hand-made tables whose excursions are known exactly (binary fractions)."""

from __future__ import annotations

import math
from dataclasses import fields
from types import SimpleNamespace

import numpy as np
import pytest

from bmvsa_ocp.excursions import (
    LIMIT_CHECKS,
    LIMIT_UNITS,
    limit_excursions,
    margin,
    worst,
)
from bmvsa_ocp.ocp.result import active_limits
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.sim.monitor import left, limit_report
from bmvsa_ocp.verify import gas_volume_margin, limit_violations, stroke_margin

P = JointParameters()
#: Resolved already (no default left open), so `resolved(P)` returns the same bounds.
LIM = Limits(
    gas_volume_min=0.25,
    gas_volume_max=1.0,
    stroke_min=0.0,
    stroke_max=0.5,
    flow_max=2.0,
    tension_min=1.0,
    pressure_max=8.0,
)
ORDER = (
    "gas_volume_min",
    "gas_volume_max",
    "stroke_min",
    "stroke_max",
    "flow_max",
    "tension_min",
    "pressure_max",
)


def hand_table() -> dict[str, np.ndarray]:
    """Three rows at t = 0, 0.5, 1.5 s; each limit inside at row 0 and, at rows 1 and 2, left
    or exactly met (the comments give the per-row excursions)."""
    a = np.array
    return {
        "t": a([0.0, 0.5, 1.5]),
        # gas_volume_min: −0.25, +0.125, 0 (met); gas_volume_max: −0.25, −0.25, +0.25
        "v11": a([0.5, 0.125, 0.25]),
        "v12": a([0.5, 0.5, 1.25]),
        "v21": a([0.75, 0.75, 0.75]),
        "v22": a([0.5, 0.5, 0.5]),
        # stroke_min: −0.25, 0 (met), +0.125; stroke_max: −0.25, 0 (met), +0.125
        "x1": a([0.25, 0.5, 0.625]),
        "x2": a([0.25, 0.0, -0.125]),
        # flow_max (applied, |q|): −1, +0.5, 0 (met)
        "q11": a([0.0, -2.5, 1.0]),
        "q12": a([0.5, 0.0, 2.0]),
        "q21": a([0.0, 0.0, 0.0]),
        "q22": a([-1.0, 0.0, 0.0]),
        # tension_min: −1, +0.5, 0 (met)
        "T1": a([2.0, 0.5, 1.0]),
        "T2": a([3.0, 3.0, 4.0]),
        # pressure_max: −4, 0 (met), +2
        "P11": a([1.0, 1.0, 1.0]),
        "P12": a([4.0, 8.0, 10.0]),
        "P21": a([2.0, 2.0, 2.0]),
        "P22": a([3.0, 3.0, 3.0]),
    }


EXPECTED_ROWS = {
    "gas_volume_min": [-0.25, 0.125, 0.0],
    "gas_volume_max": [-0.25, -0.25, 0.25],
    "stroke_min": [-0.25, 0.0, 0.125],
    "stroke_max": [-0.25, 0.0, 0.125],
    "flow_max": [-1.0, 0.5, 0.0],
    "tension_min": [-1.0, 0.5, 0.0],
    "pressure_max": [-4.0, 0.0, 2.0],
}


def on_the_limits() -> dict[str, np.ndarray]:
    """Inside every limit, and exactly on each bound at some row."""
    a = np.array
    return {
        "t": a([0.0, 1.0, 2.0]),
        "v11": a([0.25, 0.5, 0.5]),
        "v12": a([0.5, 1.0, 0.5]),
        "v21": a([0.5, 0.5, 0.5]),
        "v22": a([0.5, 0.5, 0.5]),
        "x1": a([0.0, 0.25, 0.25]),
        "x2": a([0.25, 0.25, 0.5]),
        "q11": a([-2.0, 0.0, 0.0]),
        "q12": a([0.0, 1.0, 0.0]),
        "q21": a([0.0, 0.0, 2.0]),
        "q22": a([0.0, 0.0, 0.0]),
        "T1": a([1.0, 2.0, 2.0]),
        "T2": a([2.0, 2.0, 1.0]),
        "P11": a([8.0, 1.0, 1.0]),
        "P12": a([1.0, 1.0, 1.0]),
        "P21": a([1.0, 1.0, 8.0]),
        "P22": a([1.0, 1.0, 1.0]),
    }


def ocp(limits: Limits = LIM, params: JointParameters = P):
    """What `active_limits` reads of a `JointOcp`: its resolved limits and its parameters."""
    return SimpleNamespace(limits=limits.resolved(params), params=params)


def test_the_declaration_names_the_limits_fields_in_their_order():
    names = tuple(c.name for c in LIMIT_CHECKS)
    assert names == ORDER
    limit_fields = [f.name for f in fields(Limits)]
    assert [n for n in limit_fields if n in names] == list(names)  # the Limits field order
    assert LIMIT_UNITS == {
        "gas_volume_min": "m^3",
        "gas_volume_max": "m^3",
        "stroke_min": "m",
        "stroke_max": "m",
        "flow_max": "m^3/s",
        "tension_min": "N",
        "pressure_max": "Pa",
    }


def test_per_row_excursions_of_every_limit():
    exc = limit_excursions(hand_table(), LIM)
    assert list(exc) == list(ORDER)
    for name, rows in EXPECTED_ROWS.items():
        np.testing.assert_array_equal(exc[name], rows, err_msg=name)


def test_verify_reports_the_worst_excursion_and_the_margins():
    table = hand_table()
    violations = limit_violations(table, LIM, P)
    assert list(violations) == list(ORDER)
    assert violations == {
        "gas_volume_min": 0.125,
        "gas_volume_max": 0.25,
        "stroke_min": 0.125,
        "stroke_max": 0.125,
        "flow_max": 0.5,
        "tension_min": 0.5,
        "pressure_max": 2.0,
    }
    assert gas_volume_margin(table, LIM) == -0.25  # the larger of the two excursions
    assert stroke_margin(table, LIM) == -0.125


def test_monitor_reports_time_outside_worst_excursion_and_first_time():
    report = limit_report(hand_table(), LIM, P)
    assert list(report) == list(ORDER)
    # row k stands for [t_k, t_k+1): 0.5 s, 1 s, and nothing for the last row
    expected = {
        "gas_volume_min": (1.0, 0.125, 0.5),
        "gas_volume_max": (0.0, 0.25, 1.5),
        "stroke_min": (0.0, 0.125, 1.5),  # met exactly at row 1: not outside
        "stroke_max": (0.0, 0.125, 1.5),
        "flow_max": (1.0, 0.5, 0.5),
        "tension_min": (1.0, 0.5, 0.5),
        "pressure_max": (0.0, 2.0, 1.5),
    }
    for name, (time_outside, worst_exc, first) in expected.items():
        rec = report[name]
        assert (rec["time_outside"], rec["worst_excursion"], rec["first_time"]) == (
            time_outside,
            worst_exc,
            first,
        ), name
        assert left(rec)
    assert report["flow_max"]["unit"] == "m^3/s (commanded)"
    assert report["tension_min"]["unit"] == "N"


def test_a_limit_exactly_met_is_not_left_and_binds():
    table = on_the_limits()
    exc = limit_excursions(table, LIM)
    assert all(worst(e) == 0.0 for e in exc.values())
    assert set(limit_violations(table, LIM, P).values()) == {0.0}
    for value in (gas_volume_margin(table, LIM), stroke_margin(table, LIM)):
        assert value == 0.0 and math.copysign(1.0, value) == 1.0  # +0.0, as v.min() − v_min
    for rec in limit_report(table, LIM, P).values():
        assert rec["time_outside"] == 0.0 and rec["worst_excursion"] == 0.0
        assert rec["first_time"] is None and not left(rec)
    every = ["gas_volume_min", "gas_volume_max", "stroke", "flow_max", "tension_min"]
    assert active_limits(ocp(), table) == every  # margin 0 < rel × scale: binding
    assert active_limits(ocp(), table, rel=0.0) == []  # but not strictly inside by 0


def test_active_limits_use_each_limits_scale():
    """A margin of a tenth of its threshold rel × scale (scales v0, 0.1 m, q_max, 10 N) binds;
    ten times the threshold does not."""
    p = JointParameters()
    lim = Limits(flow_max=1e-4, stroke_max=0.15, tension_min=1.0).resolved(p)
    v0 = p.hpa_volume
    n = 2
    for factor, expected in ((0.1, True), (10.0, False)):
        d = factor * 1e-4
        table = {
            "v11": np.full(n, lim.gas_volume_min + d * v0),
            "v12": np.full(n, lim.gas_volume_max - d * v0),
            "v21": np.full(n, 0.5 * (lim.gas_volume_min + lim.gas_volume_max)),
            "v22": np.full(n, 0.5 * (lim.gas_volume_min + lim.gas_volume_max)),
            "x1": np.full(n, lim.stroke_min + d * 0.1),
            "x2": np.full(n, 0.075),
            "q11": np.full(n, -(1 - d) * lim.flow_max),
            "q12": np.zeros(n),
            "q21": np.zeros(n),
            "q22": np.zeros(n),
            "T1": np.full(n, lim.tension_min + d * 10),
            "T2": np.full(n, 50.0),
        }  # no pressure columns: active_limits does not read them
        active = active_limits(ocp(lim, p), table)
        if expected:
            assert active == [
                "gas_volume_min",
                "gas_volume_max",
                "stroke",
                "flow_max",
                "tension_min",
            ]
        else:
            assert active == []


def test_flows_applied_for_verify_commanded_for_the_monitor():
    table = hand_table()
    table.update({f"{c}_cmd": 2 * table[c] for c in ("q11", "q12", "q21", "q22")})
    np.testing.assert_array_equal(limit_excursions(table, LIM)["flow_max"], [-1.0, 0.5, 0.0])
    commanded = limit_excursions(table, LIM, commanded=True)["flow_max"]
    np.testing.assert_array_equal(commanded, [0.0, 3.0, 2.0])  # |2 q| − 2
    assert limit_violations(table, LIM, P)["flow_max"] == 0.5
    rec = limit_report(table, LIM, P)["flow_max"]
    assert (rec["worst_excursion"], rec["time_outside"], rec["first_time"]) == (3.0, 1.0, 0.5)


def test_a_table_without_optional_columns_is_checked_as_before():
    table = hand_table()  # no commanded flows (an OCP table): the monitor checks the applied
    rec = limit_report(table, LIM, P)["flow_max"]
    assert rec["worst_excursion"] == 0.5
    table["q12_cmd"] = np.array([0.0, 0.0, 5.0])  # one commanded column: used, others applied
    exc = limit_excursions(table, LIM, commanded=True)["flow_max"]
    np.testing.assert_array_equal(exc, [-1.0, 0.5, 3.0])
    gas_only = {c: table[c] for c in ("v11", "v12", "v21", "v22")}  # margins read only theirs
    assert gas_volume_margin(gas_only, LIM) == -0.25
    assert stroke_margin({"x1": table["x1"], "x2": table["x2"]}, LIM) == -0.125
    names = ("tension_min",)
    assert list(limit_excursions({"T1": table["T1"], "T2": table["T2"]}, LIM, names)) == [
        "tension_min"
    ]


def test_missing_columns_unknown_limits_and_unresolved_limits_say_so():
    table = hand_table()
    del table["T2"]
    with pytest.raises(KeyError, match=r"tension_min.*T2"):
        limit_excursions(table, LIM)
    with pytest.raises(KeyError, match="unknown limit 'stroke'"):
        limit_excursions(table, LIM, ("stroke",))
    with pytest.raises(ValueError, match="not resolved"):
        limit_excursions(table, Limits(), ("gas_volume_min",))
    assert margin(limit_excursions(table, LIM, ("pressure_max",)), "pressure_max") == -2.0


def test_verify_monitor_and_result_agree_on_a_random_table(rng):
    """The three consumers agree with each other and with the formulas each of them had before
    the one declaration (kept here, written out, as the reference)."""
    lim = Limits(gas_pressure_min_ratio=1.1, tension_min=0.5).resolved(P)
    n = 400
    v0, qm = P.hpa_volume, lim.flow_max
    table = {"t": np.cumsum(rng.uniform(1e-3, 2e-3, n))}
    for c in ("v11", "v12", "v21", "v22"):
        table[c] = rng.uniform(0.2 * v0, 1.05 * v0, n)
    for c in ("x1", "x2"):
        table[c] = rng.uniform(-0.01, 0.16, n)
    for c in ("q11", "q12", "q21", "q22"):
        table[c] = rng.uniform(-1.1 * qm, 1.1 * qm, n)
    for c in ("T1", "T2"):
        table[c] = rng.uniform(-5.0, 50.0, n)
    for c in ("P11", "P12", "P21", "P22"):
        table[c] = rng.uniform(1e6, 1.1 * lim.pressure_max, n)
    v = np.vstack([table[c] for c in ("v11", "v12", "v21", "v22")])
    x = np.vstack([table["x1"], table["x2"]])
    q = np.vstack([table[c] for c in ("q11", "q12", "q21", "q22")])
    T = np.vstack([table["T1"], table["T2"]])
    Pr = np.vstack([table[c] for c in ("P11", "P12", "P21", "P22")])
    reference = {
        "gas_volume_min": (lim.gas_volume_min - v).max(axis=0),
        "gas_volume_max": (v - lim.gas_volume_max).max(axis=0),
        "stroke_min": (lim.stroke_min - x).max(axis=0),
        "stroke_max": (x - lim.stroke_max).max(axis=0),
        "flow_max": (np.abs(q) - lim.flow_max).max(axis=0),
        "tension_min": (lim.tension_min - T).max(axis=0),
        "pressure_max": (Pr - lim.pressure_max).max(axis=0),
    }
    exc = limit_excursions(table, lim)
    for name, rows in reference.items():
        np.testing.assert_array_equal(exc[name], rows, err_msg=name)
        assert worst(rows) > 0  # the random table leaves every limit somewhere

    violations = limit_violations(table, lim, P)
    report = limit_report(table, lim, P)
    assert list(violations) == list(report) == list(ORDER)
    for name in ORDER:
        assert violations[name] == report[name]["worst_excursion"] == worst(exc[name])
    assert gas_volume_margin(table, lim) == float(
        min(v.min() - lim.gas_volume_min, lim.gas_volume_max - v.max())
    )
    assert stroke_margin(table, lim) == float(
        min(x.min() - lim.stroke_min, lim.stroke_max - x.max())
    )
    assert gas_volume_margin(table, lim) == -max(
        violations["gas_volume_min"], violations["gas_volume_max"]
    )
    assert active_limits(ocp(lim), table) == [
        "gas_volume_min",
        "gas_volume_max",
        "stroke",
        "flow_max",
        "tension_min",
    ]
