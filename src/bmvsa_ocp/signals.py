"""References and disturbances as small validated objects, never as strings to evaluate.

A signal is written in a problem file either as a bare number (a constant) or as a mapping
with a `type`:

    {type: constant, value: 0.5}
    {type: step, time: 0.2, before: 0.0, after: 0.5}
    {type: ramp, start_time: 0, end_time: 1, start: 1.57, end: 1.96}   (held outside)
    {type: sine, offset: 1.57, amplitude: 0.785, frequency: 0.1, phase: 0}
    {type: square, baseline: 0, amplitude: 0.5, frequency: 0.1, duty: 0.5, phase: 0}
    {type: table, times: [0, 1, 2], values: [0, 1, 0]}                 (piecewise linear)

`square` alternates between `baseline` (first part of each period is high: baseline + amplitude
for a fraction `duty` of the period) — the paper's 0.5 N m square wave on a 0 baseline.
"""

from __future__ import annotations

import itertools
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    TypeAdapter,
    field_validator,
    model_validator,
)


class _Signal(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    def evaluate(self, t) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t) -> np.ndarray:
        return self.evaluate(np.asarray(t, dtype=float))

    @property
    def is_constant(self) -> bool:
        return False

    @property
    def minimum(self) -> float:  # pragma: no cover - abstract
        """The least value the signal takes at any time."""
        raise NotImplementedError


class Constant(_Signal):
    """A constant value."""

    type: Literal["constant"] = "constant"
    value: float

    def evaluate(self, t):
        """The value at every time of `t`."""
        return np.full_like(np.asarray(t, dtype=float), self.value)

    @property
    def minimum(self) -> float:
        """The value."""
        return self.value

    @property
    def is_constant(self) -> bool:
        """True."""
        return True


class Step(_Signal):
    """`before` until `time`, `after` from then on."""

    type: Literal["step"]
    time: float
    before: float = 0.0
    after: float

    def evaluate(self, t):
        """The signal at times `t`."""
        return np.where(np.asarray(t) < self.time, self.before, self.after)

    @property
    def minimum(self) -> float:
        """The smaller of the two levels."""
        return min(self.before, self.after)


class Ramp(_Signal):
    """Linear from `start` at `start_time` to `end` at `end_time`, held outside."""

    type: Literal["ramp"]
    start_time: float
    end_time: float
    start: float
    end: float

    @model_validator(mode="after")
    def _ordered(self):
        if self.end_time <= self.start_time:
            raise ValueError("end_time must be greater than start_time")
        return self

    def evaluate(self, t):
        """The signal at times `t`."""
        s = np.clip((np.asarray(t) - self.start_time) / (self.end_time - self.start_time), 0, 1)
        return self.start + (self.end - self.start) * s

    @property
    def minimum(self) -> float:
        """The smaller end value."""
        return min(self.start, self.end)


class Sine(_Signal):
    """offset + amplitude sin(2π frequency t + phase)."""

    type: Literal["sine"]
    offset: float = 0.0
    amplitude: float
    frequency: float = Field(gt=0, description="Hz")
    phase: float = Field(0.0, description="rad")

    def evaluate(self, t):
        """The signal at times `t`."""
        return self.offset + self.amplitude * np.sin(2 * np.pi * self.frequency * t + self.phase)

    @property
    def minimum(self) -> float:
        """offset − |amplitude|."""
        return self.offset - abs(self.amplitude)


class Square(_Signal):
    """A square wave: baseline + amplitude for the first `duty` of each period, else baseline."""

    type: Literal["square"]
    baseline: float = 0.0
    amplitude: float
    frequency: float = Field(gt=0, description="Hz")
    duty: float = Field(0.5, gt=0, lt=1)
    phase: float = Field(0.0, description="fraction of a period by which the wave is delayed")

    def evaluate(self, t):
        """The signal at times `t`."""
        frac = np.mod(np.asarray(t) * self.frequency - self.phase, 1.0)
        return np.where(frac < self.duty, self.baseline + self.amplitude, self.baseline)

    @property
    def minimum(self) -> float:
        """The lower of the two levels."""
        return min(self.baseline, self.baseline + self.amplitude)


class Table(_Signal):
    """Piecewise linear through (times, values), held outside."""

    type: Literal["table"]
    times: list[float] = Field(min_length=1)
    values: list[float] = Field(min_length=1)

    @field_validator("times")
    @classmethod
    def _increasing(cls, v):
        if any(b <= a for a, b in itertools.pairwise(v)):
            raise ValueError("times must be strictly increasing")
        return v

    @model_validator(mode="after")
    def _same_length(self):
        if len(self.times) != len(self.values):
            raise ValueError(
                f"times ({len(self.times)}) and values ({len(self.values)}) differ in length"
            )
        return self

    def evaluate(self, t):
        """The signal at times `t`."""
        return np.interp(t, self.times, self.values)

    @property
    def minimum(self) -> float:
        """The smallest value."""
        return min(self.values)

    @property
    def is_constant(self) -> bool:
        """Whether every value is the same."""
        return len(set(self.values)) == 1


SignalSpec = Annotated[Constant | Step | Ramp | Sine | Square | Table, Field(discriminator="type")]


def _coerce(value):
    """A bare number is a constant signal."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return {"type": "constant", "value": float(value)}
    return value


_ADAPTER = TypeAdapter(SignalSpec)


def make_signal(value) -> _Signal:
    """Build a signal from a number, a mapping or an existing signal."""
    if isinstance(value, _Signal):
        return value
    return _ADAPTER.validate_python(_coerce(value))


#: A field type for problem files: a number (constant) or a `{type: ...}` mapping.
Signal = Annotated[SignalSpec, BeforeValidator(_coerce)]
