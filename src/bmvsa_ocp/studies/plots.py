"""Study plots people read at a glance: a heatmap over two design fields, a Pareto front."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bmvsa_ocp.export import save_figure


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    save_figure(fig, path)


def heatmap(rows: list[dict], x: str, y: str, metric: str, path: Path) -> None:
    """`metric` over the (x, y) grid; with more fields swept, the best value over the others.
    Designs meeting the requirement (if any) are marked with a dot."""
    xs = sorted({r[x] for r in rows})
    ys = sorted({r[y] for r in rows})
    grid = np.full((len(ys), len(xs)), np.nan)
    ok = np.zeros_like(grid, dtype=bool)
    for r in rows:
        i, j = ys.index(r[y]), xs.index(r[x])
        grid[i, j] = np.nanmax([grid[i, j], r[metric]])
        ok[i, j] |= bool(r.get("meets_requirement", False))
    fig = Figure(figsize=(6.5, 4.8))
    ax = fig.subplots()
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(xs)), [f"{v:.3g}" for v in xs])
    ax.set_yticks(range(len(ys)), [f"{v:.3g}" for v in ys])
    for i in range(len(ys)):
        for j in range(len(xs)):
            ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", color="w", fontsize=8)
            if ok[i, j]:
                ax.plot(j, i + 0.3, "w.", ms=8)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    fig.colorbar(im, ax=ax, label=metric)
    ax.set_title(f"{metric} (dot: meets the requirement)", fontsize=10)
    _save(fig, path)


def pareto_front(cost: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Mask of the designs no other design beats on both (less cost, more value)."""
    front = np.ones(len(cost), dtype=bool)
    for i in range(len(cost)):
        better = (cost <= cost[i]) & (value >= value[i]) & ((cost < cost[i]) | (value > value[i]))
        front[i] = not better.any()
    return front


def pareto(rows: list[dict], path: Path, deflection: float | None = None) -> None:
    """Total HPA volume against the joint stiffness span (at the required passive deflection if
    there is one); the Pareto front of the feasible designs, the others marked."""
    suffix = f"@{deflection:g}rad" if deflection else ""
    cost = np.array([r["total_hpa_volume"] for r in rows]) * 1e3  # litres
    hi = np.array([r.get(f"joint_stiffness_max{suffix}", np.nan) for r in rows], dtype=float)
    lo = np.array([r.get(f"joint_stiffness_min{suffix}", np.nan) for r in rows], dtype=float)
    value = np.nan_to_num(hi - lo, nan=0.0)
    feasible = np.array([bool(r.get("meets_requirement", True)) for r in rows])
    front = np.zeros(len(rows), dtype=bool)
    if feasible.any():
        front[feasible] = pareto_front(cost[feasible], value[feasible])
    fig = Figure(figsize=(6.5, 4.5))
    ax = fig.subplots()
    ax.scatter(
        cost[~feasible], value[~feasible], c="0.6", marker="x", label="misses the requirement"
    )
    ax.scatter(cost[feasible], value[feasible], c="tab:blue", label="meets the requirement")
    order = np.argsort(cost[front])
    ax.plot(
        cost[front][order],
        value[front][order],
        "ko--",
        lw=1,
        mfc="none",
        ms=10,
        label="Pareto front (feasible)",
    )
    ax.set_xlabel("total HPA volume [L]")
    ax.set_ylabel(f"joint stiffness span{' at ' + suffix[1:] if suffix else ''} [N m/rad]")
    ax.set_xscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def stiffness_curves_figure(curves: list[tuple[str, dict]], path: Path) -> None:
    """Fig. 5 (one actuator) and Fig. 6 (joint, one and two actuators) against the compressed
    gas volume, one line per design."""
    fig = Figure(figsize=(10, 4))
    (a5, a6) = fig.subplots(1, 2)
    for name, c in curves:
        dv = np.asarray(c["compressed_volume"]) * 1e6
        a5.plot(dv, c["actuator_stiffness"], label=name)
        a6.plot(dv, c["joint_stiffness_two"], label=f"{name}: two BMVSA")
        a6.plot(dv, c["joint_stiffness_one"], "--", label=f"{name}: one BMVSA")
    a5.set_title("Fig. 5 — BMVSA stiffness range", fontsize=10)
    a5.set_ylabel("actuator stiffness [N/m]")
    a6.set_title("Fig. 6 — joint stiffness range", fontsize=10)
    a6.set_ylabel("joint stiffness [N m/rad]")
    for ax in (a5, a6):
        ax.set_xlabel("compressed gas volume v0 − v [cm³]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    _save(fig, path)
