"""The main job: every exported table of problems/stiffness_sweep.yaml, re-simulated by CasADi's
CVODES (not the collocation equations, and not the DOP853 the library itself uses), and every
limit re-checked at every row from the table's own columns with the formulas of
docs/physics.md#limits.

Stated tolerances: θ within 1e-4 rad, θ̇ within 1e-2 rad/s, oil volumes within 1e-6 v0 of the
re-simulation; limits within 1e-6 v0 (gas), 1e-6 m (stroke), 1e-6 q_max (flow), 1e-4 N (tension).
"""

from __future__ import annotations

import csv
import json

import casadi as ca
import numpy as np
import pytest

from bmvsa_ocp.export import read_table
from bmvsa_ocp.models import JointModel
from bmvsa_ocp.params import JointParameters

pytestmark = pytest.mark.slow  # `sweep_dir` (conftest.py) solves the whole sweep once


def cvodes_resimulation(table: dict, params: JointParameters) -> np.ndarray:
    model = JointModel()
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 4)
    ode = model.ode(x, u, 0.0, params.vector())  # the sweep has τ_ext = 0
    t = table["t"]
    h = np.diff(t)
    assert np.ptp(h) < 1e-12
    F = ca.integrator(
        "F",
        "cvodes",
        {"x": x, "p": u, "ode": ode},
        0.0,
        float(h[0]),
        {"abstol": 1e-14, "reltol": 1e-11},
    )
    cols = ("theta", "omega", "va11", "va12", "va21", "va22")
    X = np.vstack([table[c] for c in cols])
    U = np.vstack([table[c] for c in ("q11", "q12", "q21", "q22")])
    out = np.zeros_like(X)
    out[:, 0] = xk = X[:, 0]
    for k in range(len(t) - 1):
        xk = np.array(F(x0=xk, p=U[:, k])["xf"]).ravel()
        out[:, k + 1] = xk
    return out


def test_every_table_matches_an_independent_integration(sweep_dir):
    params = JointParameters()
    worst = np.zeros(3)
    for meta_path in sorted(sweep_dir.glob("*/metadata.json")):
        table = read_table(meta_path.parent / "trajectory.csv")
        X = np.vstack([table[c] for c in ("theta", "omega", "va11", "va12", "va21", "va22")])
        err = np.abs(cvodes_resimulation(table, params) - X)
        worst = np.maximum(worst, [err[0].max(), err[1].max(), err[2:].max()])
    assert worst[0] < 1e-4, worst
    assert worst[1] < 1e-2, worst
    assert worst[2] < 1e-6 * params.hpa_volume, worst


def test_every_row_respects_every_limit(sweep_dir):
    p = JointParameters()
    v_min, v_max, q_max = p.hpa_volume / 4, p.hpa_volume, 2.0e-3 / 60
    for meta_path in sorted(sweep_dir.glob("*/metadata.json")):
        t = read_table(meta_path.parent / "trajectory.csv")
        x1 = p.mid_stroke + p.pulley_radius * (t["theta"] - p.theta_mid)  # eq. 17
        x2 = p.mid_stroke - p.pulley_radius * (t["theta"] - p.theta_mid)
        dx = (x1 - p.mid_stroke, x2 - p.mid_stroke)
        S = p.piston_area
        v = [
            p.hpa_volume - t["va11"] - S * dx[0],
            p.hpa_volume - t["va12"] + S * dx[0],
            p.hpa_volume - t["va21"] - S * dx[1],
            p.hpa_volume - t["va22"] + S * dx[1],
        ]
        np.testing.assert_allclose(v, [t["v11"], t["v12"], t["v21"], t["v22"]], rtol=1e-9)
        assert min(map(np.min, v)) >= v_min - 1e-6 * p.hpa_volume
        assert max(map(np.max, v)) <= v_max + 1e-6 * p.hpa_volume
        assert min(x1.min(), x2.min()) >= -1e-6 and max(x1.max(), x2.max()) <= 0.15 + 1e-6
        q = np.abs([t["q11"], t["q12"], t["q21"], t["q22"]])
        assert q.max() <= q_max * (1 + 1e-6)
        assert min(t["T1"].min(), t["T2"].min()) >= -1e-4
        # rest to rest: the move ends where it should, at rest
        assert t["theta"][-1] == pytest.approx(np.pi / 2 + np.pi / 8, abs=1e-7)
        assert abs(t["omega"][-1]) < 1e-7


def test_summary_reports_misses_and_where_limits_cost_accuracy(sweep_dir):
    with open(sweep_dir / "summary.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 28
    assert all(r["valid"] == "True" for r in rows), [
        r["reason"] for r in rows if r["valid"] != "True"
    ]
    level = {r["case"]: float(r["problem.stiffness"]) for r in rows}
    miss = {r["case"]: float(r["stiffness_max_rel_error"]) for r in rows}
    for r in rows:
        k = level[r["case"]]
        if k < 17.30 or k > 276.83:  # outside the reachable range: reported, not dropped
            assert r["status"] == "target_missed"
            gap = (17.30 - k) / k if k < 17.30 else (k - 276.83) / k
            assert miss[r["case"]] >= gap - 1e-3
            assert r["reason"]
        else:
            assert r["status"] == "optimal"
    inside = [c for c in miss if 25 <= level[c] <= 265]
    ends = [c for c in miss if level[c] in (17.31, 276.8)]
    # at the ends of the range the gas-volume limits bind and cost accuracy ...
    assert min(miss[c] for c in ends) > 10 * np.median([miss[c] for c in inside])
    for c in ends:
        active = next(r["active_limits"] for r in rows if r["case"] == c)
        assert "gas_volume" in active
    meta = json.loads((sweep_dir / "stiffness=300__duration=1" / "metadata.json").read_text())
    assert meta["status"] == "target_missed" and meta["valid"] is True
