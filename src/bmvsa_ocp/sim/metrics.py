"""Figures of merit of a closed-loop log (the reproduction report's numbers)."""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.verify import gas_volume_margin, stroke_margin

#: Torque compensation counts as settled once |τ + τ_ext| stays within this fraction of the
#: disturbance step until the next step.
SETTLING_BAND = 0.1


def disturbance_steps(t: np.ndarray, tau_ext: np.ndarray) -> list[int]:
    """Row indices where the external moment jumps."""
    jumps = np.flatnonzero(np.abs(np.diff(tau_ext)) > 1e-9) + 1
    return [int(i) for i in jumps]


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
    """Figures of merit of one closed-loop log: tracking errors (loaded and unloaded), settling,
    margins, oil moved, controller timing."""
    t, tau_ext = table["t"], table["tau_ext"]
    err = table["theta"] - table["theta_ref"]
    k_err = table["K_joint"] - table["K_joint_ref"]
    loaded = np.abs(tau_ext) > 1e-12
    p = sim.plant.params
    lim = sim.limits.resolved(p)
    spring = next(iter(sim.spec.controllers)).gains.spring_gain
    q = np.vstack([table[c] for c in ("q11", "q12", "q21", "q22")])
    h = np.append(np.diff(t), 0.0)
    settle = settling_times(t, table["tau"], tau_ext)
    offset = (
        float(np.mean(err[loaded]) - np.mean(err[~loaded]))
        if loaded.any() and (~loaded).any()
        else None
    )
    tau_levels = np.unique(np.round(tau_ext[loaded], 9)) if loaded.any() else np.array([0.0])
    return {
        "theta_rms_error": float(np.sqrt(np.mean(err**2))),
        "theta_max_error": float(np.max(np.abs(err))),
        "theta_rms_error_loaded": float(np.sqrt(np.mean(err[loaded] ** 2)))
        if loaded.any()
        else None,
        "theta_rms_error_unloaded": float(np.sqrt(np.mean(err[~loaded] ** 2)))
        if (~loaded).any()
        else None,
        "theta_offset_loaded_minus_unloaded": offset,
        "theta_offset_virtual_spring_prediction": float(
            tau_levels.max() / (2 * spring * p.pulley_radius**2)
        ),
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
    }
