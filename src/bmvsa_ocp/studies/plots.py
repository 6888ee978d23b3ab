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
    from bmvsa_ocp.studies.search import non_dominated

    return non_dominated(np.column_stack([cost, -np.asarray(value, dtype=float)]))


def search_front(rows: list[dict], objectives: dict[str, str], path: Path) -> None:
    """A search's designs in its first two objectives (the first alone against the
    generation if there is one), the final non-dominated front marked."""
    names = list(objectives)
    x = np.array([r.get(names[0], np.nan) for r in rows], dtype=float)
    y = (
        np.array([r.get(names[1], np.nan) for r in rows], dtype=float)
        if len(names) > 1
        else np.array([r["generation"] for r in rows], dtype=float)
    )
    front = np.array([bool(r.get("pareto")) for r in rows])
    generation = np.array([r["generation"] for r in rows])
    fig = Figure(figsize=(6.5, 4.5))
    ax = fig.subplots()
    points = ax.scatter(x[~front], y[~front], c=generation[~front], cmap="viridis", marker="x")
    order = np.argsort(x[front])
    ax.plot(x[front][order], y[front][order], "ko--", mfc="none", ms=9, lw=1, label="front")
    fig.colorbar(points, ax=ax, label="generation")
    ax.set_xlabel(f"{names[0]} ({objectives[names[0]]})")
    ax.set_ylabel(f"{names[1]} ({objectives[names[1]]})" if len(names) > 1 else "generation")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"search: {len(rows)} valid designs, {int(front.sum())} on the front")
    save_figure(fig, path)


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
