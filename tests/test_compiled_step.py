"""The compiled steady step (`NmpcSettings.compiled_step`, `codegen/compiled.py`): the NMPC's
commands and signals with it are the Python step's; a failed compiled step is redone by the
Python path (fallback included); controllers it does not cover take the Python path; every
design of one structure shares one compiled artifact."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from bmvsa_ocp.codegen import compiled as compiled_module
from bmvsa_ocp.codegen.step import (
    StepConstants,
    design_numbers,
    memory_layout,
    step_function,
)
from bmvsa_ocp.control.base import ControlOutput, Measurement
from bmvsa_ocp.ocp import jit
from bmvsa_ocp.sim.runner import run_loop
from bmvsa_ocp.sim.scenario import load_simulations

ROOT = Path(__file__).resolve().parents[1]
FILE = ROOT / "problems" / "nmpc_vs_paper.yaml"
MATRIX = ROOT / "problems" / "robustness_matrix.yaml"
NEEDS_CC = pytest.mark.skipif(not jit.compiler_available(), reason="needs gcc")


class _Recorder:
    """The controller with every sample's command, signals and failure kept."""

    def __init__(self, controller) -> None:
        self.c = controller
        self.name, self.sample_time = controller.name, controller.sample_time
        self.signal_names = controller.signal_names
        self.command_names = controller.command_names
        self.q: list[np.ndarray] = []
        self.signals: list[dict] = []
        self.failed: list[bool] = []

    def reset(self, m: Measurement) -> None:
        self.c.reset(m)

    def step(self, m: Measurement) -> ControlOutput:
        out = self.c.step(m)
        self.q.append(np.array(out.flows, dtype=float))
        self.signals.append(dict(out.signals))
        self.failed.append(out.failed)
        return out


def _controller(case: str, name: str = "nmpc", file: Path = FILE, **settings):
    """Controller `name` of `case`, built with `settings` in its file's `nmpc` block (so that
    what the constructor reads — the estimator, the governor — is built as set)."""
    sim = next(s for s in load_simulations(file) if s.name == case)
    spec = next(spec for spec in sim.spec.controllers if spec.name == name)
    spec = spec.model_copy(update={"nmpc": spec.nmpc.model_copy(update=settings)})
    c = sim.controller(spec)
    assert all(getattr(c.s, k) == v for k, v in settings.items())
    return sim, c


def _run(sim, c, duration: float = 0.5, patch=None) -> _Recorder:
    rec = _Recorder(c)
    if patch is not None:
        patch(c)
    run_loop(sim, rec, duration)
    return rec


def _assert_same_loop(a: _Recorder, b: _Recorder, q_max: float) -> None:
    """The same commands (≤ 1e-8 of q_max) and signals at every sample."""
    assert len(a.q) == len(b.q)
    assert np.abs(np.array(a.q) - np.array(b.q)).max() / q_max <= 1e-8
    assert a.failed == b.failed
    for name in a.signal_names:
        x = np.array([s[name] for s in a.signals], dtype=float)
        y = np.array([s[name] for s in b.signals], dtype=float)
        assert np.array_equal(np.isnan(x), np.isnan(y)), name
        ok = ~np.isnan(x)
        scale = max(1.0, float(np.abs(y[ok]).max())) if ok.any() else 1.0
        assert np.abs(x[ok] - y[ok]).max(initial=0.0) <= 1e-8 * scale, name


@NEEDS_CC
@pytest.mark.parametrize(
    ("case", "settings"),
    [
        ("paper", {}),
        ("stress", {}),
        ("paper", {"estimator": "ekf"}),
        ("stress", {"solver": "rti_riccati"}),
    ],
)
def test_compiled_steps_give_the_python_steps_commands(case, settings):
    """0.5 s of the scenario with and without the compiled step: the same commands and the
    same signals (governor clips, back-off, reserve, slack …); the compiled run did run its
    steady samples compiled (all but the first). Also with the EKF, and for the iteration on
    the stage-wise QP (`rti_riccati`: its QP solver compiled into the step)."""
    sim, fast = _controller(case, compiled_step=True, **settings)
    _, slow = _controller(case, compiled_step=False, **settings)
    a, b = _run(sim, fast), _run(sim, slow)
    assert fast._compiled is not None and slow._compiled is None
    assert fast.compiled_steps == len(a.q) - 1 and slow.compiled_steps == 0
    _assert_same_loop(a, b, fast.limits.flow_max)


def _failing_at(times: set[float]):
    """A patch making the Python solve fail (the solver raises: None) at the samples `times`
    (the governor's clock is the sample's time)."""

    def patch(c):
        solve = c._solve

        def failing(dc, start, bounds):
            if any(abs(c._governor_state[0] - t) < 1e-9 for t in times):
                return None
            return solve(dc, start, bounds)

        c._solve = failing

    return patch


@NEEDS_CC
def test_a_failed_compiled_step_falls_back_as_the_python_step(monkeypatch):
    """A compiled step whose result is not finite (forced) is done again by the Python path
    from the state before it; there the solve fails too (forced) and the controller falls
    back to its last plan (the plan the compiled steps left), plans again and returns to
    compiled steps. Commands and signals are the pure Python run's with the same failures."""
    times = {0.1, 0.105, 0.2}  # a failure, one more in the Python step after it, a third
    real = compiled_module.CompiledStep.__call__

    def not_finite_at_times(self, t, meas, memory):
        result = real(self, t, meas, memory)
        if any(abs(t - x) < 1e-9 for x in times):
            result.finite = False
        return result

    monkeypatch.setattr(compiled_module.CompiledStep, "__call__", not_finite_at_times)
    sim, fast = _controller("stress", compiled_step=True, solver="sqp_rti")
    _, slow = _controller("stress", compiled_step=False, solver="sqp_rti")
    rec_fast = _run(sim, fast, 0.3, _failing_at(times))
    rec_slow = _run(sim, slow, 0.3, _failing_at(times))
    assert sum(rec_fast.failed) == 3 and fast.failures == 3
    assert [s["nmpc_fallback"] for s in rec_fast.signals].count(1.0) == 3
    # Python: t = 0, the three failed samples and the two that plan again after them
    assert fast.compiled_steps == len(rec_fast.q) - 6
    _assert_same_loop(rec_fast, rec_slow, fast.limits.flow_max)


@NEEDS_CC
def test_the_compiled_step_says_when_its_result_is_not_finite():
    """A measurement that is not a number gives a non-finite primal: `finite` is False (the
    controller then hands the sample to the Python path)."""
    sim, c = _controller("paper", compiled_step=True)
    _run(sim, c, 0.02)
    step = c._compiled
    memory = c._memory.copy()
    t = c._prev_t + c.sample_time
    good = step(t, [0.0, 0.0, 3e6, 3e6, 3e6, 3e6], memory)
    assert good.finite
    bad = step(t, [np.nan, 0.0, 3e6, 3e6, 3e6, 3e6], memory)
    assert not bad.finite


@pytest.mark.parametrize(
    "settings",
    [
        {"compiled_step": False},
        {"solver": "sqp_rti", "sqp_iterations": 2},
        {"jit": False},
    ],
)
def test_controllers_the_compiled_step_does_not_cover_take_the_python_path(settings):
    """compiled_step false, more than one SQP iteration or jit false: the Python path,
    silently (a diagnosing controller is covered: tests/test_fault_diagnosis.py)."""
    sim, c = _controller("paper", **{"compiled_step": True, **settings})
    rec = _run(sim, c, 0.02)
    assert c._compiled is None and c.compiled_steps == 0
    assert not any(rec.failed)


def test_without_a_compiler_the_python_path_with_a_warning(monkeypatch, caplog):
    monkeypatch.setattr(compiled_module.jit, "compiler_available", lambda: False)
    sim, c = _controller("paper", compiled_step=True)
    with caplog.at_level(logging.WARNING):
        _run(sim, c, 0.02)
    assert c._compiled is None and c.compiled_steps == 0
    assert "no C compiler" in caplog.text


def test_two_designs_share_one_compiled_step():
    """Two designs of the robustness matrix (Table 1's and the top-of-range one): their step
    graphs with the numbers as an input are the same (one cache entry), their numbers not;
    baked, the graphs differ."""
    _, a = _controller("table1_paper", file=MATRIX, compiled_step=True)
    _, b = _controller("top_paper", file=MATRIX, compiled_step=True)
    assert a.params != b.params
    va, vb = (StepConstants(design_numbers(c)).vector() for c in (a, b))
    assert va.size == vb.size and not np.array_equal(va, vb)
    fa, fb = (step_function(c, constants="input", signals=True) for c in (a, b))
    assert jit.library_path(fa) == jit.library_path(fb)
    assert jit.library_path(step_function(a)) != jit.library_path(step_function(b))


@pytest.mark.parametrize(
    ("case", "name", "settings"),
    [("paper", "nmpc", {"estimator": "ekf"}), ("stress", "nmpc_ungoverned", {})],
)
def test_the_input_step_is_the_baked_step(case, name, settings):
    """With the EKF (whose filter takes its numbers as inputs too), and without a governor (no
    governor numbers: the step once failed to build there): the step with the design's
    numbers as an input gives the baked step's commands and memory (CasADi's virtual machine,
    no compilation), on 0.2 s of the scenario's log. Not bit for bit with the EKF: baked, its
    constants fold into the expressions (measured: memory within 1e-10, commands within 1e-11
    of q_max); the observers' step is exact."""
    from bmvsa_ocp.codegen.log import record_log

    sim, c = _controller(case, name, compiled_step=False, **settings)
    assert (c.ekf is not None) == (settings.get("estimator") == "ekf")
    assert (c.feasible is None) == (name == "nmpc_ungoverned")
    log = record_log(sim, c, 0.2)
    baked = step_function(c)
    fed = step_function(c, constants="input", signals=True)
    numbers = StepConstants(design_numbers(c)).vector()
    q_max = c.limits.flow_max
    mem_b = mem_f = log.memory0
    assert memory_layout(c).size == mem_b.size
    for t, meas, ref in zip(log.t, log.meas, log.ref, strict=True):
        q_b, mem_b, _ = (np.array(x).ravel() for x in baked(t, meas, ref, mem_b))
        out = fed(t, meas, ref, mem_f, numbers)
        q_f, mem_f = np.array(out[0]).ravel(), np.array(out[1]).ravel()
        if c.ekf is None:
            assert np.array_equal(q_b, q_f) and np.array_equal(mem_b, mem_f)
        else:
            assert np.abs(q_b - q_f).max() <= 1e-9 * q_max
            np.testing.assert_allclose(mem_f, mem_b, rtol=1e-8, atol=1e-12)
        assert float(out[3]) == 1.0


@NEEDS_CC
def test_a_compiled_evaluation_that_returns_an_error_is_no_result(monkeypatch):
    """The generated SQP can return an error code (where the Python sqpmethod stops at its
    start: found on the robustness matrix's top_stress cell); its outputs then hold what they
    held. Such an evaluation (forced here at two samples) is not finite, and the Python path
    does those samples: the same loop as the Python run's."""
    sim, fast = _controller("paper", compiled_step=True)
    _, slow = _controller("paper", compiled_step=False)
    real = compiled_module.CompiledStep.__call__
    forced = {0.1, 0.2}

    def erroring(self, t, meas, memory):
        result = real(self, t, meas, memory)
        if any(abs(t - x) < 1e-9 for x in forced):
            buffer = self._buffer

            class _Failed:  # the buffer as after an evaluation that returned 1
                def ret(self):
                    return 1

            self._buffer = _Failed()
            try:
                result = real(self, t, meas, memory)
            finally:
                self._buffer = buffer
        return result

    monkeypatch.setattr(compiled_module.CompiledStep, "__call__", erroring)
    rec_fast, rec_slow = _run(sim, fast, 0.3), _run(sim, slow, 0.3)
    assert fast.compiled_steps == len(rec_fast.q) - 1 - len(forced)
    _assert_same_loop(rec_fast, rec_slow, fast.limits.flow_max)
