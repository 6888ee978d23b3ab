"""The figures that correspond to the paper's Figs. 7–13, and the reproduction report.

Every figure overlays all controllers of the file (solid, dashed, …) with the references
(dotted black). The report states, per figure, what the paper shows and what we get, with the
numbers of `sim/metrics.py` and the limit monitor.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from bmvsa_ocp.export import atomic_file

_STYLES = ("-", "--", "-.", ":")
_REF = {"color": "k", "linestyle": ":", "linewidth": 1.2}


def _figure(path: Path, ylabel: str, title: str):
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _save(fig, ax, path: Path) -> None:
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    tmp.replace(path)


def write_figures(sim, cases, out_dir: Path) -> None:
    """fig07 … fig13 (one PNG each)."""
    first = cases[0].result.table
    t = first["t"]
    p = sim.plant.params

    fig, ax = _figure(out_dir, "moment [N m]", "Fig. 7 — joint torque against external moment")
    ax.plot(t, -first["tau_ext"], **_REF, label="−τ_ext")
    for case, ls in zip(cases, _STYLES, strict=False):
        ax.plot(
            case.result.table["t"], case.result.table["tau"], ls, lw=0.9, label=f"τ ({case.name})"
        )
    _save(fig, ax, out_dir / "fig07_torque.png")

    fig, ax = _figure(out_dir, "θ [rad]", "Fig. 8 — joint angle against desired")
    ax.plot(t, first["theta_ref"], **_REF, label="θ_d")
    for case, ls in zip(cases, _STYLES, strict=False):
        ax.plot(case.result.table["t"], case.result.table["theta"], ls, lw=0.9, label=case.name)
    _save(fig, ax, out_dir / "fig08_angle.png")

    fig, ax = _figure(out_dir, "K_joint [N m/rad]", "Fig. 9 — joint stiffness against desired")
    ax.plot(t, first["K_joint_ref"], **_REF, label="K_joint,d")
    for case, ls in zip(cases, _STYLES, strict=False):
        ax.plot(case.result.table["t"], case.result.table["K_joint"], ls, lw=0.9, label=case.name)
    _save(fig, ax, out_dir / "fig09_stiffness.png")

    fig, ax = plt.subplots(figsize=(5, 5))
    L = p.link_length
    ax.plot(L * np.cos(first["theta_ref"]), L * np.sin(first["theta_ref"]), **_REF, label="desired")
    for case, ls in zip(cases, _STYLES, strict=False):
        th = case.result.table["theta"]
        ax.plot(L * np.cos(th), L * np.sin(th), ls, lw=0.9, label=case.name)
    ax.plot([0], [0], "ko", ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title("Fig. 10 — point B in the X–Y plane", fontsize=10)
    ax.grid(True, alpha=0.3)
    _save(fig, ax, out_dir / "fig10_point_B.png")

    fig, ax = _figure(
        out_dir, "piston position [m]", "Fig. 11 — actuator positions with references"
    )
    for j in (1, 2):
        ax.plot(t, first[f"x{j}_ref"], **_REF, label=f"x{j}*" if j == 1 else None)
        for case, ls in zip(cases, _STYLES, strict=False):
            ax.plot(
                case.result.table["t"],
                case.result.table[f"x{j}"],
                ls,
                lw=0.9,
                label=f"x{j} ({case.name})",
            )
    _save(fig, ax, out_dir / "fig11_positions.png")

    fig, ax = _figure(out_dir, "actuator stiffness [N/m]", "Fig. 12 — actuator stiffness")
    ax.plot(t, first["K1_ref"], **_REF, label="K_j*")
    for case, ls in zip(cases, _STYLES, strict=False):
        for j in (1, 2):
            ax.plot(
                case.result.table["t"],
                case.result.table[f"K{j}"],
                ls,
                lw=0.9,
                label=f"K{j} ({case.name})",
            )
    _save(fig, ax, out_dir / "fig12_actuator_stiffness.png")

    fig, ax = _figure(out_dir, "cable tension [N]", "Fig. 13 — cable tensions")
    ax.axhline(0.0, **_REF, label="0 N (slack)")
    for case, ls in zip(cases, _STYLES, strict=False):
        for j in (1, 2):
            ax.plot(
                case.result.table["t"],
                case.result.table[f"T{j}"],
                ls,
                lw=0.9,
                label=f"T{j} ({case.name})",
            )
    _save(fig, ax, out_dir / "fig13_tensions.png")


def _fmt(value, spec=".3g") -> str:
    if value is None:
        return "—"
    if isinstance(value, list):
        return ", ".join("not settled" if v is None else f"{v:.3g} s" for v in value)
    return format(value, spec)


def _rows(cases, items) -> list[str]:
    head = "| quantity | " + " | ".join(c.name for c in cases) + " |"
    sep = "| --- |" + " ---: |" * len(cases)
    lines = [head, sep]
    for label, getter in items:
        lines.append(f"| {label} | " + " | ".join(_fmt(getter(c)) for c in cases) + " |")
    return lines


def write_report(sim, cases, out_dir: Path) -> None:
    """README.md: what the paper shows and what we get, with numbers, controller by controller."""
    m = lambda key: lambda c: c.metrics[key]  # noqa: E731
    lim = lambda key, field: lambda c: c.limits[key][field]  # noqa: E731
    sc = sim.spec.scenario
    lines = [
        f"# {sim.name}: reproduction of the paper's Section IV (Figs. 7–13)",
        "",
        "Generated by `bmvsa-ocp simulate " + str(sim.source) + "` — do not edit by hand.",
        "",
        f"Scenario: {sc.duration:g} s; θ_d = {sc.theta_ref.model_dump()}, "
        f"K_joint,d = {sc.stiffness_ref.model_dump()}, τ_ext = {sc.tau_ext.model_dump()}. "
        f"Plant: {sim.plant.gas_law}, {sim.plant.integrator} (tol {sim.plant.tolerance:g}); "
        f"controllers: "
        + ", ".join(f"`{c.name}` ({c.type}, {c.dt * 1e3:g} ms)" for c in sim.spec.controllers)
        + ".",
        "",
        "## Numbers",
        "",
        *_rows(
            cases,
            [
                ("stiffness error RMS [N m/rad]", m("stiffness_rms_error")),
                ("stiffness error max [N m/rad]", m("stiffness_max_error")),
                ("stiffness error max [relative]", m("stiffness_max_rel_error")),
                ("angle error RMS, all [rad]", m("theta_rms_error")),
                ("angle error RMS, with τ_ext [rad]", m("theta_rms_error_loaded")),
                ("angle error RMS, without τ_ext [rad]", m("theta_rms_error_unloaded")),
                ("angle error max [rad]", m("theta_max_error")),
                (
                    "mean angle offset, loaded − unloaded [rad]",
                    m("theta_offset_loaded_minus_unloaded"),
                ),
                (
                    "virtual-spring prediction τ_ext/(2 K_E r²) [rad]",
                    m("theta_offset_virtual_spring_prediction"),
                ),
                ("minimum cable tension [N]", m("tension_min")),
                ("time with a slack cable (T < T_min) [s]", lim("tension_min", "time_outside")),
                ("torque settling after each step (10 % band)", m("settling_times")),
                ("time commanding beyond q_max [s]", lim("flow_max", "time_outside")),
                ("time below v_min [s]", lim("gas_volume_min", "time_outside")),
                ("time above v_max [s]", lim("gas_volume_max", "time_outside")),
                ("oil moved [m³]", m("oil_moved")),
                ("controller step, median [s]", m("controller_time_median")),
                ("re-simulation θ error [rad]", lambda c: c.resim_errors["resim_theta_error"]),
            ],
        ),
        "",
        "## Figure by figure",
        "",
        *_figure_notes(cases),
        "",
        "## Disagreements with the paper, explained",
        "",
        *_discussion(sim, cases),
        "",
        "## Limit monitor",
        "",
        "Time outside and worst excursion of every limit of DESIGN.md (commanded flow for q_max).",
        "",
        *_limit_rows(cases),
        "",
    ]
    with atomic_file(out_dir / "README.md") as handle:
        handle.write("\n".join(lines))


def _limit_rows(cases) -> list[str]:
    lines = [
        "| limit | " + " | ".join(c.name for c in cases) + " |",
        "| --- |" + " --- |" * len(cases),
    ]
    for key in cases[0].limits:
        cells = []
        for c in cases:
            rec = c.limits[key]
            cells.append(
                f"{rec['time_outside']:.3g} s, worst {rec['worst_excursion']:.3g} {rec['unit']}"
            )
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return lines


def _figure_notes(cases) -> list[str]:
    """Per figure: what the paper shows, what we get (numbers from the metrics)."""

    def each(key, spec=".3g"):
        return "; ".join(f"{c.name}: {_fmt(c.metrics[key], spec)}" for c in cases)

    return [
        "- **Fig. 7, joint torque vs external moment.** Paper: the torque compensates the "
        'external moment "with a minimum settling time". Here: settling after each step — '
        + "; ".join(f"{c.name}: {_fmt(c.metrics['settling_times'])}" for c in cases)
        + ".",
        '- **Fig. 8, angle vs desired.** Paper: "properly tracked but not reached due to the low '
        'stiffness of the system". Here: RMS angle error with τ_ext '
        + each("theta_rms_error_loaded")
        + " rad, without "
        + each("theta_rms_error_unloaded")
        + " rad; the loaded−unloaded offset "
        + each("theta_offset_loaded_minus_unloaded")
        + " rad against the virtual-spring prediction "
        + f"{_fmt(cases[0].metrics['theta_offset_virtual_spring_prediction'])} rad.",
        '- **Fig. 9, joint stiffness vs desired.** Paper: the desired stiffness "is always '
        'obtained". Here: max relative stiffness error ' + each("stiffness_max_rel_error") + ".",
        "- **Fig. 10, point B.** The link end l_link (cos θ, sin θ) follows the arc of θ_d with "
        "the angle errors above.",
        "- **Fig. 11, actuator positions.** x_j follow x_j* = x0 ± r(θ_d − θ0) with r times the "
        "angle errors.",
        "- **Fig. 12, actuator stiffness.** Both actuators track K_j* = K_joint,d/(2r²); errors as "
        "for Fig. 9.",
        '- **Fig. 13, cable tensions.** Paper: "never zero due to pre-tensioning". Here: minimum '
        "tension " + each("tension_min") + " N.",
    ]


def _discussion(sim, cases) -> list[str]:
    """Physics behind every difference between the paper's claims and the numbers above."""
    p = sim.plant.params
    r, J = p.pulley_radius, p.effective_inertia
    ctrl = sim.spec.controllers[0]
    k_spring = 2 * ctrl.gains.spring_gain * r**2
    tau_max = float(np.max(np.abs(cases[0].result.table["tau_ext"])))
    need = tau_max / (2 * r) - p.cable_pretension
    slack = [c for c in cases if c.metrics["tension_min"] < 0]
    taut = [c for c in cases if c.metrics["tension_min"] >= 0]
    lines = [
        f"- **Cables do go slack (Fig. 13).** With rigid cables the link's balance sets "
        f"T1 − T2 = −τ_ext/r the instant the moment steps, before any valve acts: "
        f"T1 = T_pre + (F1 + F2)/2 − τ_ext/(2r) = {p.cable_pretension:g} − {tau_max / (2 * r):.3g} "
        f"N for a {tau_max:g} N m step without co-contraction. The paper's 1 N pre-tension is far "
        f"below the {need:.3g} N of co-contraction that step needs (DESIGN.md §1). "
        + (
            f"Controllers without it ({', '.join(c.name for c in slack)}) leave a cable slack "
            "for the first samples after each step; "
            if slack
            else ""
        )
        + (
            f"with co-contraction ({', '.join(c.name for c in taut)}) the cables stay taut."
            if taut
            else "a controller with `preload_force` ≥ that value keeps them taut."
        ),
        f'- **Settling is not "minimal" (Fig. 7).** The virtual springs make the joint a '
        f"spring of 2 K_E r² = {k_spring:.3g} N m/rad on J_eff = {J:.3g} kg m² "
        f"({np.sqrt(k_spring / J) / (2 * np.pi):.2g} Hz), damped only by the pistons' k_v "
        f"(ζ ≈ {p.viscous_damping * r**2 / np.sqrt(k_spring * J):.2g}) and by the force loop's "
        "sampled lag; after each step the torque rings down over the settling times above. The "
        "paper does not say what it counts as settled; we use a 10 % band. The `paper` variant "
        "rings down faster than `exact`: its printed w_p term (15) feeds the piston velocity into "
        "the mean-pressure loop, which the exact law does not — extra damping consistent with the "
        "shorter settling (an observation, not separately tested).",
        f'- **"Tracked but not reached" (Fig. 8) agrees.** Under a constant moment the virtual '
        f"springs balance it with an angle error τ_ext/(2 K_E r²) = "
        f"{tau_max / k_spring:.3g} rad; the measured loaded − unloaded offset is "
        + ", ".join(
            f"{c.metrics['theta_offset_loaded_minus_unloaded']:.3g} rad ({c.name})" for c in cases
        )
        + ".",
        "- **Stiffness is obtained (Figs. 9, 12) — agrees**, within the maximum relative errors "
        "above: the mean-pressure loop (eq. 8–9) is fast (|λ| = 100 1/s) and the stiffness "
        "reference slow (0.1 Hz).",
        "- **`paper` and `exact` nearly coincide here** because the approximate inverse (10)–(11) "
        "is exact at P1 = P2, and in this scenario |P2 − P1| = |F|/S stays below ~1 % of the mean "
        "pressure. They part where pressures differ: with 200 N of co-contraction the paper "
        "variant's pressure error decays at ~46 1/s instead of |λ| = 100 1/s "
        "(tests/test_closed_loop.py). The printed (15) also has S² where S belongs (corrected) "
        "and (P1² + P2²) where the model gives (P1² − P2²) (kept in `paper`).",
        "- **Neither controller knows the valve limit**: both command more than q_max right after "
        "each step (time above in the limit monitor); the valves saturate and the plant gets "
        "q_max — one reason the force loop lags and the torque rings.",
    ]
    return lines
