"""Valves closed: the passive joint, as a controller, for reference.

With every valve shut the oil volumes are fixed, so the joint is the gas springs alone: it
rests at the equilibrium angle of its initial oil and meets an external moment with its passive
dynamic stiffness K_joint + jωB − ω²J_eff (docs/physics.md#felt-stiffness). Run beside the real
controllers it is the baseline of the felt-stiffness figures.
"""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.control.base import ControlOutput, Measurement


class PassiveController:
    """Zero flow at every sample (the oil held)."""

    signal_names: tuple[str, ...] = ()

    def __init__(self, sample_time: float = 1e-3, name: str = "passive") -> None:
        self.sample_time = sample_time
        self.name = name

    def reset(self, measurement: Measurement) -> None:
        """Stateless: nothing to reset."""

    def step(self, measurement: Measurement) -> ControlOutput:
        """No flow."""
        return ControlOutput(np.zeros(4))
