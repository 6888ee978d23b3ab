"""Felt stiffness: what an external moment meets, measured from a closed-loop log
(docs/physics.md#felt-stiffness).

Sign convention. τ_ext is the moment the world applies to the link, positive along θ, so a
restoring joint deflects *along* the moment: K_app = dτ_ext/dθ > 0 (the paper-style expression
−dτ/dθ refers to the joint's own moment τ = −τ_ext at rest). With it the passive joint (oil
held) about its equilibrium has the dynamic stiffness
    K_passive(jω) = τ_ext(jω)/θ(jω) = K_s + jωB − ω² J_eff,
with B = 2 k_v r², J_eff = J_link + 2 m r² and K_s = K_joint − m_l g l_c sin θ_eq (gravity's
share; K_joint without a link mass).

• Quasi-static (`quasi_static_stiffness`): the deflection δ = θ − θ_ref regressed on the slowly
  varying part of the moment (samples within `settle` seconds after a jump of the moment are
  left out); K_apparent = 1/slope. Regressed on τ_ext/K_d instead, 1/slope is K_apparent/K_d
  directly, also when K_d varies. The regression is of δ on τ (the moment is known exactly,
  the angle carries the encoder's quantisation), so a position servo gives a slope ≈ 0 and a
  K_apparent of 10⁴–10⁶ N m/rad (∞ when the slope is not positive).
• Dynamic (`StiffnessProbe`, `dynamic_stiffness`): a small multisine moment on top of the
  scenario, f_k log-spaced multiples of f_min with Schroeder phases; over the last `periods`
  base periods, K_app(j2πf_k) = T(f_k)/Θ(f_k), single-bin Fourier coefficients of the probe's
  moment and of the deflection on the log's samples. The plant applies the moment continuously
  (linear over each substep, `sim.closed_loop`), so the sampled moment is the applied one.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

#: Seconds after a jump of the external moment left out of the quasi-static fit (the joint's
#: transient after a moment step: the paper's controller rings for about a second).
QUASI_STATIC_SETTLE = 1.0
#: A sample-to-sample change of the moment larger than this fraction of its range is a jump.
JUMP_FRACTION = 0.01


class StiffnessProbe(BaseModel):
    """A small multisine moment added to the scenario's τ_ext to measure K_app(jω)."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)
    amplitude: float = Field(gt=0, description="N m, of each sine component")
    frequency_min: float = Field(
        0.1, gt=0, description="Hz; the base frequency (every f_k is a multiple of it)"
    )
    frequency_max: float = Field(30.0, gt=0, description="Hz")
    count: int = Field(16, ge=1, le=200, description="number of log-spaced components")
    start_time: float = Field(0.0, ge=0, description="s; the probe is on from here")
    settle: float = Field(1.0, ge=0, description="s after start_time before the analysis")
    periods: int = Field(1, ge=1, le=100, description="base periods 1/f_min analysed")

    @model_validator(mode="after")
    def _ordered(self):
        if self.frequency_max < self.frequency_min:
            raise ValueError("frequency_max must be ≥ frequency_min")
        return self

    @property
    def frequencies(self) -> np.ndarray:
        """f_k [Hz]: `count` log-spaced frequencies rounded to multiples of f_min, unique."""
        f = np.geomspace(self.frequency_min, self.frequency_max, self.count)
        return np.unique(np.maximum(np.round(f / self.frequency_min), 1)) * self.frequency_min

    @property
    def window(self) -> float:
        """Length [s] of the analysis window: `periods` base periods."""
        return self.periods / self.frequency_min

    def analysis_start(self, duration: float) -> float:
        """Start of the analysis window: the last `window` seconds of the run."""
        return duration - self.window

    def check(self, duration: float, sample_time: float) -> list[str]:
        """What prevents this probe from being analysed in a run of `duration` s sampled at
        `sample_time` s (empty when nothing does)."""
        errors = []
        if self.analysis_start(duration) < self.start_time + self.settle - 1e-9:
            need = self.start_time + self.settle + self.window
            errors.append(
                f"needs a duration ≥ start_time + settle + periods/frequency_min = {need:g} s"
            )
        if self.frequency_max >= 0.5 / sample_time:
            errors.append(
                f"frequency_max {self.frequency_max:g} Hz is not below the Nyquist frequency "
                f"{0.5 / sample_time:g} Hz of a {sample_time:g} s sample time"
            )
        return errors

    def __call__(self, t) -> np.ndarray:
        """The probe moment [N m] at times `t` (zero before `start_time`)."""
        t = np.asarray(t, dtype=float)
        f = self.frequencies
        k = np.arange(1, len(f) + 1)
        phase = -np.pi * k * (k - 1) / len(f)  # Schroeder: a low crest factor
        tau = np.sin(2 * np.pi * f[:, None] * (t[None, :] - self.start_time) + phase[:, None])
        tau = self.amplitude * tau.sum(axis=0).reshape(t.shape)
        return np.where(t >= self.start_time, tau, 0.0)


def moment_jumps(tau: np.ndarray, fraction: float = JUMP_FRACTION) -> np.ndarray:
    """Rows where a signal (the moment, or a reference) jumps: a sample-to-sample change
    above `fraction` of its range (and above 1e-9 of its unit). With `fraction` 0, every
    change of a piecewise-constant signal."""
    span = float(np.ptp(tau)) if np.size(tau) else 0.0
    return np.flatnonzero(np.abs(np.diff(tau)) > max(fraction * span, 1e-9)) + 1


def _slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y on x with an intercept."""
    xc = x - x.mean()
    return float(np.dot(xc, y - y.mean()) / np.dot(xc, xc))


def quasi_static_stiffness(
    t: np.ndarray,
    theta: np.ndarray,
    theta_ref: np.ndarray,
    tau_ext: np.ndarray,
    stiffness_ref: np.ndarray,
    k_joint: np.ndarray,
    settle: float = QUASI_STATIC_SETTLE,
    steps: tuple[np.ndarray, ...] = (),
) -> dict[str, float | None]:
    """K_apparent [N m/rad], K_apparent/K_d, and the passive K_joint and K_d averaged over the
    fit's samples (module docstring); None where the moment does not vary on those samples.
    The `settle` seconds after a jump of the moment are left out, and after a jump of any of
    `steps` (the requested references: a step of θ_ref or K_ref, which the joint follows with
    a transient of its own)."""
    keep = np.ones(t.size, dtype=bool)
    for signal in (tau_ext, *(np.asarray(s, dtype=float) for s in steps)):
        for i in moment_jumps(signal):
            keep &= ~((t >= t[i]) & (t < t[i] + settle))
    none = dict.fromkeys(("K_apparent", "K_apparent_ratio", "K_joint_mean", "K_d_mean"), None) | {
        "K_apparent_samples": int(keep.sum())
    }
    span = float(np.ptp(tau_ext[keep])) if keep.any() else 0.0
    if keep.sum() < 10 or span <= 1e-9 * max(1.0, float(np.abs(tau_ext).max())):
        return none
    delta = (theta - theta_ref)[keep]
    compliance = _slope(tau_ext[keep], delta)
    relative = _slope(tau_ext[keep] / stiffness_ref[keep], delta)
    return {
        "K_apparent": 1.0 / compliance if compliance > 0 else float("inf"),
        "K_apparent_ratio": 1.0 / relative if relative > 0 else float("inf"),
        "K_joint_mean": float(np.mean(k_joint[keep])),
        "K_d_mean": float(np.mean(stiffness_ref[keep])),
        "K_apparent_samples": int(keep.sum()),
    }


def _coefficient(t: np.ndarray, x: np.ndarray, omega: float) -> complex:
    return complex(np.sum(x * np.exp(-1j * omega * t)))


def dynamic_stiffness(
    probe: StiffnessProbe,
    t: np.ndarray,
    deflection: np.ndarray,
    moment: np.ndarray,
    duration: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(f_k [Hz], K_app(j2πf_k) [N m/rad], complex) from a log sampled uniformly at `t`: the
    deflection θ − θ_ref and the probe's moment at the same samples, over the analysis window
    (a whole number of periods of every f_k, so each coefficient is exact for a sinusoid)."""
    sel = (t >= probe.analysis_start(duration) - 1e-9) & (t < duration - 1e-9)
    ts, xs, ms = t[sel], deflection[sel], moment[sel]
    freqs = probe.frequencies
    K = np.array(
        [_coefficient(ts, ms, 2 * np.pi * f) / _coefficient(ts, xs, 2 * np.pi * f) for f in freqs]
    )
    return freqs, K


def passive_dynamic_stiffness(freqs, static_stiffness: float, damping: float, inertia: float):
    """K_s + jωB − ω²J_eff (module docstring) at `freqs` [Hz]."""
    w = 2 * np.pi * np.asarray(freqs, dtype=float)
    return static_stiffness + 1j * w * damping - w**2 * inertia


def dynamic_stiffness_rows(sim, cases) -> list[dict]:
    """One row per (controller, probe frequency): |K_app|, phase, the passive joint's closed
    form at the commanded stiffness, and |K_app − K_passive|/K_d (docs/physics.md#felt-stiffness). A
    run that stopped before the analysis window ended (a cable would have pushed) has no rows."""
    probe = sim.spec.scenario.stiffness_probe
    duration = sim.spec.scenario.duration
    p = sim.plant.params
    rows = []
    for case in cases:
        tab = case.result.table
        t = tab["t"]
        if t[-1] < duration - 1.5 * case.result.sample_time:  # the run stopped early
            continue
        freqs, K = dynamic_stiffness(probe, t, tab["theta"] - tab["theta_ref"], probe(t), duration)
        sel = t >= probe.analysis_start(duration) - 1e-9
        k_d = float(np.mean(tab["K_joint_ref"][sel]))
        theta_d = float(np.mean(tab["theta_ref"][sel]))
        K_ref = passive_reference(p, k_d, theta_d, freqs)
        for f, k, kr in zip(freqs, K, K_ref, strict=True):
            rows.append(
                {
                    "controller": case.name,
                    "frequency": float(f),
                    "K_magnitude": float(abs(k)),
                    "K_phase_deg": float(np.degrees(np.angle(k))),
                    "K_passive_magnitude": float(abs(kr)),
                    "K_passive_phase_deg": float(np.degrees(np.angle(kr))),
                    "K_d": k_d,
                    "theta_d": theta_d,
                    "error_rel_K_d": float(abs(k - kr) / k_d),
                }
            )
    return rows


def passive_reference(params, k_joint: float, theta: float, freqs) -> np.ndarray:
    """The passive joint at stiffness `k_joint` resting at `theta`, at `freqs` [Hz]:
    K_s + jωB − ω²J_eff with K_s = K_joint − m_l g l_c sin θ (gravity's share)."""
    k_s = k_joint - params.link_weight_moment * np.sin(theta)
    return passive_dynamic_stiffness(freqs, k_s, params.joint_damping, params.effective_inertia)
