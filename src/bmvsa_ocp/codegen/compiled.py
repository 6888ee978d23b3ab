"""The NMPC's steady step as one call of compiled code from Python (issue 12, item 1).

`CompiledStep.build(controller)` takes the step Function of `codegen.step` — governor,
estimator, tightening, parameter vector, shift, one SQP iteration (the stage QP's Riccati
interior point, or qrqp for sqp_rti), the command and the next memory — with the design's
numbers as an input vector (`constants="input"`), so that one compiled artifact serves every
design of a structure, and compiles it — generated C built as `codegen.patch.step_build`
says, as the C code of `bmvsa-ocp codegen` — into the
per-machine cache of `ocp/jit.py` (`jit.compiled`: a second controller of the same
structure, in this process or a later one, loads it). `NmpcController.step` calls it on a
steady sample (`NmpcSettings.compiled_step`); everything else stays in its Python path.

A call writes into preallocated NumPy arrays through CasADi's `Function.buffer` (measured:
the plain call, which allocates and zeroes the ~88 000-double work vector every time, cost
0.27 ms more per step on this machine).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as ca
import numpy as np

from bmvsa_ocp.codegen import patch
from bmvsa_ocp.codegen.step import (
    MEASUREMENT_NAMES,
    STEP_OUTPUTS,
    MemoryLayout,
    StepConstants,
    check_supported,
    design_numbers,
    memory_layout,
    step_function,
)
from bmvsa_ocp.ocp import jit

log = logging.getLogger(__name__)

#: the compiled step Functions loaded in this process, by cache entry
_LOADED: dict[str, ca.Function] = {}


@dataclass
class StepResult:
    """What one compiled step returned (views of the step's output arrays: copy what is kept
    beyond the next call)."""

    q: np.ndarray  # the flows to apply [m³/s], clipped to the valves' range
    memory: np.ndarray  # the next sample's memory (`MemoryLayout`)
    tau_hat: float  # the moment estimate [N m]
    finite: bool  # the new primal and multipliers are all finite
    slack_max: float  # the largest soft slack (scaled)
    reserve: np.ndarray  # the cables' derived reserve [N]
    iterations: int  # SQP iterations taken (0: the shifted start already converged)


def unsupported_reason(controller) -> str | None:
    """Why `controller`'s steps cannot run compiled (None if they can): what
    `codegen.step.check_supported` refuses, `jit: false` (no compiled code wanted), more
    than one SQP iteration a sample (the compiled step does not report sqpmethod's iteration
    count) or no C compiler."""
    try:
        check_supported(controller, exported=False)
    except ValueError as exc:
        return str(exc)
    if not controller.s.jit:
        return f"{controller.name}: jit false (the compiled step is compiled C too)"
    if controller.s.sqp_iterations != 1:
        return f"{controller.name}: sqp_iterations {controller.s.sqp_iterations} (only 1)"
    if not jit.compiler_available():
        return f"{controller.name}: no C compiler (gcc) on the PATH"
    return None


class CompiledStep:
    """The compiled step of one controller: its Function (shared by every controller of the
    structure), its design's numbers, and the arrays a call reads and writes."""

    def __init__(self, function: ca.Function, constants: np.ndarray, layout: MemoryLayout):
        self.function = function
        self.layout = layout
        self.slices = layout.slices()
        nref, nu = function.size1_in(2), function.size1_out(0)
        self._t = np.zeros(1)
        self._meas = np.zeros(len(MEASUREMENT_NAMES))
        self.ref = np.zeros(nref)  # the requested references θ_0, K_0, θ_1 … (the caller sets)
        self._mem_in = np.zeros(layout.size)
        self._constants = np.array(constants, dtype=float)
        outputs = [np.zeros(nu), np.zeros(layout.size), np.zeros(1), np.zeros(1), np.zeros(1)]
        self._out = [*outputs, np.zeros(function.size1_out(5)), np.zeros(1)]
        self._buffer, self._evaluate = function.buffer()
        for i, a in enumerate((self._t, self._meas, self.ref, self._mem_in, self._constants)):
            self._buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self._out):
            self._buffer.set_res(i, memoryview(a))

    @classmethod
    def build(cls, controller) -> CompiledStep:
        """The compiled step of `controller` (`unsupported_reason` must be None): the step
        graph with its numbers as inputs, compiled once per structure and machine."""
        function = step_function(controller, constants="input", signals=True)
        if function.name_out() != list(STEP_OUTPUTS):
            raise AssertionError(f"step outputs {function.name_out()}, expected {STEP_OUTPUTS}")
        build = patch.step_build(controller)
        path = str(jit.library_path(function, build.edit_name, build.sources))
        if path not in _LOADED:
            _LOADED[path] = jit.compiled(function, build.edit, build.edit_name, build.sources)
        constants = StepConstants(design_numbers(controller)).vector()
        return cls(_LOADED[path], constants, memory_layout(controller))

    def __call__(self, t: float, meas: np.ndarray, memory: np.ndarray) -> StepResult:
        """One steady step at time `t` [s] on measurement `meas` (`MEASUREMENT_NAMES`), the
        requested references in `self.ref`, from `memory`."""
        self._t[0] = t
        self._meas[:] = meas
        self._mem_in[:] = memory
        self._evaluate()
        q, mem, tau, finite, slack, reserve, iterations = self._out
        # a non-zero return code is a failed evaluation (an inner solver that returned an
        # error: its outputs are not written and hold what they held): not a result either
        evaluated = self._buffer.ret() == 0
        return StepResult(
            q,
            mem,
            float(tau[0]),
            bool(finite[0]) and evaluated,
            float(slack[0]),
            reserve,
            int(iterations[0]),
        )
