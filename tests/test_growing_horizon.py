"""A horizon of growing intervals (`nmpc.horizon_duration`, issue 12 item 1): 1 kHz control
that still looks 100 ms ahead with N = 20.

The intervals grow geometrically from one sample time (`horizon_intervals`); the warm start
moves by one sample, not one interval (`DirectCollocation.shift_sources`): the late nodes,
whose intervals are many samples long, keep their own values. On the uniform grid that map
is the one-interval shift itself."""

from __future__ import annotations

import math
import tempfile
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.control.nmpc import NmpcController, NmpcSettings, horizon_intervals
from bmvsa_ocp.ocp import jit
from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulations


def test_the_intervals_grow_from_one_sample_to_the_horizon():
    lengths = horizon_intervals(1e-3, 20, 0.1)
    assert lengths[0] == 1e-3
    assert lengths.sum() == pytest.approx(0.1, rel=1e-12)
    growth = lengths[1:] / lengths[:-1]
    assert np.allclose(growth, growth[0]) and 1.1 < growth[0] < 1.2
    assert np.array_equal(horizon_intervals(5e-3, 20, None), np.full(20, 5e-3))
    assert np.array_equal(horizon_intervals(5e-3, 20, 0.1), np.full(20, 5e-3))
    with pytest.raises(ValueError, match="shorter than horizon × sample_time"):
        horizon_intervals(5e-3, 20, 0.05)


def test_the_sample_shift_on_a_uniform_grid_is_the_one_interval_shift():
    """`set_shift(dt)` on the uniform grid gives exactly the default shift's index map."""
    c = NmpcController(_Reference(), settings=NmpcSettings(jit=False, horizon=8))
    dc = c.dc
    w = np.arange(dc.n_var, dtype=float)
    g = np.arange(dc._n_g, dtype=float)
    before = [np.array(v).ravel() for v in dc._shift_fn(w, w, g)]
    dc.set_shift(c.sample_time, c._data.duration, None)
    after = [np.array(v).ravel() for v in dc._shift_fn(w, w, g)]
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)


def test_on_growing_intervals_late_nodes_keep_their_values():
    """One sample ahead on a 1 ms → 13.8 ms grid: node 0 takes node 1 (exactly one sample
    on), the last nodes their own, and every node the old node nearest to t_j + dt."""
    s = NmpcSettings(jit=False, sample_time=1e-3, horizon_duration=0.1)
    c = NmpcController(_Reference(), settings=s)
    nodes, intervals = c.dc.shift_sources(1e-3, c._data.duration, c._data.interval_fractions)
    tb = c._node_offsets
    assert nodes[0] == 1 and nodes[-1] == c.dc.N and intervals[0] == 1
    assert np.all(np.diff(nodes) >= 0) and np.all(nodes[1:] - np.arange(1, c.dc.N + 1) <= 1)
    assert nodes[c.dc.N - 1] == c.dc.N - 1  # a 12 ms interval: one sample is not a node
    for j, k in enumerate(nodes):
        assert np.abs(tb - (tb[j] + 1e-3)).argmin() == k


class _Reference:
    def theta(self, t):
        return np.full(np.shape(t), math.pi / 2)

    def stiffness(self, t):
        return np.full(np.shape(t), 50.0)


@cache
def _closed_loop():
    """The paper case of problems/nmpc_vs_paper.yaml, 1 s, with the moment step at 0.5 s:
    the default NMPC (5 ms, 100 ms), and at 1 kHz a uniform 20 ms horizon and a growing
    100 ms one."""
    doc = yaml.safe_load(Path("problems/nmpc_vs_paper.yaml").read_text(encoding="utf-8"))
    doc.pop("cases")
    doc["scenario"]["duration"] = 1.0
    doc["scenario"]["tau_ext"] = {"type": "step", "time": 0.5, "before": 0.0, "after": 0.5}
    doc["controllers"] = [
        {"name": "at_5ms", "type": "nmpc", "sample_time": 0.005},
        {"name": "khz_20ms", "type": "nmpc", "sample_time": 0.001},
        {
            "name": "khz_100ms",
            "type": "nmpc",
            "sample_time": 0.001,
            "nmpc": {"horizon_duration": 0.1},
        },
    ]
    path = Path(tempfile.mkdtemp(prefix="bmvsa_khz_")) / "khz.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    (sim,) = load_simulations(path)
    return {ctrl.name: run_controller(sim, ctrl) for ctrl in sim.controllers()}


def test_a_1khz_nmpc_with_a_100ms_horizon_tracks_as_the_5ms_one():
    runs = _closed_loop()
    for name, case in runs.items():
        assert case.verified, (name, case.resim_errors)
        outside = {k: v["time_outside"] for k, v in case.limits.items()}
        assert max(outside.values(), default=0.0) == 0.0, (name, outside)
        assert not np.any(case.result.table["nmpc_fallback"] > 0), name
    k = {name: case.metrics["stiffness_rms_error"] for name, case in runs.items()}
    # measured: 0.0213 (1 kHz, 100 ms), 0.0224 (5 ms, 100 ms), 0.0286 N m/rad (1 kHz, 20 ms)
    assert k["khz_100ms"] <= 1.1 * k["at_5ms"]
    assert k["khz_100ms"] < k["khz_20ms"]  # 20 ms ahead is a fifth of what the others see


def test_a_horizon_shorter_than_its_intervals_is_refused_in_a_file(tmp_path, capsys):
    doc = {
        "name": "short",
        "model": {"parameters": "lugo2019"},
        "scenario": {
            "duration": 0.1,
            "theta_ref": {"type": "constant", "value": math.pi / 2},
            "stiffness_ref": {"type": "constant", "value": 50.0},
        },
        "controllers": [
            {"name": "n", "type": "nmpc", "sample_time": 0.005, "nmpc": {"horizon_duration": 0.05}}
        ],
    }
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    assert cli.main(["validate", str(path)]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert str(path) in err and "controllers[0]" in err and "nmpc.horizon_duration" in err


def test_a_faster_sample_keeps_the_governors_gas_margin():
    """The governor's gas margin is q_max times the sample time but at least 5 ms of it: the
    1 kHz NMPC governs into the 5 ms NMPC's set (with one 1 ms sample of margin the stress
    scenario's plan sat on v_min and P_max and left both, benchmarks/README.md)."""
    sets = [
        NmpcController(_Reference(), settings=NmpcSettings(jit=False, sample_time=dt)).feasible
        for dt in (5e-3, 1e-3)
    ]
    np.testing.assert_array_equal(sets[0].stiffness_max, sets[1].stiffness_max)
    np.testing.assert_array_equal(sets[0].stiffness_min, sets[1].stiffness_min)


@pytest.mark.skipif(not jit.compiler_available(), reason="needs gcc")
def test_the_growing_horizon_runs_compiled_as_in_python():
    """At 1 kHz with the growing 100 ms horizon the default NMPC's steady samples run as the
    compiled step (its shift moves one sample, its references sit at the growing nodes, its
    parameters hold the mesh), with the Python step's commands and signals: 0.2 s of the
    paper case. (sqp_rti takes the Python step there: its compiled commands differed from
    the JIT-compiled solver's by up to 8e-4 of q_max, measured.)"""
    solver = "rti_riccati"
    from test_compiled_step import FILE, _assert_same_loop, _run

    (sim,) = [s for s in load_simulations(FILE) if s.name == "paper"]
    spec = next(spec for spec in sim.spec.controllers if spec.name == "nmpc")
    runs = {}
    for compiled in (True, False):
        nmpc = {"horizon_duration": 0.1, "solver": solver, "compiled_step": compiled}
        c = sim.controller(
            spec.model_copy(update={"sample_time": 1e-3, "nmpc": spec.nmpc.model_copy(update=nmpc)})
        )
        runs[compiled] = (_run(sim, c, 0.2), c)
    (fast, c_fast), (slow, _) = runs[True], runs[False]
    assert c_fast.dc.variable_mesh and c_fast.compiled_steps == len(fast.q) - 1
    _assert_same_loop(fast, slow, c_fast.limits.flow_max)
