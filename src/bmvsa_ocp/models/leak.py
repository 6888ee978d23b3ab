"""A gas leak in an accumulator: a plant fault (`scenario.faults: [{type: gas_leak, ...}]`).

The gas constant of a chamber, C in its P v = C (eq. 2; C is proportional to the amount of
gas), decays exponentially from the leak's onset:

    C_c(t) = C · exp(−rate (t − time))   for t ≥ time,   C before,

and several leaks of one chamber multiply. The pressure, stiffness, energy (and, for the
thermal gas, heat capacity) of that chamber use C_c; the other three keep C.

A leak makes the plant's equations depend on time, and the joint model is an autonomous ODE
ẋ = f(x, u, τ_ext, p). So a leaking plant carries one more state, the clock `fault_clock`
(dτ/dt = 1, τ = 0 at the start of the run: it *is* the run's time), and C_c is the closed form
above in it. Anything that integrates the model — the closed-loop plant and the independent
re-simulation of its log (`verify.py`) — then integrates the same leak with no schedule of its
own: the clock is in the logged state, the leak in the model. The leak is not a file key of
`model:` or `plant:` (controllers' models never carry one); it comes from the scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from bmvsa_ocp.models.description import CHAMBERS, Variable

#: The state a leaking plant adds: the run's time [s].
CLOCK = Variable("fault_clock", "s", 1.0, "the run's time, for the plant's time-dependent faults")
#: The outputs a leaking plant adds: the gas constant of each chamber [Pa m³].
GAS_CONSTANT_OUTPUTS = tuple(f"C{c}" for c in CHAMBERS)


@dataclass(frozen=True)
class GasLeak:
    """One leak: the chamber ("11", "12", "21" or "22"), its onset [s] and its rate [1/s]."""

    accumulator: str
    time: float
    rate: float

    def __post_init__(self) -> None:
        if self.accumulator not in CHAMBERS:
            raise ValueError(f"accumulator must be one of {CHAMBERS}, got {self.accumulator!r}")
        if self.time < 0 or self.rate <= 0:
            raise ValueError(f"a leak needs time ≥ 0 and rate > 0, got {self.time}, {self.rate}")


def gas_factors(leaks: tuple[GasLeak, ...], clock) -> list:
    """C_c / C of the four chambers at time `clock` (symbolic or a number)."""
    factors = []
    for chamber in CHAMBERS:
        decay = sum(
            (k.rate * ca.fmax(0, clock - k.time) for k in leaks if k.accumulator == chamber), 0
        )
        factors.append(ca.exp(-decay) if isinstance(decay, ca.SX | ca.MX) else np.exp(-decay))
    return factors


def gas_factor(leaks: tuple[GasLeak, ...], accumulator: str, t) -> np.ndarray:
    """C_c(t) / C of one chamber at the times `t` (numbers): the closed form, for checks."""
    t = np.asarray(t, dtype=float)
    decay = sum(
        (k.rate * np.maximum(0.0, t - k.time) for k in leaks if k.accumulator == accumulator),
        np.zeros_like(t),
    )
    return np.exp(-decay)


def with_clock(state: np.ndarray, t: float = 0.0) -> np.ndarray:
    """A state of the leak-free model with the clock appended (the last state), at time t."""
    return np.append(np.asarray(state, dtype=float), t)
