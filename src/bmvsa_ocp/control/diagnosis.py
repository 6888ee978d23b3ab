"""Fault detection, isolation and accommodation for the NMPC (issue 14, item 2).

What the controller has: the encoder, the four gauges, the flows it commanded and its own
model's prediction of every sample (the last plan's next state). Each fault leaves its own
mark on the residuals between them:

- **gauge dropout**: a reading that is not a number. Detected at once; the chamber's pressure
  is replaced by its model estimate (C over the gas volume of the predicted oil at the
  measured angle) until the gauge reads again.
- **encoder glitch**: θ measured − θ predicted over one sample larger than any moment within
  the load could make it, ½ (2 τ_b + τ_m)/J_eff dt², and than the model's recent errors
  (`GLITCH_RATIO` × their decaying peak), between `GLITCH_MIN` and `GLITCH_FLOOR`. The jump is
  taken as an offset and removed from every later reading. A glitch leaves the next samples
  consistent: another large error within `GLITCH_CONFIRM` samples revokes it (the prediction
  was off — a plan against a limit, a saturated valve — not the encoder), and none is looked
  for during `GLITCH_QUIET`.
- **gauge bias**: a gauge's reading jumps in one sample (against its last reading moved by
  the sample's commands) by more than the oil the commands do not explain could move it.
  The test is on the pressure the jump amounts to, C Δv / v²
  (a fixed oil threshold would miss at high pressure what it finds at the precharge, since
  the same offset moves the implied oil by C ΔP / P²): beyond `BIAS_JUMP` of P0, and beyond
  `BIAS_MARGIN` times what the largest unexplained flow (a valve stuck against its command,
  2 q_max) moves the pressure in one sample; and the sample before moved the gauge by less
  than half of that (a step, not a fast leak's ramp). The jump is mapped back to a pressure offset,
  which is removed from that gauge's later readings (isolated). A bias is a step: if the next
  sample, with the offset removed, moves on the same way by more than half the threshold, it
  was a ramp (a leak beyond ~1.6 /s on the top design moves a gauge that much every sample),
  and the bias is revoked.
- **valve stuck / gas leak**: over a window of `WINDOW` seconds the oil a gauge implies moves
  at a rate the commanded flow does not explain, by more than an allowance for noise and for
  a gas that is not isothermal, for long enough to make `CUSUM_VOLUME` of v0. The line's
  history since the change point tells the two apart where the commands varied
  (`_hypotheses`: a stuck valve's implied oil runs straight in time, a leaking line's
  y − ∫q_cmd does; the better line must leave less residual by `DECISIVE` squared noise
  levels; a line that rises is no leak). Where it cannot, an outflow beyond `LEAK_FLOW` q_max
  is no valve's (a valve delivers at most q_max): the gas constant of that accumulator falls
  (its gauge reads less than the model's C/v), a leak. Otherwise the line is a suspect: its valve
  is commanded a step away from its last command, by what refills the drain a leak would make
  (the right command if it leaks; if it is stuck, none matters), and the samples that follow
  tell (a working valve's line follows the step, a stuck one's does not; `SUSPECT_TIME`).
  A stuck valve's flow is fixed in the NMPC's model: it re-plans with the three valves left.
  The declared stuck valve's evidence then starts afresh (its CUSUM at zero, its drift
  observer on the reading): if it again sums to `CUSUM_VOLUME` of oil the fixed flow does not
  explain, the history since then tells a leak from a misjudged stuck flow (fixed anew), a
  tie being a suspect again (`_recheck_stuck`).
- **slow drift** (a leak whose drain λ V_gas stays within the CUSUM's allowance, e.g. 0.05–0.1
  /s): s = y − ∫q_cmd per line over the last `DRIFT_SAMPLES` samples. Noise scatters s, a
  bias steps it, a leak makes it fall in a ramp from its onset. The best ramp from an unknown
  onset (a hinge, (t − t_c)+, least squares over every change point) is a drift when its
  slope exceeds an allowance by `DRIFT_Z` standard errors (from the noise of s measured on
  its second differences) and it fits better than the best step. The allowance is the
  model's own drift as the run measured it (`DRIFT_RATIO` × its decaying peak, measured
  late), at least `DRIFT_MIN` q_max. The drift is then told a leak or a stuck valve as
  above (a tie within `DRIFT_TIE_FLOW` q_max, falling: a leak).
- **gas leak, accommodated**: the drain of the line's implied oil (what the model's gas law
  reads as oil leaving, λ V_gas) is re-fitted every sample and taken as a known outflow by
  the drift observer and the NMPC's oil estimate; the gas left f = C/C0 decays with it, and
  the NMPC keeps the leaking gas's true volume f v_model above v_min (its lower bound / f).
  A drain beyond what the valve refills is accommodated still, up to `LEAK_HOLD_FLOW` q_max:
  the plan uses the other chambers too (at 0.5 /s, 1.3–1.4 q_max, the hold let a cable go
  slack within 40 ms; accommodated, no limit is left). Beyond it, or with a gas left below
  v_min / v_max (no volume then keeps the true one above v_min), a declared safe hold
  (valves closed), and the controller says so.

Every detection is an event (type, target, time, action, estimate); `sim/runner.py` matches
them with the injected faults for metadata.json, and lists events that match none as false
alarms. The thresholds are derived from the design and the sample time, not tuned per run.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from bmvsa_ocp.control.base import Measurement
from bmvsa_ocp.models.description import CHAMBERS, GAUGES, VALVES
from bmvsa_ocp.models.kinematics import gas_volumes, piston_positions
from bmvsa_ocp.params import JointParameters, Limits

ACCUMULATORS = CHAMBERS
#: smallest one-sample θ prediction error taken for a glitch [rad]: a plan's one-sample
#: prediction is off by up to ~0.01 rad when the model is wrong (the robust scenario of
#: problems/nmpc_vs_paper.yaml: a gas with heat transfer, C +10 %; the position servo there
#: raised four false glitches at 1.5e-3)
GLITCH_FLOOR = 1.5e-2
#: ... unless the errors of the run say the model predicts better: the threshold is
#: `GLITCH_RATIO` times the decaying peak of the recent errors (forgotten over
#: `GLITCH_MEMORY` [s]), between `GLITCH_MIN` and the floor
GLITCH_MIN = 3e-3
GLITCH_RATIO = 4.0
GLITCH_MEMORY = 1.0
#: a glitch is revoked if another large θ error follows within this many samples (the
#: prediction was off, not the encoder), and no glitch is looked for during `GLITCH_QUIET` [s]
GLITCH_CONFIRM = 3
GLITCH_QUIET = 0.5
#: a one-sample jump of a gauge's reading beyond this fraction of P0 (40 kPa at Table I: 8 σ
#: of 5 kPa gauge noise) that the commands do not explain is a bias ...
BIAS_JUMP = 2e-2
#: ... and beyond this multiple of the pressure step the largest unexplained flow (2 q_max, a
#: valve stuck against its command) makes in one sample, (P² / C) 2 q_max dt. Measured on the
#: top-of-range design at ~5.5 MPa: at 3 a 60 kPa bias on P12 was missed (and its step then
#: read as a stuck valve); at 2 it is found, and a leak's ramp passes for a bias only beyond
#: ~2 /s (0.5 % of P a sample per 1 /s)
BIAS_MARGIN = 2.0
#: ... and a step, not a ramp: the gauge's unexplained move in the sample before stays
#: within this fraction of the threshold (a leak fast enough to move it past the threshold
#: every sample would otherwise be "found" as a bias every sample); so does the sample after,
#: with the offset removed, or the bias is revoked (2.5 /s on the top design's accumulator
#: 21 moved P21 by −69 kPa in its first sample, a false bias before the leak was found)
BIAS_QUIET_BEFORE = 0.5
#: the flow residual: averaged over `WINDOW` [s]; what exceeds an allowance of `FLOW_RESIDUAL`
#: q_max (with 5 kPa gauge noise the average's scatter is ~7 % of q_max at Table I) is summed
#: (a CUSUM) until it makes `CUSUM_VOLUME` of v0 of oil the commands do not explain. Model
#: mismatch shows here too: on the robust scenario of problems/nmpc_vs_paper.yaml (a gas with
#: heat transfer, τ_th = 1 s, C +10 %) the residual reaches 0.4 q_max for ~20 ms; counting
#: samples over a fixed threshold raised a false stuck valve there, the CUSUM does not (10 s)
WINDOW = 0.04
FLOW_RESIDUAL = 0.25
CUSUM_VOLUME = 1e-3
#: samples of the residual that say how large the unexplained flow is at detection, when the
#: CUSUM rose within fewer than `ONSET_SAMPLES` samples (otherwise: the oil the gauge shows
#: moved since the CUSUM last stood at zero, the change point, over the time since: unbiased
#: whatever the commands did meanwhile, while the drift observer's residual still lags)
RECENT = 2
ONSET_SAMPLES = 2
#: an outflow beyond this multiple of q_max is not a valve's: the gas constant falls (taken
#: where the history does not decide: a valve stuck at −0.9 q_max showed −1.05 q_max through
#: 5 kPa gauge noise, and an inflow is never a leak)
LEAK_FLOW = 1.05
#: below it, the line's history since the change point tells the two apart where the commands
#: varied: a stuck valve delivers one flow whatever is commanded (the implied oil y is a line
#: in time), a leak drains the line on top of what its working valve delivers (y − ∫q_cmd is
#: a line, falling). The hypothesis whose least-squares line, over at least `FIT_SAMPLES`
#: samples, leaves less residual than the other's by `DECISIVE` squared noise levels (the
#: measured noise of y − ∫q_cmd, or the better line's residual per degree of freedom if
#: larger) is taken; a tie (steady commands, or noise larger than what the commands did)
#: keeps the stuck valve, re-tested. (It was a ratio of 4 between the two residuals: with
#: 5 kPa gauges both are noise, and 0.2–0.3 /s leaks were first taken for stuck valves.)
FIT_SAMPLES = 5
DECISIVE = 16.0
#: a line the history cannot yet call a stuck valve or a leak (a tie at the CUSUM's detection)
#: is a suspect, declared only once told apart: its valve is commanded a step away from its
#: last command, by the drain a leak would make (at least `FLOW_RESIDUAL` q_max), the step the
#: steady commands did not make (a working valve's line follows it, a stuck one's does not).
#: `_hypotheses` is asked every sample for `SUSPECT_TIME` [s]; still a tie then, a leak if its
#: line fits better by `SUSPECT_LEAK_MARGIN` squared noise levels, else a stuck valve: a stuck
#: valve that was a leak is corrected (its fixed flow does not explain what follows, the CUSUM
#: sums again), a leak that was a stuck valve is not. (Declared a stuck valve at once and
#: commanded at the flow its gauge showed, noisy 0.3 /s leaks were false alarms at 50–60 ms,
#: found as leaks 80 ms later, and a 0.5 /s one on the top design lost a cable's tension 5 ms
#: after. With the better fit alone at the end, a valve stuck closed under the paper's law,
#: probed by 0.66 q_max, was taken for a leak: the probe moved the fits by ~1 noise level.)
SUSPECT_TIME = 0.03
SUSPECT_LEAK_MARGIN = 4.0
#: samples of the history kept for that fit (the change point lies within them or the fit
#: takes the latest ones)
HISTORY = 24
#: a leak whose drain of the line's implied oil stays within this multiple of q_max is
#: accommodated (the valve refills what it can, the plan re-made with the drain and the
#: leaking gas's bound); beyond it a declared safe hold. So is a gas left so small that its
#: true volume, f v_model, cannot be kept above v_min anywhere below v_max (f ≤ v_min /
#: v_max): no plan within the limits exists. Measured: at 1 (a drain beyond what the valve
#: refills was a hold) 0.5 /s leaks (1.3–1.4 q_max) slackened a cable within 10–40 ms of the
#: hold; accommodated they keep every limit (Table I 22, top 12, 22). At 1 /s (2.7–2.9 q_max)
#: the accommodated top design left v_min for 0.34 s, the hold nothing: 2 keeps the hold there
LEAK_HOLD_FLOW = 2.0
#: the slow drift test (a leak whose drain stays below the CUSUM's allowance). Per line, the
#: oil the gauge implies less the commanded oil, s = y − ∫q_cmd, over the last `DRIFT_SAMPLES`
#: samples since the line's evidence last restarted: a leak makes it fall in a ramp from its
#: onset, a bias steps it, noise scatters it. The best ramp from an unknown onset (a hinge,
#: least squares over every change point) is a drift when its slope exceeds an allowance by
#: `DRIFT_Z` of its standard errors (from the measured noise of s) and it fits better than the
#: best step (a step is a bias, not a leak)
DRIFT_SAMPLES = 48
DRIFT_Z = 5.0
#: a ramp spans at least `DRIFT_RAMP_MIN` samples (over fewer it is a step). A drift is
#: classified by `_hypotheses` once `FIT_SAMPLES` samples follow its onset; if they cannot
#: tell, a falling drift within `DRIFT_TIE_FLOW` q_max is a leak once `DRIFT_CLASSIFY` samples
#: follow its onset (a valve stuck within that of its command under steady commands is the
#: rarer case, and does less harm taken for a leak than a leak taken for a stuck valve); a
#: larger one, or a rising one (no leak raises the implied oil), is left to the CUSUM
DRIFT_RAMP_MIN = 3
DRIFT_CLASSIFY = 8
DRIFT_TIE_FLOW = 0.5
#: the noise of s [m³] measured from its second differences (σ² = E (Δ²s)² / 6, forgotten over
#: `DRIFT_NOISE_MEMORY` [s]), at least `DRIFT_NOISE_FLOOR` of v0 (noise-free gauges)
DRIFT_NOISE_MEMORY = 1.0
DRIFT_NOISE_FLOOR = 1e-6
#: the allowance on the slope: `DRIFT_RATIO` × the decaying peak (forgotten over
#: `DRIFT_MEMORY` [s]) of the slope of s over `DRIFT_REF` [s] windows beyond what the noise
#: explains (`DRIFT_NOISE_Z` of its standard errors), measured `DRIFT_DELAY` [s] late (a leak
#: building up does not raise it before it is found); at least `DRIFT_MIN` q_max. Until first
#: measured (0.24 s into a run) the CUSUM's allowance, `FLOW_RESIDUAL` q_max. It is the
#: model's own drift: an exact model's is nil (the allowance stays at 0.02 q_max with 5 kPa
#: gauges); the robust plant of problems/nmpc_vs_paper.yaml (heat transfer, C +10 %) drifts
#: by up to ~0.2 q_max with the motion, and the allowance there is 0.1–0.25 q_max (3 × the
#: RMS of the slopes over 2 s instead of the peak fell to ~0.07 q_max in slow motion and
#: raised two false leaks in 10 s, at 4.3 and 5.3 s)
DRIFT_RATIO = 2.0
DRIFT_REF = 0.12
DRIFT_DELAY = 0.12
DRIFT_MEMORY = 10.0
DRIFT_MIN = 0.02
DRIFT_NOISE_Z = 3.0


def _change_bases_at(t: np.ndarray) -> tuple:
    """For samples at times `t`, the centred hinges (t − t_c)+ (change points c up to
    `DRIFT_RAMP_MIN` samples before the end) and steps 1[t ≥ t_c] (c from the second sample),
    each with its Σ(x − x̄)²: ((hinges, sums), (steps, sums))."""
    n = len(t)
    hinge = np.maximum(t[None, :] - t[: n - DRIFT_RAMP_MIN, None], 0.0)
    steps = (np.arange(n)[None, :] >= np.arange(1, n)[:, None]).astype(float)
    out = []
    for basis in (hinge, steps):
        bc = basis - basis.mean(axis=1, keepdims=True)
        sums = np.einsum("ij,ij->i", bc, bc)
        bc.flags.writeable = sums.flags.writeable = False  # shared by `_change_bases`
        out.append((bc, sums))
    return tuple(out)


@lru_cache(maxsize=64)
def _change_bases(n: int, dt: float) -> tuple:
    """`_change_bases_at` for n samples `dt` apart (the bases depend on the spacing only:
    made once, measured 4 × 80 µs a sample before)."""
    return _change_bases_at(dt * np.arange(n))


@dataclass
class FaultEvent:
    """One detection: what, where, when, and what the controller did about it."""

    type: str
    target: str
    detected_at: float
    action: str
    estimate: float | None = None

    def as_dict(self) -> dict:
        """The event for metadata.json."""
        return dict(vars(self))


@dataclass
class FaultDiagnosis:
    """The residuals of the module docstring, sample by sample, and what they decided."""

    params: JointParameters
    sample_time: float
    flow_max: float
    moment_bound: float = 0.0
    #: v_min / v_max of the gas (the least gas a leak may leave, C / C0)
    volume_range: float = 0.25
    #: the controller re-plans with a model (the NMPC): a stuck valve's flow is fixed in it.
    #: False (the paper's law): the stuck valve is reported, its commands left as they are
    replans: bool = True
    events: list[FaultEvent] = field(default_factory=list)
    #: accommodation state: the encoder's offset, the gauges' biases [Pa], the gauges out,
    #: the valves stuck (index -> flow), a declared safe hold (its reason)
    encoder_offset: float = 0.0
    bias: np.ndarray = field(default_factory=lambda: np.zeros(4))
    out: set = field(default_factory=set)
    stuck: dict = field(default_factory=dict)
    hold: str | None = None
    #: an accommodated leak per line: the drain [m³/s] of its implied oil (what the model's
    #: gas law reads as oil leaving) and C_now / C, the gas left (`leak_state`)
    drain: np.ndarray = field(default_factory=lambda: np.zeros(4))
    gas_left: np.ndarray = field(default_factory=lambda: np.ones(4))

    @classmethod
    def for_limits(
        cls,
        params: JointParameters,
        sample_time: float,
        limits: Limits,
        moment_bound: float,
        replans: bool = True,
    ) -> FaultDiagnosis:
        """The diagnosis of a controller with these resolved `limits` (q_max, and the gas
        range v_min / v_max a leak may leave)."""
        volume_range = limits.gas_volume_min / limits.gas_volume_max
        return cls(params, sample_time, limits.flow_max, moment_bound, volume_range, replans)

    @property
    def accommodating(self) -> bool:
        """The model is changed (a valve's flow fixed, a suspect probed, a leak's drain or
        gas bound in) or a hold declared. A screened measurement alone (a dead gauge, a bias,
        a glitch) changes nothing of the model."""
        changed = bool(self.stuck) or bool(np.any(self.drain > 0))
        return changed or bool(np.any(self.gas_left < 1)) or self.hold is not None

    def __post_init__(self) -> None:
        p = self.params
        load = 2 * self.moment_bound + 0.1  # a moment step within the load, and model error
        reach = 0.5 * load / p.effective_inertia * self.sample_time**2
        self._glitch_reach = 3 * reach  # what a moment within the load moves θ in a sample
        self.glitch_threshold = max(GLITCH_FLOOR, self._glitch_reach)
        self._error_peak = np.inf  # no errors seen yet: the floor
        self._residuals: deque = deque(maxlen=max(2, round(WINDOW / self.sample_time)))
        self._last_glitch: FaultEvent | None = None
        self._glitch_quiet_until = -np.inf
        self._drift: np.ndarray | None = None
        self._cusum = np.zeros(4)  # [m³]
        self._onset: tuple[np.ndarray, np.ndarray] | None = None  # (t, oil) at CUSUM = 0
        self._stuck_at: dict[int, float] = {}
        #: stuck valves fixed in the model, not yet told from a leak: line -> (change point,
        #: time fixed, the drain a leak would make [m³/s], the leak's margin at the end, the
        #: valve's stuck flow before, if it had been declared stuck) (`SUSPECT_TIME`)
        self._suspects: dict[int, tuple] = {}
        self._commanded = np.zeros(4)  # ∫ q_cmd dt per line since the first sample [m³]
        self._last_jump = np.zeros(4)  # the last sample's jump over the bias threshold
        self._new_bias: dict = {}  # gauge -> (its bias event, the oil jump) found last sample
        self._leak_onset: dict[int, float] = {}  # an accommodated leak's change point [s]
        self._history: deque = deque(maxlen=HISTORY)  # (t, implied oil, ∫ q_cmd dt)
        # the slow drift test: per line, (t, s) since the evidence last restarted; the noise of
        # s (weighted sum of Δs²/2, its weight); the reference slopes waiting `DRIFT_DELAY`;
        # the model's drift (weighted sum of its squared slopes, its weight)
        self._drift_rows: list[deque] = [deque(maxlen=DRIFT_SAMPLES) for _ in range(4)]
        self._noise = np.zeros((4, 2))
        self._ref_slopes: deque = deque(maxlen=max(1, round(DRIFT_DELAY / self.sample_time)))
        self._model_drift = np.full(4, np.nan)  # its decaying peak [m³/s]; nan: not yet measured

    # ------------------------------------------------------------- screening
    def screen(self, m: Measurement, predicted: np.ndarray | None) -> Measurement:
        """The measurement the estimator should use: the encoder's offset and the gauges'
        biases removed, dropped-out gauges replaced by their model estimate (from the state
        `predicted` for this sample by the last plan, if any)."""
        theta, omega = m.theta - self.encoder_offset, m.omega
        error = None if predicted is None else theta - predicted[0]
        quiet = m.t < self._glitch_quiet_until
        threshold = self._glitch_limit()
        if error is not None and abs(error) <= threshold:
            decay = np.exp(-self.sample_time / GLITCH_MEMORY)
            peak = 0.0 if not np.isfinite(self._error_peak) else decay * self._error_peak
            self._error_peak = max(abs(error), peak)
        if error is not None and abs(error) > threshold and not quiet:
            last = self._last_glitch
            if last is not None and m.t - last.detected_at <= GLITCH_CONFIRM * self.sample_time:
                # a glitch leaves the next samples consistent once its offset is removed: a
                # second large error this soon says the prediction, not the encoder, is off
                self.encoder_offset -= last.estimate
                theta += last.estimate
                self.events.remove(last)
                self._last_glitch = None
                self._glitch_quiet_until = m.t + GLITCH_QUIET
            else:
                self.encoder_offset += error
                theta -= error
                # a rate differenced from the encoder sees the jump as one spike: this
                # sample's rate is the prediction's
                omega = float(predicted[1])
                self._event(
                    "encoder_glitch", "encoder", m.t, "offset removed from the encoder", error
                )
                self._last_glitch = self.events[-1]
        pressures = np.asarray(m.pressures, dtype=float) - self.bias
        for i, name in enumerate(GAUGES):
            if np.isfinite(pressures[i]):
                if name in self.out:
                    self.out.discard(name)
                continue
            if name not in self.out:
                self.out.add(name)
                self._event("gauge_dropout", name, m.t, "replaced by its model estimate")
            pressures[i] = self._model_pressure(i, theta, predicted)
        return Measurement(m.t, theta, omega, pressures)

    def _glitch_limit(self) -> float:
        """This sample's glitch threshold [rad]: `GLITCH_RATIO` × the recent errors' peak,
        within [max(`GLITCH_MIN`, reach), max(`GLITCH_FLOOR`, reach)] (reach: what a moment
        within the load moves θ in one sample, thrice)."""
        low = max(GLITCH_MIN, self._glitch_reach)
        return float(np.clip(GLITCH_RATIO * self._error_peak, low, self.glitch_threshold))

    def _model_pressure(self, i: int, theta: float, predicted: np.ndarray | None) -> float:
        """Chamber i's pressure from the predicted oil at the measured angle (C / v, eq. 2-3)."""
        p = self.params
        if predicted is None:
            return float(p.gas_constant / p.hpa_volume)  # at precharge
        return float(p.gas_constant / self._volume(i, theta, predicted[2 + i]))

    def _volume(self, i: int, theta: float, oil: float) -> float:
        """Chamber i's gas volume [m³] at angle θ with `oil` added to its line (eq. 3, 17)."""
        vec = self.params.vector()
        x = piston_positions(theta, vec)[i // 2]
        pair = [0.0, 0.0]
        pair[i % 2] = oil
        volume = gas_volumes(x, *pair, vec)[i % 2]
        return max(float(volume), 1e-3 * self.params.hpa_volume)

    # ------------------------------------------------------------- oil residuals
    def oil_residuals(self, m: Measurement, oil: np.ndarray, flows: np.ndarray) -> np.ndarray:
        """After the estimate: `oil` is what the (screened) gauges imply [m³], `flows` what was
        commanded over the sample that ended [m³/s]. Returns `oil` with a bias jump found here
        taken out, after checking for one and for a flow residual."""
        dt = self.sample_time
        oil = np.asarray(oil, dtype=float).copy()
        flows = np.asarray(flows, dtype=float)
        self._last_theta = m.theta  # the gas volumes of this sample's leak test
        if self._drift is None:
            self._drift = oil.copy()
            self._last_oil = oil.copy()
            self._history.append((m.t, oil.copy(), self._commanded.copy()))
            return oil
        self._commanded = self._commanded + dt * flows
        leaking = self.drain > 0
        if leaking.any():  # the accommodated leaks: their drain re-measured, their gas spent
            self._track_leaks(m.t, oil, leaking)
        inflow = flows - self.drain
        predicted = self._drift + dt * inflow
        # a bias is a step within one sample: against the last reading moved by this sample's
        # commands (not against the drift observer, which lags a ramp — a fast leak's — by
        # drain / L, and would take it for a bias)
        stepped = self._last_oil + dt * inflow
        jump = oil - stepped
        ratio = self._pressure_jump(jump, m)
        before, self._last_jump = self._last_jump, ratio
        signed = np.sign(jump)
        for i, (event, moved) in list(self._new_bias.items()):
            # a bias is a step: with its offset removed the next sample is quiet. One that
            # moves on, the same way, by more than half the threshold is a ramp (a fast leak):
            # the bias is revoked, the reading given back its offset
            del self._new_bias[i]
            if ratio[i] > BIAS_QUIET_BEFORE and signed[i] == np.sign(moved):
                self.bias[i] -= event.estimate
                oil[i] += moved
                self.events.remove(event)
                ratio[i] = 0.0
                self._last_jump[i] = 1.0  # no bias is taken from the ramp's next samples
        for i in np.flatnonzero(ratio > 1.0):
            if GAUGES[i] in self.out or before[i] > BIAS_QUIET_BEFORE:
                continue
            bias = self._pressure_offset(i, m.theta, oil[i], stepped[i])
            self.bias[i] += bias
            self._new_bias[i] = None, float(oil[i] - stepped[i])
            oil[i] = stepped[i]
            self._drift_rows[i].clear()  # what the estimate of the offset left is a level
            self._event("gauge_bias", GAUGES[i], m.t, "bias estimated and removed", bias)
            self._new_bias[i] = self.events[-1], self._new_bias[i][1]
        self._last_oil = oil.copy()
        # the drift observer: z follows the commanded flows and is pulled to the gauges at
        # L = 2 / WINDOW; L (y − z) is the flow the commands do not explain, averaged over
        # the window
        gain = 2.0 / WINDOW
        innovation = oil - predicted
        self._drift = predicted + gain * dt * innovation
        self._residuals.append(gain * innovation)
        self._history.append((m.t, oil.copy(), self._commanded.copy()))
        self._resolve_suspects(m.t, oil)
        if len(self._residuals) == self._residuals.maxlen:
            allowance = FLOW_RESIDUAL * self.flow_max
            self._flow_residuals(m.t, np.mean(self._residuals, axis=0), flows, allowance, oil)
        self._slow_drift(m.t, oil, flows)
        return oil

    def _pressure_jump(self, jump: np.ndarray, m: Measurement) -> np.ndarray:
        """Per gauge, the one-sample jump `jump` of its implied oil [m³] as the pressure
        step it amounts to, P² / C |Δv|, over the bias threshold (> 1: a bias)."""
        p = self.params
        P = np.abs(np.asarray(m.pressures, dtype=float))
        step = P**2 / p.gas_constant
        unexplained = BIAS_MARGIN * step * 2 * self.flow_max * self.sample_time
        threshold = np.maximum(BIAS_JUMP * p.precharge_pressure, unexplained)
        return np.nan_to_num(step * np.abs(jump) / threshold)

    def _pressure_offset(self, i: int, theta: float, oil_read: float, oil_true: float) -> float:
        """The pressure offset [Pa] that makes gauge i imply `oil_read` instead of `oil_true`
        at angle `theta`."""
        C = self.params.gas_constant
        return C / self._volume(i, theta, oil_read) - C / self._volume(i, theta, oil_true)

    def _declare_found_bias(self, i: int, t: float, oil: np.ndarray, at: float, size: float):
        """Gauge i's implied oil stepped by `size` [m³] at `at` (`_bias_step`): the offset
        that makes it so is removed from its readings, from this sample's `oil` and from the
        history since the step, and the line's evidence starts afresh."""
        bias = self._pressure_offset(i, self._last_theta, float(oil[i]), float(oil[i] - size))
        self.bias[i] += bias
        oil[i] -= size
        self._last_oil[i] -= size
        for row in self._history:
            if row[0] >= at - 1e-12:
                row[1][i] -= size
        self._restart_evidence(i, oil)
        self._event("gauge_bias", GAUGES[i], t, "bias estimated and removed", bias)

    def _restart_evidence(self, i: int, oil: np.ndarray) -> None:
        """Line i's evidence from now on only: its CUSUM at zero, its drift observer on the
        reading and its residual history cleared (the stuck-valve hypothesis is tested on
        what the line does once the fixed flow is in the model)."""
        self._cusum[i] = 0.0
        self._drift[i] = oil[i]
        self._drift_rows[i].clear()
        for r in self._residuals:
            r[i] = 0.0

    def _apparent_flow(self, i: int, t: float, oil: np.ndarray, flows: np.ndarray) -> float:
        """The flow [m³/s] line i's gauge shows at detection: the oil moved since the change
        point over the time since (`ONSET_SAMPLES`), or else the commanded flow plus the
        latest residuals (the window's mean lags a leak that grows)."""
        t0, oil0 = self._onset[0][i], self._onset[1][i]
        if t - t0 >= ONSET_SAMPLES * self.sample_time * (1 - 1e-9):
            return float((oil[i] - oil0) / (t - t0))
        recent = np.mean(list(self._residuals)[-RECENT:], axis=0)[i]
        return float(flows[i] + recent)

    def _flow_residuals(self, t: float, residual, flows, allowance: float, oil) -> None:
        """A line whose gauges show oil moving at a rate the commands do not explain (by more
        than `allowance` [m³/s], summed to `CUSUM_VOLUME`): a stuck valve, or a leak."""
        excess = (np.abs(residual) - allowance) * self.sample_time
        self._cusum = np.maximum(0.0, self._cusum + excess)
        if self._onset is None:
            self._onset = (np.full(4, t), oil.copy())
        at_zero = self._cusum == 0.0
        self._onset[0][at_zero], self._onset[1][at_zero] = t, oil[at_zero]
        for i in np.flatnonzero(self._cusum > CUSUM_VOLUME * self.params.hpa_volume):
            if GAUGES[i] in self.out or self.hold:
                continue
            apparent = self._apparent_flow(i, t, oil, flows)
            if self.drain[i] > 0:
                continue  # an accommodated leak: its drain is tracked (`_track_leaks`)
            step = self._bias_step(i)
            if step is not None:  # a bias the one-sample test missed (within its noise)
                self._declare_found_bias(i, t, oil, *step)
                continue
            if i in self.stuck:
                if i in self._suspects or t - self._stuck_at[i] < 2 * WINDOW:
                    continue
                self._recheck_stuck(i, t, oil, float(flows[i]))
            else:
                self._stuck_or_leak(i, t, oil, apparent, float(flows[i]))

    def _recheck_stuck(self, i: int, t: float, oil: np.ndarray, commanded: float) -> None:
        """Valve i's flow is fixed in the model, and still its gauge shows oil the flows do
        not explain: the gas leaks, or the stuck flow was misjudged (noisy gauges, a short
        history). The history since the new change point tells (`_hypotheses`: a leak; a
        line that runs straight, or rises, is the valve at another flow, fixed anew); a tie
        is a suspect (`_suspect`)."""
        onset = float(self._onset[0][i])
        flow, drain, verdict = self._hypotheses(i, onset)
        if verdict == "leak":
            self._declare_leak(i, t, oil, drain=drain)
        elif verdict == "stuck" or drain <= 0.0:
            self._fix_valve(i, t, oil, flow)
        else:  # the stuck flow failed once: at the end the better fit decides
            self._suspect(i, t, onset, commanded, drain, margin=0.0, before=self.stuck[i])

    def _stuck_or_leak(
        self, i: int, t: float, oil: np.ndarray, apparent: float, commanded: float
    ) -> None:
        """Line i's CUSUM found oil the commands do not explain, at the `apparent` flow a
        valve could deliver: a leak or a stuck valve if the history since the change point
        says so (a rising line is no leak), else a suspect (`SUSPECT_TIME`), declared once
        `_resolve_suspects` tells. Meanwhile its valve is commanded a step away (`_probe`):
        the step the test needs."""
        onset = float(self._onset[0][i])
        _, drain, verdict = self._hypotheses(i, onset)
        if verdict == "leak" or (verdict is None and apparent < -LEAK_FLOW * self.flow_max):
            self._declare_leak(i, t, oil, drain=drain)
        elif verdict == "stuck" or drain <= 0.0:
            self._declare_stuck(i, t, oil, apparent)
        else:  # its evidence kept: `_resolve_suspects` fits it on
            self._suspect(i, t, onset, commanded, drain)

    def _suspect(
        self,
        i: int,
        t: float,
        onset: float,
        commanded: float,
        drain: float,
        margin: float = SUSPECT_LEAK_MARGIN,
        before: float | None = None,
    ) -> None:
        """Line i a suspect from `t`, its change point `onset`: its valve commanded at the
        probe (`_probe`), the plan's flow of it fixed at what the line would get if it leaks,
        the probe less the drain (`command_offset`; if the valve is stuck, nothing the plan
        does with it matters). Still a tie after `SUSPECT_TIME`, a leak if its line fits
        better by `margin` squared noise levels. `before`: the flow it had been declared
        stuck at (a re-test), kept if its gauge turns out biased."""
        self.stuck[i] = self._probe(commanded, drain) - drain
        self._stuck_at[i] = t
        self._suspects[i] = (onset, t, drain, margin, before)

    @property
    def command_offset(self) -> np.ndarray:
        """Per valve, the flow [m³/s] commanded on top of the plan's: the drain of a leak
        accommodated or suspected. The plan's flows are what the lines get; the valve
        delivers the drain more."""
        offset = self.drain.copy()
        for i, (_, _, drain, *_) in self._suspects.items():
            offset[i] += drain
        return offset

    def _probe(self, commanded: float, drain: float) -> float:
        """The flow [m³/s] a suspect valve is commanded at: a step from its last command by
        the drain a leak would make, at least `FLOW_RESIDUAL` q_max (a step the line's
        history can see), up (refilling: the right command if the line leaks; if the valve
        is stuck, no command matters), or down where q_max leaves no room for it, or as far
        as the valve goes."""
        q_max = self.flow_max
        step = max(drain, FLOW_RESIDUAL * q_max)
        if commanded + step <= q_max:
            return float(commanded + step)
        if commanded - step >= -q_max:
            return float(commanded - step)
        return float(q_max if q_max - commanded >= commanded + q_max else -q_max)

    def _resolve_suspects(self, t: float, oil: np.ndarray) -> None:
        """Every sample, each suspect stuck valve told from a leak by its line's history
        since the change point (`_hypotheses`); at `SUSPECT_TIME`, a leak only by the
        suspect's margin (`_suspect`)."""
        for i, (onset, fixed, _, leak_margin, before) in list(self._suspects.items()):
            if GAUGES[i] in self.out:
                continue
            step = self._bias_step(i)
            if step is not None:  # a step the gauge's bias makes, not a valve, not a leak
                del self._suspects[i]
                if before is None:
                    self.stuck.pop(i)
                else:  # the valve stays as it had been declared
                    self.stuck[i] = before
                self._declare_found_bias(i, t, oil, *step)
                continue
            late = t - fixed >= SUSPECT_TIME * (1 - 1e-9)
            margin = leak_margin if late else DECISIVE
            flow, drain, verdict = self._hypotheses(i, onset, margin)
            if verdict is None and not late:
                continue
            del self._suspects[i]
            if verdict == "leak":
                self._declare_leak(i, t, oil, since=onset, drain=drain)
            else:
                self._declare_stuck(i, t, oil, flow, fixed_at=fixed)

    def _fix_valve(self, i: int, t: float, oil: np.ndarray, flow: float) -> None:
        """Valve i taken as delivering `flow` in the model (the NMPC re-plans with the three
        left), the line's evidence started afresh."""
        self.stuck[i] = flow
        self._stuck_at[i] = t
        self._restart_evidence(i, oil)

    def _declare_stuck(
        self, i: int, t: float, oil: np.ndarray, flow: float, fixed_at: float | None = None
    ) -> None:
        """Valve i is stuck at `flow`: fixed in the model, and said so (a suspect since
        `fixed_at`, if given)."""
        self._fix_valve(i, t, oil, flow)
        since = "" if fixed_at is None else f" (a suspect since {fixed_at:.3f} s)"
        done = "fixed at its measured flow in the model" if self.replans else "stuck, reported"
        then = "re-planned" if self.replans else "not re-planned (no model)"
        action = f"valve {VALVES[i]} {done}{since}; {then}"
        self._event("valve_stuck", VALVES[i], t, action, flow)

    def _drift_noise(self, i: int) -> float:
        """The measured noise σ [m³] of line i's s = y − ∫q_cmd (at least the floor)."""
        total, weight = self._noise[i]
        floor = DRIFT_NOISE_FLOOR * self.params.hpa_volume
        return max(float(np.sqrt(total / weight)) if weight > 0 else 0.0, floor)

    def drift_allowance(self, i: int) -> float:
        """The slope [m³/s] of s the model's own drift may make on line i (`DRIFT_RATIO` ×
        its measured RMS, at least `DRIFT_MIN` q_max)."""
        peak = self._model_drift[i]
        if np.isnan(peak):
            return FLOW_RESIDUAL * self.flow_max
        return max(DRIFT_RATIO * float(peak), DRIFT_MIN * self.flow_max)

    def _slow_drift(self, t: float, oil: np.ndarray, flows: np.ndarray) -> None:
        """The slow drift test of every line (`DRIFT_SAMPLES`): a ramp of s = y − ∫q_cmd
        from an onset within the window, beyond the allowance by `DRIFT_Z` standard errors
        and fitting better than a step, is a leak (falling) or a stuck valve."""
        dt = self.sample_time
        s = oil - self._commanded
        forget = np.exp(-dt / DRIFT_NOISE_MEMORY)
        keep = np.exp(-dt / DRIFT_MEMORY)
        ref_n = max(3, round(DRIFT_REF / dt))
        slopes, noise2 = np.full(4, np.nan), np.zeros(4)
        for i in range(4):
            rows = self._drift_rows[i]
            if GAUGES[i] in self.out:
                rows.clear()
                continue
            if len(rows) >= 2:  # second differences: a ramp (a leak) is no noise
                bend = s[i] - 2 * rows[-1][1] + rows[-2][1]
                sigma = self._drift_noise(i)
                if self._noise[i, 1] > 10:  # nor is a jump (a bias, a glitch)
                    bend = np.clip(bend, -10 * sigma, 10 * sigma)
                self._noise[i] = forget * self._noise[i] + [bend**2 / 6.0, 1.0]
            rows.append((t, s[i]))
            if len(rows) >= ref_n:
                tt = np.array([r[0] for r in list(rows)[-ref_n:]])
                ss = np.array([r[1] for r in list(rows)[-ref_n:]])
                tc = tt - tt.mean()
                sxx = float(tc @ tc)
                slope = float(tc @ (ss - ss.mean())) / sxx
                slopes[i] = slope
                noise2[i] = self._drift_noise(i) ** 2 / sxx
        # the model's drift, measured late: a leak found within `DRIFT_DELAY` never raised it
        if len(self._ref_slopes) == self._ref_slopes.maxlen:
            late, late_noise = self._ref_slopes[0]
            for i in np.flatnonzero(np.isfinite(late)):
                drift = max(abs(late[i]) - DRIFT_NOISE_Z * np.sqrt(late_noise[i]), 0.0)
                peak = self._model_drift[i]
                self._model_drift[i] = drift if np.isnan(peak) else max(drift, keep * peak)
        self._ref_slopes.append((slopes, noise2))
        if self.hold:
            return
        for i in range(4):
            if self.drain[i] > 0 or i in self.stuck or GAUGES[i] in self.out:
                continue
            found = self._ramp(i)
            if found is not None:
                self._declare_drift(i, t, oil, *found)
                if self.hold:
                    return

    def _change_fits(self, i: int) -> tuple | None:
        """Line i's s = y − ∫q_cmd over its drift rows, fitted by the best ramp from a change
        point (a hinge (t − t_c)+) and by the best step (1[t ≥ t_c]), least squares over every
        change point: ((rss, slope, Σ(x − x̄)², t_c) of the ramp, the same of the step (its
        size for the slope)), or None over fewer than `FIT_SAMPLES` + 1 rows."""
        rows = self._drift_rows[i]
        n = len(rows)
        if n < FIT_SAMPLES + 1:
            return None
        t = np.array([r[0] for r in rows])
        s = np.array([r[1] for r in rows])
        sc = s - s.mean()
        rss0 = float(sc @ sc)
        dt = self.sample_time
        uniform = abs(t[-1] - t[0] - (n - 1) * dt) <= 1e-9 * max(1.0, abs(t[-1]))
        bases = _change_bases(n, dt) if uniform else _change_bases_at(t)
        best = []
        for (bc, sxx), starts in zip(bases, (t, t[1:]), strict=True):
            sxy = bc @ sc
            gain = sxy**2 / sxx
            k = int(np.argmax(gain))
            best.append((rss0 - gain[k], sxy[k] / sxx[k], sxx[k], float(starts[k])))
        return tuple(best)

    def _ramp(self, i: int) -> tuple[float, float] | None:
        """(onset [s], slope [m³/s]) of line i's ramp if the slow drift test finds one."""
        fits = self._change_fits(i)
        if fits is None:
            return None
        (rss_ramp, slope, sxx, onset), (rss_step, *_) = fits
        se = self._drift_noise(i) / np.sqrt(sxx)
        if (abs(slope) - self.drift_allowance(i)) / se < DRIFT_Z or rss_ramp >= rss_step:
            return None
        return onset, float(slope)

    def _bias_step(self, i: int) -> tuple[float, float] | None:
        """(time [s], size [m³]) of a step in line i's s that a bias explains better than a
        ramp does (by `DECISIVE` squared noise levels), `DRIFT_Z` standard errors from nil and
        over at least `FIT_SAMPLES` − 1 samples after it; else None."""
        fits = self._change_fits(i)
        if fits is None:
            return None
        (rss_ramp, *_), (rss_step, size, sxx, at) = fits
        sigma = self._drift_noise(i)
        after = sum(r[0] >= at for r in self._drift_rows[i])
        if after < FIT_SAMPLES - 1 or abs(size) * np.sqrt(sxx) < DRIFT_Z * sigma:
            return None
        if rss_ramp - rss_step <= DECISIVE * sigma**2:
            return None
        return at, float(size)

    def _declare_drift(self, i: int, t: float, oil: np.ndarray, onset: float, slope: float):
        """Line i's s ramps from `onset` at `slope`: a leak if it falls and the history since
        the onset says leak or cannot tell (`_leak_fit`); a stuck valve if it rises (no leak
        raises the implied oil) or the history says stuck valve."""
        # the samples after the onset (a hinge one sample early leaves the onset's own sample
        # off a stuck valve's line)
        after = onset + 0.5 * self.sample_time
        since_onset = sum(h[0] >= after for h in self._history)
        if since_onset < FIT_SAMPLES:
            return  # too little history since the onset to tell a stuck valve from a leak
        stuck_flow, _, verdict = self._hypotheses(i, after)
        if verdict is None:
            # a tie (steady commands): a drift within the CUSUM's allowance, falling, is taken
            # for a leak once `DRIFT_CLASSIFY` samples follow its onset (a probe of a drain
            # this small, ≥ 0.25 q_max for `SUSPECT_TIME`, does not tell them apart through
            # 5 kPa gauge noise: it took 0.1 /s leaks for stuck valves); beyond it the CUSUM
            # decides
            small = abs(slope) <= DRIFT_TIE_FLOW * self.flow_max
            if not small or slope > 0 or since_onset < DRIFT_CLASSIFY:
                return
            verdict = "leak"
        if verdict == "leak":
            self._declare_leak(i, t, oil, since=onset, drain=-slope)
            return
        self._declare_stuck(i, t, oil, stuck_flow)

    def _hypotheses(
        self, i: int, since: float, decisive: float = DECISIVE
    ) -> tuple[float, float, str | None]:
        """(stuck flow [m³/s], drain [m³/s], verdict) of line i from its history since
        `since` (at least `FIT_SAMPLES` samples, the latest if fewer follow it). Both
        hypotheses are straight lines fitted by least squares: stuck, the implied oil
        y = a + q t (q the valve's flow); leak, y − ∫q_cmd = a − d t (d the drain: a leak
        only lowers the pressure, so the implied oil falls). The verdict is the hypothesis
        whose line leaves less residual by `decisive` squared noise levels (the larger of the
        measured noise of s and the better fit's own residual per degree of freedom), a leak
        only with a positive drain; None when the data cannot tell (steady commands, or noise
        larger than what the commands did)."""
        rows = [h for h in self._history if h[0] >= since - 1e-12]
        if len(rows) < FIT_SAMPLES:
            rows = list(self._history)[-FIT_SAMPLES:]
        if len(rows) < FIT_SAMPLES:
            return 0.0, 0.0, None
        t = np.array([h[0] for h in rows])
        y = np.array([h[1][i] for h in rows])
        u = np.array([h[2][i] for h in rows])
        basis = np.column_stack([np.ones_like(t), t - t[0]])
        stuck = np.linalg.lstsq(basis, y, rcond=None)[0]
        leak = np.linalg.lstsq(basis, y - u, rcond=None)[0]
        rss_stuck = float(np.sum((basis @ stuck - y) ** 2))
        rss_leak = float(np.sum((basis @ leak - (y - u)) ** 2))
        drain = -float(leak[1])
        level = max(self._drift_noise(i) ** 2, min(rss_stuck, rss_leak) / (len(t) - 2))
        verdict = None
        if rss_stuck - rss_leak > decisive * level and drain > 0.0:
            verdict = "leak"
        elif rss_leak - rss_stuck > decisive * level:
            verdict = "stuck"
        return float(stuck[1]), drain, verdict

    def _leak_fit(self, i: int, since: float | None = None) -> tuple[float, bool]:
        """(drain [m³/s], decisive) of line i from its history since `since` (default: the
        CUSUM's change point): `_hypotheses`, decisive if its verdict is a leak."""
        t0 = self._onset[0][i] if since is None else since
        _, drain, verdict = self._hypotheses(i, t0)
        return drain, verdict == "leak"

    def _declare_leak(
        self,
        i: int,
        t: float,
        oil: np.ndarray,
        since: float | None = None,
        drain: float | None = None,
    ) -> None:
        """Line i's accumulator leaks. Its rate λ (C' = −λ C) from the drain of the implied oil
        the history shows, λ = drain / V_gas (a leak drains the implied oil at λ times the
        gas volume). A drain the valve can refill within `LEAK_HOLD_FLOW` q_max is
        accommodated: the drift observer and the NMPC's oil estimate take it as a known
        outflow, the valve (if it had been taken for stuck) is free again, and the NMPC keeps
        the leaking gas's true volume on its bound (`gas_left`). Beyond it: a safe hold."""
        if drain is None:
            drain, _ = self._leak_fit(i, since)
        drain = max(drain, 0.0)
        rate = drain / self._volume(i, self._last_theta, float(oil[i]))
        self._suspects.pop(i, None)
        onset = float(self._onset[0][i] if since is None else since)
        # its drain known, held or not: the bias test and the oil estimate expect its ramp
        self.drain[i] = drain
        self._leak_onset[i] = onset
        if drain > LEAK_HOLD_FLOW * self.flow_max:
            self.hold = f"accumulator {ACCUMULATORS[i]} leaking"
            self._event("gas_leak", ACCUMULATORS[i], t, "safe hold: valves closed", rate)
            return
        self.stuck.pop(i, None)
        self.gas_left[i] = np.exp(-rate * (t - onset))  # lost since the change point
        self._restart_evidence(i, oil)
        kept = "its gas volume bound kept; re-planned" if self.replans else "no bound to keep"
        action = (
            f"leak of accumulator {ACCUMULATORS[i]} accommodated: its drain refilled by "
            f"valve {VALVES[i]}, {kept}"
        )
        self._event("gas_leak", ACCUMULATORS[i], t, action, rate)

    def _track_leaks(self, t: float, oil: np.ndarray, leaking: np.ndarray) -> None:
        """Every sample, for each accommodated leak: its drain re-fitted over the history
        (the rate holds, the gas volume it drains changes), the gas left C/C0 decayed at
        λ = drain / V_gas over the sample; a drain grown beyond `LEAK_HOLD_FLOW` q_max is a
        safe hold after all."""
        dt = self.sample_time
        for i in np.flatnonzero(leaking):
            drain, _ = self._leak_fit(i, since=self._leak_onset[i])
            if drain > 0:
                self.drain[i] = drain
            volume = self._volume(i, self._last_theta, float(oil[i]))
            self.gas_left[i] *= np.exp(-self.drain[i] / volume * dt)
            if self.hold is not None:
                continue
            if self.drain[i] > LEAK_HOLD_FLOW * self.flow_max:
                reason = "the drain outgrew what the valve refills"
            elif self.gas_left[i] <= self.volume_range:
                reason = "too little gas left to keep its volume above v_min"
            else:
                continue
            self.hold = f"accumulator {ACCUMULATORS[i]} leaking: {reason}"
            action = f"safe hold: valves closed ({reason})"
            self._event("gas_leak", ACCUMULATORS[i], t, action, self.drain[i] / volume)

    def _event(self, kind: str, target: str, t: float, action: str, estimate=None) -> None:
        value = None if estimate is None else float(estimate)
        self.events.append(FaultEvent(kind, target, float(t), action, value))
