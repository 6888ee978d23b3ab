"""Faults injected into a closed-loop simulation (`scenario.faults`, issue 14 item 1).

Each entry of `scenario.faults` is one fault, tagged by `type`:

    {type: valve_stuck, valve: q11, time: 0.2, flow: 0.0}       actuator
    {type: gauge_dropout, gauge: P12, time: 0.2, duration: 0.1} sensor
    {type: gauge_bias, gauge: P21, time: 0.2, bias: 2.0e5}      sensor
    {type: gas_leak, accumulator: 22, time: 0.2, rate: 0.5}     plant
    {type: encoder_glitch, time: 0.2, offset: 0.01}             sensor

When each acts. The controller's commands are held over a sample (zero-order hold) and the
sensors are read at the samples, so a valve or sensor fault acts from the first controller
sample at or after its `time` (within `TIME_TOLERANCE`); a gas leak is continuous physics and
starts at `time` exactly (`models/leak.py`).

- valve_stuck: the valve delivers `flow` [m³/s] whatever is commanded (0: stuck closed); the
  log's `q..` column is the flow applied, `q.._cmd` the command. With orifice valves the input
  is a spool command: the valve sticks at the spool opening that passes `flow` at that moment's
  (true) line pressure, `valve.spool_for_flow`, and the spool command is held there. Its flow
  then follows the orifice law as the pressure changes — a stuck spool passes a
  pressure-dependent flow, not a constant one — and a spool that lags its command
  (`bandwidth`) settles to that opening with its own lag. `flow: 0` closes it for good.
- gauge_dropout: the gauge reads NaN (no measurement) on [time, time + duration). The sensor
  layer delivers the NaN as it is; what a controller does with it is the controller's business
  (detection and accommodation are item 2). The loop itself never integrates a NaN: a command
  that is not a number closes that valve (the valve amplifier's safe state, `closed_loop`).
- gauge_bias: the gauge reads `bias` [Pa] too much from `time` on (after its noise).
- gas_leak: the gas constant C of that accumulator decays as C exp(−rate (t − time)) from
  `time` on: a change of the plant's equations, integrated by the plant and by the verifier.
- encoder_glitch: the encoder's reading jumps by `offset` [rad] at `time` and keeps it (after
  quantisation; a differenced rate sees the jump as one spike).

Several biases, glitches or leaks of one target add up (leaks multiply their factors); dropout
windows overlap; a valve sticks once. `FaultSchedule` applies the faults during one run and
records when each took effect (written to metadata.json by `sim/runner.py`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from bmvsa_ocp.models.components.valve import spool_for_flow
from bmvsa_ocp.models.description import CHAMBERS, GAUGES, VALVES
from bmvsa_ocp.models.leak import GasLeak

_STRICT = ConfigDict(extra="forbid", frozen=True, validate_default=True)

#: The accumulators, named by their chamber (the valves and gauges: `models.description`).
ACCUMULATORS = CHAMBERS
#: A sample at t_k counts as at or after a fault's `time` when t_k ≥ time − this [s].
TIME_TOLERANCE = 1e-9


class ValveStuck(BaseModel):
    """A valve that delivers `flow` from `time` on, whatever is commanded."""

    model_config = _STRICT
    type: Literal["valve_stuck"]
    valve: Literal["q11", "q12", "q21", "q22"] = Field(description="the valve of that line")
    time: float = Field(ge=0, description="s; from the first sample at or after it")
    flow: float = Field(
        description="m³/s delivered (0: stuck closed); orifice valves: the spool opening that "
        "passes it at the moment of sticking"
    )


class GaugeDropout(BaseModel):
    """A pressure gauge that reads NaN (no measurement) for `duration` seconds."""

    model_config = _STRICT
    type: Literal["gauge_dropout"]
    gauge: Literal["P11", "P12", "P21", "P22"] = Field(description="the gauge of that chamber")
    time: float = Field(ge=0, description="s; the window is [time, time + duration)")
    duration: float = Field(gt=0, description="s")


class GaugeBias(BaseModel):
    """A pressure gauge that reads `bias` too much from `time` on."""

    model_config = _STRICT
    type: Literal["gauge_bias"]
    gauge: Literal["P11", "P12", "P21", "P22"] = Field(description="the gauge of that chamber")
    time: float = Field(ge=0, description="s")
    bias: float = Field(description="Pa added to the reading")


def _chamber_name(value):
    """A chamber named by a number, as YAML reads `accumulator: 11`, is its name "11"."""
    return str(value) if isinstance(value, int) and not isinstance(value, bool) else value


class GasLeakFault(BaseModel):
    """An accumulator whose gas constant C decays as C exp(−rate (t − time)) (the plant)."""

    model_config = _STRICT
    type: Literal["gas_leak"]
    accumulator: Annotated[Literal["11", "12", "21", "22"], BeforeValidator(_chamber_name)] = Field(
        description="the chamber's accumulator (its gauge is P<accumulator>)"
    )
    time: float = Field(ge=0, description="s; the leak starts exactly then")
    rate: float = Field(gt=0, description="1/s")

    def leak(self) -> GasLeak:
        """The leak as the plant model takes it."""
        return GasLeak(self.accumulator, self.time, self.rate)


class EncoderGlitch(BaseModel):
    """The encoder's reading jumps by `offset` at `time` and keeps it."""

    model_config = _STRICT
    type: Literal["encoder_glitch"]
    time: float = Field(ge=0, description="s")
    offset: float = Field(description="rad added to the reading")


Fault = Annotated[
    ValveStuck | GaugeDropout | GaugeBias | GasLeakFault | EncoderGlitch,
    Field(discriminator="type"),
]
#: The `type` tags of `scenario.faults` entries.
FAULT_TYPES = ("valve_stuck", "gauge_dropout", "gauge_bias", "gas_leak", "encoder_glitch")


def fault_end(fault) -> float:
    """The last time [s] a fault needs inside the run: its onset, or a dropout's end."""
    return fault.time + fault.duration if isinstance(fault, GaugeDropout) else fault.time


def fault_problems(faults, duration: float, flow_max: float) -> list[tuple[str, str]]:
    """What is wrong with `faults` for a run of `duration` s whose valves pass at most
    `flow_max` m³/s: (field path under `scenario.faults`, message) pairs, empty when fine."""
    out = []
    stuck: dict[str, int] = {}
    for i, f in enumerate(faults):
        where = f"[{i}]"
        if f.time > duration + TIME_TOLERANCE:
            out.append(
                (
                    f"{where}.time",
                    f"expected a time within scenario.duration = {duration:g} s, got {f.time:g}",
                )
            )
        elif isinstance(f, GaugeDropout) and fault_end(f) > duration + TIME_TOLERANCE:
            out.append(
                (
                    f"{where}.duration",
                    f"the dropout would end at {fault_end(f):g} s, after scenario.duration = "
                    f"{duration:g} s; expected duration ≤ {duration - f.time:g} s",
                )
            )
        if isinstance(f, ValveStuck):
            if abs(f.flow) > flow_max * (1 + 1e-12):
                out.append(
                    (
                        f"{where}.flow",
                        f"expected |flow| ≤ the valve's largest flow {flow_max:.4g} m³/s, "
                        f"got {f.flow:g}",
                    )
                )
            if f.valve in stuck:
                out.append(
                    (
                        f"{where}.valve",
                        f"valve {f.valve} already sticks (faults[{stuck[f.valve]}]); "
                        "expected one valve_stuck per valve",
                    )
                )
            stuck.setdefault(f.valve, i)
    return out


def gas_leaks(faults) -> tuple[GasLeak, ...]:
    """The plant's gas leaks among `faults` (what `PlantSettings.gas_leaks` takes)."""
    return tuple(f.leak() for f in faults if isinstance(f, GasLeakFault))


@dataclass
class FaultSchedule:
    """The faults of one run, applied at the samples (module docstring); built fresh per run,
    it remembers when each fault took effect (`records`)."""

    faults: tuple = ()
    #: the sample time [s] at which fault i took effect, by index
    active_from: dict[int, float] = field(default_factory=dict)
    #: what a stuck orifice valve holds: fault index -> spool command
    held_spools: dict[int, float] = field(default_factory=dict)

    def _acts(self, i: int, fault, t: float) -> bool:
        """Whether fault `i` acts at the sample at `t` (the first such sample is recorded)."""
        on = t >= fault.time - TIME_TOLERANCE
        if isinstance(fault, GaugeDropout):
            on = on and t < fault_end(fault) - TIME_TOLERANCE
        if on:
            self.active_from.setdefault(i, float(t))
        return on

    def valve_inputs(self, t: float, u: np.ndarray, pressures: np.ndarray, orifice=None):
        """The plant's input at sample time `t` with the stuck valves' in place of `u`: their
        flow (ideal valves), or their held spool command (orifice valves; the spool opening
        that passes `flow` at the true line `pressures` of the sample of sticking)."""
        u = np.array(u, dtype=float)
        for i, f in enumerate(self.faults):
            if not isinstance(f, ValveStuck) or not self._acts(i, f, t):
                continue
            j = VALVES.index(f.valve)
            if orifice is None:
                u[j] = f.flow
            else:
                if i not in self.held_spools:
                    self.held_spools[i] = float(spool_for_flow(orifice, f.flow, pressures[j]))
                u[j] = self.held_spools[i]
        return u

    def encoder_offset(self, t: float) -> float:
        """The glitches' offset of the encoder's reading at `t` [rad]."""
        return sum(
            f.offset
            for i, f in enumerate(self.faults)
            if isinstance(f, EncoderGlitch) and self._acts(i, f, t)
        )

    def gauges(self, t: float, readings: np.ndarray) -> np.ndarray:
        """The gauges' readings at `t` with their biases added and their dropouts as NaN."""
        p = np.array(readings, dtype=float)
        for i, f in enumerate(self.faults):
            if isinstance(f, GaugeBias) and self._acts(i, f, t):
                p[GAUGES.index(f.gauge)] += f.bias
        for i, f in enumerate(self.faults):
            if isinstance(f, GaugeDropout) and self._acts(i, f, t):
                p[GAUGES.index(f.gauge)] = np.nan
        return p

    def records(self, log_end: float, detections: list[dict] = ()) -> list[dict]:
        """One entry per fault for metadata.json: its spec, its `time`, whether the run reached
        it (`injected`), when it took effect, and `detected_at`/`action`: the controller's
        first detection of that fault type and target at or after it took effect
        (`control.diagnosis`), null if it made none."""
        out = []
        for i, f in enumerate(self.faults):
            if isinstance(f, GasLeakFault):  # continuous: from `time` exactly
                start = f.time if f.time <= log_end + TIME_TOLERANCE else None
            else:
                start = self.active_from.get(i)
            found = _first_detection(f, start, detections)
            entry = {
                "spec": f.model_dump(mode="json"),
                "time": f.time,
                "injected": start is not None,
                "active_from": start,
                "detected_at": None if found is None else found["detected_at"],
                "action": None if found is None else found["action"],
            }
            if i in self.held_spools:
                entry["held_spool_command"] = self.held_spools[i]
            out.append(entry)
        return out


def fault_target(fault) -> str:
    """What a fault acts on, as detections name it: the valve, the gauge, the accumulator, or
    `encoder`."""
    for key in ("valve", "gauge", "accumulator"):
        if hasattr(fault, key):
            return getattr(fault, key)
    return "encoder"


def _first_detection(fault, start: float | None, detections) -> dict | None:
    """The first detection of this fault's type and target at or after it took effect."""
    if start is None:
        return None
    hits = [
        d
        for d in detections
        if d["type"] == fault.type
        and d["target"] == fault_target(fault)
        and d["detected_at"] >= start - TIME_TOLERANCE
    ]
    return min(hits, key=lambda d: d["detected_at"]) if hits else None


def false_alarms(faults, detections) -> list[dict]:
    """The detections that match no injected fault (type and target), in time order."""
    known = {(f.type, fault_target(f)) for f in faults}
    return [d for d in detections if (d["type"], d["target"]) not in known]
