"""The one small interface between the closed-loop simulator and any controller.

A controller runs at its own sample time with zero-order hold: at t_k it receives a
`Measurement` (what the sensors give — the paper's encoder and pressure gauges) and returns the
four valve flows to apply on [t_k, t_k + sample_time). It may also return named internal
signals (its references, errors) that the simulator logs beside the plant's columns.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """Proprioceptive sensing at one sample: joint angle from the encoder, its rate, and the
    four gas pressures P11, P12, P21, P22 from the gauges."""

    t: float
    theta: float
    omega: float
    pressures: np.ndarray


@dataclass
class ControlOutput:
    """Flows [q11, q12, q21, q22] in m³/s and the controller's own logged signals."""

    flows: np.ndarray
    signals: dict[str, float] = field(default_factory=dict)
    failed: bool = False  # the controller fell back (e.g. a solver failure) at this step


@runtime_checkable
class Controller(Protocol):
    """What the simulator needs from a controller."""

    name: str
    sample_time: float
    signal_names: tuple[str, ...]

    def reset(self, measurement: Measurement) -> None:
        """Called once before the first step."""

    def step(self, measurement: Measurement) -> ControlOutput:
        """Flows to hold until the next sample."""
