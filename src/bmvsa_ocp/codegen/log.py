"""The example measurement log: a short closed loop of the live controller, recorded.

`record_log` runs the file's scenario with the live `NmpcController` (the simulator of
`sim/closed_loop.py`, the file's plant and sensors) and records, at every sample, what the
C step takes — the time, the measurement and the requested references at the horizon's
nodes (the scenario's reference signals there) — and
what the live controller commanded. The controller's memory after the first sample (the
first plan is solved to convergence by IPOPT, not a step of the generated code) is the C
code's initial memory; the log's rows are the samples after it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from bmvsa_ocp.codegen.step import memory_of
from bmvsa_ocp.control.base import ControlOutput, Measurement
from bmvsa_ocp.control.nmpc import NmpcController
from bmvsa_ocp.sim.runner import run_loop
from bmvsa_ocp.sim.scenario import Simulation


@dataclass
class MeasurementLog:
    """Rows of the example log: time, measurement (`MEASUREMENT_NAMES`), requested
    references at the N+1 nodes (θ_0, K_0, θ_1 …), the live controller's commands and step
    wall times, whether it fell back; and the memory before the first row."""

    t: np.ndarray  # (n,)
    meas: np.ndarray  # (n, 6)
    ref: np.ndarray  # (n, 2 (N+1))
    q_live: np.ndarray  # (n, nu)
    step_time: np.ndarray  # (n,) [s] the live step's wall time
    failed: np.ndarray  # (n,) bool
    memory0: np.ndarray  # the memory before the first row
    governed: np.ndarray  # (n, 2 (N+1)) what the live governor made of `ref`


class _Recorder:
    """The live controller with its references, measurements and commands kept."""

    def __init__(self, controller: NmpcController) -> None:
        self.c = controller
        self.name, self.sample_time = controller.name, controller.sample_time
        self.signal_names = controller.signal_names
        self.command_names = controller.command_names
        self.rows: list[tuple] = []
        self.memory0: np.ndarray | None = None
        self._governed: np.ndarray | None = None
        govern = controller._govern

        def recorded(t0):
            out = govern(t0)
            self._governed = np.array(out, dtype=float)
            return out

        controller._govern = recorded

    def reset(self, m: Measurement) -> None:
        self.c.reset(m)

    def step(self, m: Measurement) -> ControlOutput:
        self._governed = None
        t0 = time.perf_counter()
        out = self.c.step(m)
        wall = time.perf_counter() - t0
        if m.t == 0.0:  # the first sample: its plan is the C code's initial memory
            self.memory0 = memory_of(self.c)
        elif self._governed is not None:  # a sample that planned (the governor ran)
            meas = [m.theta, m.omega, *m.pressures]
            nodes = m.t + self.c.sample_time * np.arange(self.c.dc.N + 1)  # as `_govern`
            requested = [self.c.reference.theta(nodes), self.c.reference.stiffness(nodes)]
            ref = np.array(requested, dtype=float).T.ravel()  # θ_0, K_0, θ_1, K_1 …
            governed = self._governed.T.ravel()
            self.rows.append((m.t, meas, ref, np.array(out.flows), wall, out.failed, governed))
        return out


def record_log(sim: Simulation, controller: NmpcController, duration: float) -> MeasurementLog:
    """Run `controller` on `sim`'s plant and scenario for `duration` [s] and record the log.
    The controller runs its Python step (its `compiled_step` is switched off: the log is what
    the generated step is checked against, and the governor's output is recorded from the
    Python governor)."""
    controller.s = replace(controller.s, compiled_step=False)
    rec = _Recorder(controller)
    run_loop(sim, rec, duration)
    if rec.memory0 is None or not rec.rows:
        raise ValueError(f"{controller.name}: the run gave no samples to log")
    t, meas, ref, q, wall, failed, governed = (np.array(col) for col in zip(*rec.rows, strict=True))
    return MeasurementLog(t, meas, ref, q, wall, failed.astype(bool), rec.memory0, governed)


def replay_python(step, log: MeasurementLog) -> tuple[np.ndarray, np.ndarray]:
    """The step Function evaluated in Python (CasADi's virtual machine) over the log, from
    its initial memory: the commands (n, nu) and each call's wall time [s]."""
    mem = log.memory0.copy()
    out, times = [], []
    for t, meas, ref in zip(log.t, log.meas, log.ref, strict=True):
        t0 = time.perf_counter()
        q, mem, _ = step(t, meas, ref, mem)
        times.append(time.perf_counter() - t0)
        out.append(np.array(q).ravel())
        mem = np.array(mem).ravel()
    return np.array(out), np.array(times)
