"""What a model declares about itself: its variables with units and typical magnitudes.

Every layer reads these declarations instead of assuming sizes or orders: the transcription
scales by `scale`, the exporter writes the columns in declaration order with their units, the
model card (`bmvsa-ocp info`) lists them, the verifier re-simulates every state.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Variable:
    """One named quantity of a model: state, input or output.

    `scale` is its typical magnitude (the NLP sees value / scale); `bounds` are the hard
    bounds an input has by construction (a spool command in [−1, 1]); None for free ones or
    for those whose bounds come from the limits (`Limits.flow_max`)."""

    name: str
    unit: str
    scale: float = 1.0
    description: str = ""
    bounds: tuple[float, float] | None = None


def names(variables: tuple[Variable, ...]) -> tuple[str, ...]:
    """The names of `variables`, in order."""
    return tuple(v.name for v in variables)


#: The two actuators j = 1, 2 and their two chambers c = 1, 2, in the order of every
#: per-chamber column (v11, v12, v21, v22, …).
CHAMBERS: tuple[str, ...] = ("11", "12", "21", "22")
#: The gauges (one per chamber's gas, named by its pressure) and the valves (one per line, named
#: by its flow), in that order: what fault specs and the fault diagnosis name.
GAUGES: tuple[str, ...] = tuple(f"P{c}" for c in CHAMBERS)
VALVES: tuple[str, ...] = tuple(f"q{c}" for c in CHAMBERS)


def per_chamber(prefix: str, unit: str, scale: float, description: str, bounds=None):
    """Four variables `prefix`11 … `prefix`22, one per chamber."""
    return tuple(Variable(f"{prefix}{c}", unit, scale, description, bounds) for c in CHAMBERS)
