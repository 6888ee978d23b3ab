"""Figures of merit of a closed-loop log (the reproduction report's numbers)."""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.signals import Square, Step, Table
from bmvsa_ocp.sim.stiffness import moment_jumps, quasi_static_stiffness
from bmvsa_ocp.verify import gas_volume_margin, stroke_margin

#: Torque compensation counts as settled once |τ + τ_ext| stays within this fraction of the
#: disturbance step until the next step.
SETTLING_BAND = 0.1


def disturbance_steps(t: np.ndarray, tau_ext: np.ndarray) -> list[int]:
    """Row indices where a piecewise-constant external moment jumps."""
    return [int(i) for i in moment_jumps(tau_ext, fraction=0.0)]


def step_like(signal, t) -> bool:
    """Whether the moment changes only in jumps, so that "settling after each step" means
    something: a square wave, a step, or a table whose every change of value happens within one
    sample of the log `t` (a smooth signal — ramp, sine, a table with slopes — changes at every
    sample, and each change would count as a step)."""
    if isinstance(signal, Square | Step):
        return True
    if not isinstance(signal, Table) or len(t) < 2:
        return False
    dt = float(np.max(np.diff(t)))
    changes = [
        t1 - t0
        for t0, t1, v0, v1 in zip(
            signal.times, signal.times[1:], signal.values, signal.values[1:], strict=False
        )
        if v1 != v0
    ]
    return bool(changes) and all(d <= dt * (1 + 1e-9) for d in changes)


def settling_times(t, tau, tau_ext, band: float = SETTLING_BAND) -> list[float | None]:
    """Per disturbance step: time until the joint torque compensates the moment for good
    (None if it does not within the window before the next step). A step in the last 10 % of
    the log has no window to settle in and is left out."""
    steps = [i for i in disturbance_steps(t, tau_ext) if t[i] < t[0] + 0.9 * (t[-1] - t[0])]
    out = []
    all_steps = disturbance_steps(t, tau_ext)
    for i in steps:
        later = [j for j in all_steps if j > i]
        end = later[0] if later else len(t)
        size = abs(tau_ext[i] - tau_ext[i - 1])
        resid = np.abs(tau[i:end] + tau_ext[i:end])
        outside = np.flatnonzero(resid > band * size)
        if outside.size == 0:
            out.append(0.0)
        elif outside[-1] == end - i - 1:
            out.append(None)
        else:
            out.append(float(t[i + outside[-1] + 1] - t[i]))
    return out


def closed_loop_metrics(table: dict, sim) -> dict:
    """Figures of merit of one closed-loop log: tracking errors (loaded and unloaded), settling
    (None unless the scenario's moment is step-like, see `step_like`), margins, oil moved,
    controller timing."""
    t, tau_ext = table["t"], table["tau_ext"]
    err = table["theta"] - table["theta_ref"]
    k_err = table["K_joint"] - table["K_joint_ref"]
    loaded = np.abs(tau_ext) > 1e-12
    p = sim.plant.params
    lim = sim.limits.resolved(p)
    q = np.vstack([table[c] for c in ("q11", "q12", "q21", "q22")])
    h = np.append(np.diff(t), 0.0)
    # the scenario's own moment (a stiffness probe, if any, left out): its steps, and the slow
    # moment the felt stiffness is fitted against
    signal = sim.spec.scenario.tau_ext
    moment = np.asarray(signal(t), dtype=float)
    settle = settling_times(t, table["tau"], moment) if step_like(signal, t) else None
    offset = (
        float(np.mean(err[loaded]) - np.mean(err[~loaded]))
        if loaded.any() and (~loaded).any()
        else None
    )
    metrics = {
        "theta_rms_error": float(np.sqrt(np.mean(err**2))),
        "theta_max_error": float(np.max(np.abs(err))),
        "theta_rms_error_loaded": float(np.sqrt(np.mean(err[loaded] ** 2)))
        if loaded.any()
        else None,
        "theta_rms_error_unloaded": float(np.sqrt(np.mean(err[~loaded] ** 2)))
        if (~loaded).any()
        else None,
        "theta_offset_loaded_minus_unloaded": offset,
        "stiffness_rms_error": float(np.sqrt(np.mean(k_err**2))),
        "stiffness_max_error": float(np.max(np.abs(k_err))),
        "stiffness_rms_rel_error": float(np.sqrt(np.mean((k_err / table["K_joint_ref"]) ** 2))),
        "stiffness_max_rel_error": float(np.max(np.abs(k_err / table["K_joint_ref"]))),
        "tension_min": float(min(table["T1"].min(), table["T2"].min())),
        "settling_times": settle,
        "gas_volume_margin_min": gas_volume_margin(table, lim) / p.hpa_volume,
        "stroke_margin_min": stroke_margin(table, lim),
        "oil_moved": float(np.sum(np.abs(q) * h)),
        "flow_peak": float(np.abs(q).max()),
        "controller_time_median": float(np.median(table["controller_time"])),
        "theta_eq_rms_error": float(
            np.sqrt(np.mean((table["theta_eq"] - table["theta_ref"]) ** 2))
        ),
    }
    metrics.update(felt_stiffness(table, moment))
    metrics["governor_clipped_time"] = governor_clipped_time(table)
    return metrics


def governor_clipped_time(table: dict) -> float | None:
    """Seconds during which a reference governor clipped θ_ref or K_ref (None: no governor in
    the log). Only the controller's samples carry the signal; each counts for the log rows up
    to the next one."""
    if "governor_stiffness_clip" not in table:
        return None
    t = np.asarray(table["t"], dtype=float)
    clip_k = np.asarray(table["governor_stiffness_clip"], dtype=float)
    clip_th = np.asarray(table["governor_theta_clip"], dtype=float)
    sampled = np.isfinite(clip_k)
    if not sampled.any():
        return 0.0
    scale = np.abs(np.asarray(table["K_joint_ref"], dtype=float)) + 1.0
    clipped = (np.abs(clip_k) > 1e-9 * scale) | (np.abs(clip_th) > 1e-9)
    held = _held(np.where(sampled, clipped, np.nan)) > 0  # each verdict until the next sample
    h = np.append(np.diff(t), 0.0)
    return float(np.sum(h[held]))


def _held(values: np.ndarray) -> np.ndarray:
    """A signal the controller writes at its samples (NaN between them) held until the next
    sample, 0 before the first."""
    sampled = np.isfinite(values)
    index = np.maximum.accumulate(np.where(sampled, np.arange(values.size), 0))
    return np.where(sampled[index], values[index], 0.0)


def governed_references(table: dict) -> tuple[np.ndarray, np.ndarray]:
    """θ_ref and K_ref as the controller was given them: the requested ones plus what its
    reference governor clipped (each sample's held to the next); the requested ones for a
    controller without a governor."""
    theta, stiffness = (np.asarray(table[c], dtype=float) for c in ("theta_ref", "K_joint_ref"))
    if "governor_stiffness_clip" not in table:
        return theta, stiffness
    return (
        theta + _held(np.asarray(table["governor_theta_clip"], dtype=float)),
        stiffness + _held(np.asarray(table["governor_stiffness_clip"], dtype=float)),
    )


def felt_stiffness(table: dict, scenario_moment: np.ndarray) -> dict:
    """The quasi-static felt stiffness of a log (`sim.stiffness.quasi_static_stiffness`), fitted
    against the scenario's own moment (a stiffness probe's fast part left out): the deflection
    from, and K_d as, the references the controller was given after its governor (a step of
    θ_ref governed into a ramp is no deflection by the moment), the second after each step of
    a requested reference left out (the joint's transient there is not quasi-static)."""
    theta_ref, stiffness_ref = governed_references(table)
    return quasi_static_stiffness(
        table["t"],
        table["theta"],
        theta_ref,
        np.asarray(scenario_moment, dtype=float),
        stiffness_ref,
        table["K_joint"],
        steps=(table["theta_ref"], table["K_joint_ref"]),
    )
