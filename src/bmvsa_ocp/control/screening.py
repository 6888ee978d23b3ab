"""Fault diagnosis for a controller without a plan: the paper's law (issue 14, item 2).

The NMPC's diagnosis (`control.diagnosis`) needs two things from its controller: a prediction
of each sample (for the encoder's glitch test and a dead gauge's model estimate) and the flows
commanded. The paper's law makes no prediction, so `FaultScreen` makes the one these tests
need: θ moved on by the measured rate over one sample, and each line's oil, the last implied
oil moved by the flows its valve delivers (the command within ±q_max) less a known leak's
drain. Its thresholds were set at the NMPC's 5 ms sample; a law sampled faster is screened
every sample (a dead gauge replaced, a bias and a glitch's offset removed) and its oil
residuals are tested every `DIAGNOSIS_SAMPLE` with the flows averaged over it.

What the law gets: the screened measurement, and its flows as commanded, with a known leak's
drain on top of its valve's, a suspect valve's probe in place of its command, a stuck valve
commanded at its flow, and every valve closed in a declared safe hold. A stuck valve is
reported, not accommodated: the law has no model to re-plan with.
"""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.control.base import Measurement
from bmvsa_ocp.control.diagnosis import FaultDiagnosis, FaultEvent
from bmvsa_ocp.control.observer import estimate_state
from bmvsa_ocp.models.joint import OIL
from bmvsa_ocp.params import JointParameters, Limits

#: the sample time [s] the diagnosis's thresholds were set at (the NMPC's default)
DIAGNOSIS_SAMPLE = 0.005


class FaultScreen:
    """`control.diagnosis` between the sensors, a law without a plan, and the valves."""

    def __init__(
        self, params: JointParameters, sample_time: float, limits: Limits, moment_bound: float
    ) -> None:
        self.params = params
        self.sample_time = sample_time
        self.limits = limits  # resolved
        self.flow_max = limits.flow_max
        self.moment_bound = moment_bound
        self.every = max(1, round(DIAGNOSIS_SAMPLE / sample_time))
        self.reset()

    def reset(self) -> None:
        """A new run: no fault known, nothing measured yet."""
        self.diagnosis = FaultDiagnosis.for_limits(
            self.params,
            self.every * self.sample_time,
            self.limits,
            self.moment_bound,
            replans=False,
        )
        self._samples = 0
        self._delivered: list[np.ndarray] = []  # the flows since the last oil residual
        self._last: tuple[Measurement, np.ndarray] | None = None  # screened, its oil

    @property
    def events(self) -> list[FaultEvent]:
        """The faults detected in this run."""
        return self.diagnosis.events

    @property
    def hold(self) -> bool:
        """A declared safe hold: every valve closed."""
        return self.diagnosis.hold is not None

    def _prediction(self) -> np.ndarray | None:
        """[θ, θ̇, oil × 4] expected at this sample from the last one (no plan predicts it)."""
        if self._last is None:
            return None
        m, oil = self._last
        dt = self.sample_time
        q = self._delivered[-1] if self._delivered else np.zeros(4)
        moved = oil + dt * (q - self.diagnosis.drain)
        return np.concatenate([[m.theta + dt * m.omega, m.omega], moved])

    def screen(self, m: Measurement) -> Measurement:
        """The measurement the law should use (`FaultDiagnosis.screen`), and every
        `every`-th sample the oil residuals of the flows delivered since."""
        diag = self.diagnosis
        screened = diag.screen(m, self._prediction())
        oil = estimate_state(self.params, screened)[OIL]
        self._samples += 1
        if (self._samples - 1) % self.every == 0:
            flows = np.mean(self._delivered, axis=0) if self._delivered else np.zeros(4)
            bias = diag.bias.copy()
            oil = diag.oil_residuals(screened, oil, flows)
            self._delivered = []
            if not np.array_equal(bias, diag.bias):  # a bias found now: out of this sample
                pressures = screened.pressures - (diag.bias - bias)
                screened = Measurement(screened.t, screened.theta, screened.omega, pressures)
        self._last = (screened, oil)
        return screened

    def command(self, flows: np.ndarray) -> np.ndarray:
        """The law's `flows` as the valves get them: zeros in a safe hold; else a known
        leak's drain added to its valve's, a suspect valve at its probe and a stuck one at
        its flow."""
        if self.hold:
            q = np.zeros(4)
        else:  # a stuck valve commanded at its flow (moot, and what the residuals expect)
            offset = self.diagnosis.command_offset
            q = np.asarray(flows, dtype=float) + offset
            for i, flow in self.diagnosis.stuck.items():
                q[i] = flow + offset[i]
        self._delivered.append(np.clip(q, -self.flow_max, self.flow_max))
        return q
