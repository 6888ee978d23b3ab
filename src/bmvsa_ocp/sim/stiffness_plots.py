"""dynamic_stiffness.png: |K_app(jω)| and phase per controller against K_d and the passive joint."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bmvsa_ocp.export import save_figure
from bmvsa_ocp.sim.stiffness import passive_reference

_MARKERS = ("o", "s", "^", "v", "D", "x")


def plot_dynamic_stiffness(sim, rows: list[dict], path: Path) -> None:
    """Magnitude (log–log) and phase of every controller's measured K_app(jω), the commanded
    K_d, and the passive joint's K_d + jωB − ω²J_eff (docs/physics.md#felt-stiffness) on a fine
    grid."""
    p = sim.plant.params
    names = list(dict.fromkeys(r["controller"] for r in rows))
    k_d = rows[0]["K_d"]
    f_all = np.array([r["frequency"] for r in rows])
    f = np.geomspace(f_all.min(), f_all.max(), 400)
    K_ref = passive_reference(p, k_d, rows[0]["theta_d"], f)
    fig = Figure(figsize=(8, 6))
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    ax_m.loglog(f, np.abs(K_ref), "k:", lw=1.2, label="passive joint at K_d: K_d + jωB − ω²J_eff")
    ax_m.axhline(k_d, color="0.5", lw=1.0, ls="--", label=f"K_d = {k_d:.3g} N m/rad")
    ax_p.semilogx(f, np.degrees(np.angle(K_ref)), "k:", lw=1.2)
    for name, marker in zip(names, _MARKERS * 4, strict=False):
        mine = [r for r in rows if r["controller"] == name]
        fr = [r["frequency"] for r in mine]
        ax_m.loglog(fr, [r["K_magnitude"] for r in mine], marker=marker, ms=4, lw=0.9, label=name)
        ax_p.semilogx(fr, [r["K_phase_deg"] for r in mine], marker=marker, ms=4, lw=0.9)
    ax_m.set_ylabel("|K_app(jω)| [N m/rad]")
    ax_m.set_title(f"{sim.name}: dynamic stiffness felt by an external moment", fontsize=10)
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize=7, loc="best")
    fig.tight_layout()
    save_figure(fig, path)
