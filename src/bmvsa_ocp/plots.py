"""Figures of a reference table and of a batch summary (matplotlib Figure objects, no pyplot
state: importing this never changes the backend of a notebook or a GUI; small PNGs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import rcParams
from matplotlib.figure import Figure

from bmvsa_ocp.export import save_figure
from bmvsa_ocp.params import Limits

_LIMIT = {"color": "0.3", "linestyle": "--", "linewidth": 0.9}


def _steps(ax, t, values, **kw):
    ax.step(t, values, where="post", **kw)


def plot_case(table: dict, limits: Limits, path: Path, title: str = "") -> None:
    """Six panels: θ, K_joint (with references), pressures, gas volumes and flows against their
    limits, cable tensions."""
    t = table["t"]
    fig = Figure(figsize=(10, 8.5))
    axes = fig.subplots(3, 2, sharex=True)
    ax = axes[0, 0]
    ax.plot(t, table["theta"], label="θ")
    ax.plot(t, table["theta_ref"], "--", label="θ_ref")
    ax.set_ylabel("joint angle [rad]")
    ax.legend(loc="best", fontsize=8)
    ax = axes[0, 1]
    ax.plot(t, table["K_joint"], label="K_joint")
    ax.plot(t, table["K_joint_ref"], "--", label="K_joint_ref")
    ax.set_ylabel("joint stiffness [N m/rad]")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1, 0]
    for c in ("P11", "P12", "P21", "P22"):
        ax.plot(t, table[c] / 1e6, label=c)
    if limits.pressure_max is not None:
        ax.axhline(limits.pressure_max / 1e6, **_LIMIT, label="P_max")
    ax.set_ylabel("gas pressure [MPa]")
    ax.legend(loc="best", fontsize=8, ncol=2)
    ax = axes[1, 1]
    for c in ("v11", "v12", "v21", "v22"):
        ax.plot(t, table[c] * 1e6, label=c)
    for v in (limits.gas_volume_min, limits.gas_volume_max):
        ax.axhline(v * 1e6, **_LIMIT)
    ax.set_ylabel("gas volume [cm³]")
    ax.legend(loc="best", fontsize=8, ncol=2)
    ax = axes[2, 0]
    for c in ("q11", "q12", "q21", "q22"):
        _steps(ax, t, table[c] * 6e4, label=c)
    for q in (-limits.flow_max, limits.flow_max):
        ax.axhline(q * 6e4, **_LIMIT)
    ax.set_ylabel("valve flow [L/min]")
    ax.set_xlabel("t [s]")
    ax.legend(loc="best", fontsize=8, ncol=2)
    ax = axes[2, 1]
    ax.plot(t, table["T1"], label="T1")
    ax.plot(t, table["T2"], label="T2")
    ax.axhline(limits.tension_min, **_LIMIT, label="T_min")
    ax.set_ylabel("cable tension [N]")
    ax.set_xlabel("t [s]")
    ax.legend(loc="best", fontsize=8)
    for a in axes.flat:
        a.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


def plot_sweep_summary(
    rows: list[dict], x_key: str, group_key: str | None, path: Path, title: str = ""
) -> None:
    """Stiffness miss, gas-volume margin, peak flow and minimum tension over a swept field,
    one line per value of a second swept field; failed cases are marked with a cross."""
    panels = [
        ("stiffness_max_rel_error", "max |K/K_ref − 1|", True),
        ("gas_volume_margin_rel", "min gas-volume margin / v0", False),
        ("flow_peak_ratio", "peak |q| / q_max", False),
        ("tension_min", "min cable tension [N]", False),
    ]
    groups = sorted({r.get(group_key) for r in rows}, key=str) if group_key else [None]
    fig = Figure(figsize=(10, 7))
    axes = fig.subplots(2, 2, sharex=True)
    for ax, (key, label, log) in zip(axes.flat, panels, strict=True):
        for g in groups:
            sel = [r for r in rows if group_key is None or r.get(group_key) == g]
            sel = sorted(sel, key=lambda r: r[x_key])
            x = np.array([r[x_key] for r in sel], dtype=float)
            y = np.array([r.get(key, np.nan) for r in sel], dtype=float)
            if log:
                y = np.maximum(y, 1e-7)
            lab = f"{group_key} = {g}" if group_key else None
            ax.plot(x, y, "o-", ms=4, label=lab)
            bad = np.array([not r["valid"] for r in sel])
            if bad.any():
                ax.plot(x[bad], y[bad], "kx", ms=9, mew=2)
        if log:
            ax.set_yscale("log")
        else:
            ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel(x_key)
    if group_key:
        axes[0, 0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


def plot_codesign_summary(
    points: list[dict], curves: dict[str, tuple], path: Path, title: str = ""
) -> None:
    """Co-design answers against the stiffness target: v0* [L] per precharge mode (points; a
    cross where the case is not valid) and the static closed forms (dashed lines)."""
    fig = Figure(figsize=(7, 4.5))
    ax = fig.subplots()
    modes = sorted({p["mode"] for p in points} | set(curves))
    colors = dict(zip(modes, rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    for mode, (k, v0) in curves.items():
        ax.plot(
            k,
            1e3 * np.asarray(v0),
            "--",
            lw=1,
            color=colors[mode],
            label=f"static hold, no load ({mode})",
        )
    for mode in modes:
        sel = [p for p in points if p["mode"] == mode]
        if not sel:
            continue
        k = np.array([p["stiffness"] for p in sel])
        v = 1e3 * np.array([p["hpa_volume"] for p in sel])
        ax.plot(k, v, "o", color=colors[mode], label=f"co-design ({mode})")
        bad = np.array([not p["valid"] for p in sel])
        if bad.any():
            ax.plot(k[bad], v[bad], "kx", ms=10, mew=2)
        for p, ki, vi in zip(sel, k, v, strict=True):
            ax.annotate(
                f"{vi:.4g} L, {p['precharge_pressure'] / 1e6:.3g} MPa",
                (ki, vi),
                textcoords="offset points",
                xytext=(6, 4),
                fontsize=7,
            )
    ax.set_xlabel("held joint stiffness target [N m/rad]")
    ax.set_ylabel("smallest HPA gas volume v0 [L]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
