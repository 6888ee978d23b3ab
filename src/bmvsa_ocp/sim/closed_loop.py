"""Closed-loop simulation: the symbolic joint model as plant, any `Controller`, sensors, a log.

The plant is integrated by CasADi's CVODES (variable-order BDF with error control, relative
tolerance `tolerance`, default 1e-9) or, on request, by fixed-step RK4 with `substeps` steps
per controller sample (4th order; at the default 1 ms sample and 10 substeps the local error on
the 39 Hz mode is below 1e-9 rad). The controller runs at its own sample time with zero-order
hold. The external moment is a continuous signal of the world, not a sampled one: over each
plant substep it is interpolated linearly between its values at the substep's two ends (the end
value taken just before the end, so a step at a substep boundary acts from that boundary on),
exact for constants, ramps and steps on the grid, second order in the substep for anything else.
The valves saturate at ±q_max (physically); the commanded flow is logged beside the applied one.

Cables only pull. The plant is the rigid-cable joint, valid only while both cable tensions
are ≥ 0 (the paper's assumptions): at the first sample where a tension would be negative — the
model would let the cable push — the run stops there (`cable_slack: stop`, the default), and
the result says when and which cable (`SimulationResult.slack`); with `cable_slack: flag` it
goes on and the log is marked outside the model's validity from that sample on. (A plant that
lets link and pistons separate needs the elastic-cable model with pistons as their own degrees
of freedom, and a link with inertia: not the rigid Table I joint.)

Faults (`sim/faults.py`): a stuck valve replaces its input, a sensor fault what the controller
measures, a gas leak is the plant's own physics (`PlantSettings.gas_leaks`, the leaking
chamber's gas constant decays in the plant's equations). A command that is not a number — a
controller fed a dropped-out gauge's NaN — closes that valve (zero flow, or the spool
centred: the valve amplifier's safe state), so the plant never integrates a NaN; the log's
`q.._cmd` keeps the NaN.

The log is a reference table (docs/outputs.md#trajectory-tables columns, row k holds the flow
applied on [t_k, t_k+1)) plus `controller_time` (wall time of the controller's step) and the
controller's own signals, so the same exporter and the same independent re-simulation check
apply to it. A run with faults also logs what the controller measured: `theta_measured`,
`omega_measured`, `P11_measured` … `P22_measured` (NaN where a gauge dropped out).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np

from bmvsa_ocp.control.base import Controller, Measurement
from bmvsa_ocp.models.components import IDEAL, ModelComponents, as_components
from bmvsa_ocp.models.components.valve import spool_for_flow
from bmvsa_ocp.models.joint import FLOW_INPUTS, JointModel, joint_model
from bmvsa_ocp.models.leak import GasLeak
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.sim.faults import GAUGES, FaultSchedule, gas_leaks

#: What a controller commands unless it says otherwise (`command_names`): the valve flows.
FLOW_NAMES = tuple(v.name for v in FLOW_INPUTS)


@dataclass(frozen=True)
class SensorSettings:
    """Encoder resolution [rad/count] (None: exact), pressure-gauge noise σ [Pa] (None: none),
    joint rate from the exact state or by differencing encoder readings, and the noise seed."""

    encoder_resolution: float | None = None
    pressure_noise: float | None = None
    velocity: Literal["exact", "difference"] = "exact"
    seed: int = 0


@dataclass(frozen=True)
class PlantSettings:
    """The plant: its own parameters and physics components (plant–model mismatch lives here;
    a gas-law name is accepted for `components`)."""

    params: JointParameters = field(default_factory=JointParameters)
    components: ModelComponents | str = IDEAL
    integrator: Literal["cvodes", "rk4"] = "cvodes"
    tolerance: float = 1e-9
    substeps: int = 1
    valve_saturation: bool = True
    #: at a cable tension < 0 (outside the rigid-cable model): `stop` the run there, or `flag`
    cable_slack: Literal["stop", "flag"] = "stop"
    #: leaking accumulators (a fault, `models/leak.py`): the model then carries a clock state
    gas_leaks: tuple[GasLeak, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "components", as_components(self.components))
        object.__setattr__(self, "gas_leaks", tuple(self.gas_leaks))

    @property
    def gas_law(self) -> str:
        """The plant's gas law."""
        return self.components.gas_law

    @property
    def model(self) -> JointModel:
        """The model the plant integrates (its components and leaks): also the one its log is
        re-simulated with."""
        return joint_model(self.components, self.gas_leaks)


class Plant:
    """One controller sample of the plant, built once: x_{k+1} = Φ(x_k, q_k, τ_ext)."""

    def __init__(self, settings: PlantSettings, sample_time: float) -> None:
        self.settings = settings
        self.model = settings.model
        x = ca.SX.sym("x", self.model.nx)
        u = ca.SX.sym("u", self.model.nu)
        d = ca.SX.sym("d", 2)  # τ_ext at the substep's start and (just before) its end
        time = ca.SX.sym("t")
        p = ca.DM(settings.params.vector())
        h = sample_time / settings.substeps
        moment = d[0] + (d[1] - d[0]) * time / h
        dae = {"x": x, "t": time, "p": ca.vertcat(u, d), "ode": self.model.ode(x, u, moment, p)}
        if settings.integrator == "cvodes":
            opts = {"reltol": settings.tolerance, "abstol": settings.tolerance * 1e-5}
            self._step = ca.integrator("plant", "cvodes", dae, 0.0, h, opts)
        else:
            opts = {"number_of_finite_elements": 1, "simplify": True}
            self._step = ca.integrator("plant", "rk", dae, 0.0, h, opts)
        self._h = h
        self._outputs = self.model.output_function(("P11", "P12", "P21", "P22"))
        self._tensions = self.model.output_function(("T1", "T2"))
        self._p = settings.params.vector()

    def advance(self, x: np.ndarray, q: np.ndarray, tau_ext, t: float) -> np.ndarray:
        """State after one controller sample from t, τ_ext linear over each substep."""
        n, h = self.settings.substeps, self._h
        ends = t + h * np.concatenate([np.arange(n), np.arange(1, n + 1) - 1e-9])
        d = np.asarray(tau_ext(ends), dtype=float).ravel()
        for s in range(n):
            x = np.array(self._step(x0=x, p=np.concatenate([q, d[[s, n + s]]]))["xf"]).ravel()
        return x

    def tensions(self, x: np.ndarray, tau: float) -> np.ndarray:
        """Cable tensions (T1, T2) [N] at state `x` under moment `tau` (eq. 16)."""
        return np.array(self._tensions(x, np.zeros(self.model.nu), [tau], self._p)).ravel()

    def pressures(self, x: np.ndarray, tau: float) -> np.ndarray:
        """The plant's outputs (pressures among them) at state `x` under moment `tau`, for the
        sensors."""
        return np.array(self._outputs(x, np.zeros(self.model.nu), [tau], self._p)).ravel()

    def input_for(self, command: np.ndarray, names: tuple[str, ...], pressures) -> np.ndarray:
        """The plant's input for a controller's command: the command itself when the
        controller commands what the plant takes; flows commanded to orifice valves go through
        a valve driver that inverts the orifice law at the measured pressures."""
        if names == self.model.input_names:
            return np.asarray(command, dtype=float)
        valve = self.settings.components.orifice
        if valve is not None and names == FLOW_NAMES:
            return spool_for_flow(valve, command, pressures)
        raise ValueError(
            f"the controller commands {names}, the plant takes {self.model.input_names}"
        )


class Sensors:
    """Encoder and pressure gauges (docs/physics.md#sensors: proprioceptive only), and their
    faults (`faults`, a run's `FaultSchedule`)."""

    def __init__(
        self, settings: SensorSettings, sample_time: float, faults: FaultSchedule | None = None
    ) -> None:
        self.settings = settings
        self.rng = np.random.default_rng(settings.seed)
        self.dt = sample_time
        self.faults = faults or FaultSchedule()
        self._last_theta: float | None = None

    def measure(self, t: float, x: np.ndarray, pressures: np.ndarray) -> Measurement:
        """What the controller sees at time `t`: quantised angle, rate (exact or differenced) and
        noisy gauge pressures, with the sensor faults active at `t` (a glitched encoder's
        offset after quantisation, a biased gauge's bias after its noise, a dropped-out gauge's
        NaN)."""
        s = self.settings
        theta = x[0]
        if s.encoder_resolution:
            theta = np.round(theta / s.encoder_resolution) * s.encoder_resolution
        theta = theta + self.faults.encoder_offset(t)
        if s.velocity == "exact" or self._last_theta is None:
            omega = x[1]
        else:
            omega = (theta - self._last_theta) / self.dt
        self._last_theta = theta
        p = np.array(pressures, dtype=float)
        if s.pressure_noise:
            p = p + self.rng.normal(0.0, s.pressure_noise, 4)
        p = self.faults.gauges(t, p)
        return Measurement(t=t, theta=float(theta), omega=float(omega), pressures=p)


@dataclass
class SimulationResult:
    """The log table and what the loop measured about itself."""

    table: dict[str, np.ndarray]
    controller: str
    sample_time: float
    wall_time: float
    failures: int
    #: the first sample at which a cable would push: {"time", "cable", "tension"}, or None
    slack: dict | None = None
    #: one record per injected fault (`FaultSchedule.records`), empty without faults
    faults: list[dict] = field(default_factory=list)
    #: every fault the controller detected (`control.diagnosis.FaultEvent.as_dict`)
    detections: list[dict] = field(default_factory=list)


def simulate(
    controller: Controller,
    plant: PlantSettings,
    x_init: np.ndarray,
    duration: float,
    tau_ext,
    reference,
    limits: Limits,
    sensors: SensorSettings | None = None,
    progress=None,
    faults: tuple = (),
) -> SimulationResult:
    """Run the loop for `duration` seconds; `reference(t)` gives θ_ref and K_joint_ref rows.
    `progress(seconds)`, if given, is told the simulated time of every sample as it is done.
    `faults`: the scenario's faults (`sim/faults.py`); its gas leaks must be the plant's own
    (`PlantSettings.gas_leaks`: they are physics, integrated with the plant)."""
    if gas_leaks(faults) != plant.gas_leaks:
        raise ValueError(
            f"the faults' gas leaks {gas_leaks(faults)} are not the plant's {plant.gas_leaks}: "
            "give them as PlantSettings.gas_leaks (Simulation does)"
        )
    dt = controller.sample_time
    n = round(duration / dt)
    sim_plant = Plant(plant, dt)
    schedule = FaultSchedule(tuple(faults))
    sens = Sensors(sensors or SensorSettings(), dt, schedule)
    model = sim_plant.model
    lo, hi = model.input_bounds(limits, plant.params)
    commands = getattr(controller, "command_names", FLOW_NAMES)
    X = np.zeros((model.nx, n + 1))
    U = np.zeros((model.nu, n + 1))
    Q_cmd = np.zeros((len(commands), n + 1))
    timing = np.zeros(n + 1)
    failed = np.zeros(n + 1)
    signals = {name: np.full(n + 1, np.nan) for name in controller.signal_names}
    measured = np.full((6, n + 1), np.nan)  # θ, θ̇, P11 … P22 as the controller saw them
    x = np.asarray(x_init, dtype=float).copy()
    slack = None
    t_wall = time.perf_counter()
    for k in range(n + 1):
        t = k * dt
        tau = float(np.asarray(tau_ext(np.array([t]))).ravel()[0])
        if slack is None:
            slack = _slack(sim_plant.tensions(x, tau), t)
            if slack is not None and plant.cable_slack == "stop":
                X[:, k], U[:, k] = x, U[:, k - 1] if k else 0.0
                n = k  # the log ends at the first sample outside the model
                break
        gauges = sim_plant.pressures(x, tau)
        meas = sens.measure(t, x, gauges)
        if k == 0:
            controller.reset(meas)
        t0 = time.perf_counter()
        out = controller.step(meas)
        timing[k] = time.perf_counter() - t0
        q = sim_plant.input_for(out.flows, commands, meas.pressures)
        q = np.where(np.isfinite(q), q, 0.0)  # a command that is not a number: valve closed
        q = np.clip(q, lo, hi) if plant.valve_saturation else q
        q = schedule.valve_inputs(t, q, gauges[:4], plant.components.orifice)
        X[:, k], U[:, k], Q_cmd[:, k], failed[k] = x, q, out.flows, out.failed
        measured[:, k] = [meas.theta, meas.omega, *meas.pressures]
        for name, value in out.signals.items():
            signals[name][k] = value
        if k < n:
            x = sim_plant.advance(x, q, tau_ext, t)
            if progress is not None:
                progress(dt)
    wall = time.perf_counter() - t_wall
    if n > 0:
        U[:, n] = U[:, n - 1]  # the last row repeats the last applied flow (docs/outputs.md)
    X, U, Q_cmd, timing, failed, measured = (
        a[..., : n + 1] for a in (X, U, Q_cmd, timing, failed, measured)
    )
    signals = {name: v[: n + 1] for name, v in signals.items()}
    t = np.arange(n + 1) * dt
    table = _log_table(sim_plant.model, plant.params, t, X, U, tau_ext, reference)
    table.update({f"{c}_cmd": Q_cmd[i] for i, c in enumerate(commands)})
    table["controller_time"] = timing
    table["controller_failed"] = failed
    table.update(signals)
    if faults:
        names = ("theta", "omega", *GAUGES)
        table.update({f"{c}_measured": measured[i] for i, c in enumerate(names)})
    detections = [e.as_dict() for e in getattr(controller, "fault_events", ())]
    return SimulationResult(
        table,
        controller.name,
        dt,
        wall,
        int(failed.sum()),
        slack,
        schedule.records(t[-1], detections),
        detections,
    )


def _slack(tensions: np.ndarray, t: float) -> dict | None:
    """The record of a cable that would push (tension < 0 beyond round-off), or None."""
    j = int(np.argmin(tensions))
    if tensions[j] >= -1e-9:
        return None
    return {"time": float(t), "cable": j + 1, "tension": float(tensions[j])}


def _log_table(model, params, t, X, U, tau_ext, reference) -> dict[str, np.ndarray]:
    D = np.atleast_2d(np.asarray(tau_ext(t), dtype=float))
    y = model.evaluate_outputs(X, U, D, params.vector())
    table = {"t": t}
    table.update({c: X[i] for i, c in enumerate(model.state_names)})
    table.update({c: U[i] for i, c in enumerate(model.input_names)})
    table.update({c: y[c] for c in model.table_outputs})
    ref = np.asarray(reference(t), dtype=float)
    table["theta_ref"], table["K_joint_ref"] = ref[0], ref[1]
    return table
