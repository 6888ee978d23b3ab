"""The closed-loop figures (laid out as the paper's Figs. 7–13) and the generated report.

Every figure overlays all controllers of the file (solid, dashed, …) with the references
(dotted black). The report says only what the run's numbers show: every sentence is computed
from `sim/metrics.py`, the limit monitor, the logs and the scenario's signals, names exactly
the controllers it holds for, and is left out when its numbers are absent. The comparison with
the paper (title, the paper's claims per figure, the disagreements explained) is written only
when the scenario is the paper's Section IV (`is_paper_scenario`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bmvsa_ocp.export import atomic_file, save_figure
from bmvsa_ocp.params import JointParameters
from bmvsa_ocp.signals import make_signal
from bmvsa_ocp.sim.metrics import step_like
from bmvsa_ocp.sim.monitor import left

_STYLES = ("-", "--", "-.", ":")
_REF = {"color": "k", "linestyle": ":", "linewidth": 1.2}

#: The paper's Section IV signals (problems/paper_lugo2019.yaml): θ_d = π/2 + (π/4) sin(2π·0.1 t),
#: K_joint,d = 50 + 25 sin(2π·0.1 t) N m/rad, τ_ext a 0.5 N m square wave on 0 at 0.1 Hz.
PAPER_SIGNALS = {
    "theta_ref": make_signal(
        {"type": "sine", "offset": np.pi / 2, "amplitude": np.pi / 4, "frequency": 0.1}
    ),
    "stiffness_ref": make_signal(
        {"type": "sine", "offset": 50.0, "amplitude": 25.0, "frequency": 0.1}
    ),
    "tau_ext": make_signal(
        {"type": "square", "baseline": 0.0, "amplitude": 0.5, "frequency": 0.1, "phase": 0.5}
    ),
}
#: "Stiffness obtained" means a maximum relative error of K_joint within this band.
STIFFNESS_BAND = 0.01
#: A measured angle offset "agrees" with its prediction within this relative difference.
PREDICTION_BAND = 0.1
_LOADED = 1e-12  # |τ_ext| above this counts as loaded (as in sim/metrics.py)
_PAPER_TYPES = ("paper", "exact")


# ----------------------------------------------------------------------------- helpers


def _same_dump(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_dump(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_dump(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float | int) and isinstance(b, float | int):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-15)
    return a == b


def is_paper_scenario(sim) -> bool:
    """Whether `sim` is the paper's Section IV scenario (whatever its duration): Table I in the
    model and the plant (isothermal), the signals of `PAPER_SIGNALS`, no stiffness probe."""
    table1 = JointParameters()
    sc = sim.spec.scenario
    return (
        getattr(sc, "stiffness_probe", None) is None
        and sim.model_params == table1
        and sim.plant.params == table1
        and sim.plant.components.ideal
        and sim.model_components.ideal
        and sim.plant.gas_law == "isothermal"
        and all(
            _same_dump(getattr(sc, key).model_dump(), sig.model_dump())
            for key, sig in PAPER_SIGNALS.items()
        )
    )


def _plant_words(sim) -> str:
    """The plant's physics in words: its gas law, and each component beyond the paper's."""
    c = sim.plant.components
    if c.ideal:
        return sim.plant.gas_law
    effects = c.describe()
    ideal = type(c)().describe()
    return "; ".join(v for k, v in effects.items() if k == "gas" or v != ideal[k])


def _spec(sim, case):
    return next((c for c in sim.spec.controllers if c.name == case.name), None)


def _kind(sim, case) -> str:
    spec = _spec(sim, case)
    return spec.type if spec is not None else case.controller_type


def _moment(sim, table) -> np.ndarray:
    """The scenario's own moment on the log's samples (a stiffness probe, if any, left out)."""
    return np.asarray(sim.spec.scenario.tau_ext(np.asarray(table["t"], dtype=float)), dtype=float)


def virtual_spring_prediction(sim, case) -> float | None:
    """τ_ext/(2 K_E r²) [rad], the mean over the loaded samples, with the controller's own K_E:
    the angle offset under the moment of a paper-type controller (paper, exact) whose virtual
    spring is a position loop (`position` objective). None for any other controller, or without
    a moment."""
    spec = _spec(sim, case)
    if spec is None or spec.type not in _PAPER_TYPES or spec.resolved_objective != "position":
        return None
    tau = _moment(sim, case.result.table)
    loaded = np.abs(tau) > _LOADED
    if not loaded.any():
        return None
    k_spring = 2 * spec.gains.spring_gain * sim.plant.params.pulley_radius**2
    return float(np.mean(tau[loaded]) / k_spring)


def stiffness_prediction(sim, case) -> float | None:
    """τ_ext/K_d [rad], the mean over the loaded samples: the angle offset under the moment of a
    controller with the `equilibrium` objective (a paper-type controller's virtual spring is then
    2 K_E r² = K_d; the NMPC presents K_d). None otherwise, or without a moment."""
    spec = _spec(sim, case)
    if (
        spec is None
        or spec.type not in (*_PAPER_TYPES, "nmpc")
        or spec.resolved_objective != "equilibrium"
    ):
        return None
    tab = case.result.table
    tau = _moment(sim, tab)
    loaded = np.abs(tau) > _LOADED
    if not loaded.any():
        return None
    return float(np.mean(tau[loaded] / np.asarray(tab["K_joint_ref"])[loaded]))


def _pressure_imbalance(case) -> float:
    """max over time and actuators of |P_j2 − P_j1| / ((P_j1 + P_j2)/2)."""
    tab = case.result.table
    ratios = []
    for j in (1, 2):
        p1, p2 = np.asarray(tab[f"P{j}1"]), np.asarray(tab[f"P{j}2"])
        ratios.append(np.max(np.abs(p2 - p1) / (0.5 * (p1 + p2))))
    return float(max(ratios))


def _actuator_stiffness_error(sim, case) -> float:
    """max over time and actuators of |K_j − K_j*| / K_j*, K_j* = K_joint,d/(2r²)."""
    tab = case.result.table
    target = np.asarray(tab["K_joint_ref"]) / (2 * sim.plant.params.pulley_radius**2)
    return float(max(np.max(np.abs(np.asarray(tab[k]) - target) / target) for k in ("K1", "K2")))


def _position_error(sim, case) -> float:
    """max over time and actuators of |x_j − x_j*| [m], x_j* = x0 ± r(θ_d − θ0) (eq. 17)."""
    p, tab = sim.plant.params, case.result.table
    dx = p.pulley_radius * (np.asarray(tab["theta_ref"]) - p.theta_mid)
    e1 = np.abs(np.asarray(tab["x1"]) - (p.mid_stroke + dx))
    e2 = np.abs(np.asarray(tab["x2"]) - (p.mid_stroke - dx))
    return float(max(e1.max(), e2.max()))


def _point_b_error(sim, case) -> float:
    """max distance [m] of point B, l_link (cos θ, sin θ), from where θ_d puts it."""
    e = np.asarray(case.result.table["theta"]) - np.asarray(case.result.table["theta_ref"])
    return float(np.max(2 * sim.plant.params.link_length * np.abs(np.sin(e / 2))))


def _finite(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _names(cases) -> str:
    return ", ".join(f"`{c.name}`" for c in cases)


def _describe(signal, unit: str) -> str:
    """A signal in words, with its numbers (frequencies in Hz as given)."""
    d = signal.model_dump()
    u = f" {unit}" if unit else ""
    kind = d["type"]
    if kind == "constant":
        return f"{d['value']:.6g}{u} (constant)"
    if kind == "step":
        return f"a step from {d['before']:.6g} to {d['after']:.6g}{u} at t = {d['time']:g} s"
    if kind == "ramp":
        return (
            f"a ramp from {d['start']:.6g}{u} at {d['start_time']:g} s to {d['end']:.6g}{u} "
            f"at {d['end_time']:g} s (held outside)"
        )
    if kind == "sine":
        phase = f" + {d['phase']:g}" if d["phase"] else ""
        return (
            f"{d['offset']:.6g} + {d['amplitude']:.6g} sin(2π·{d['frequency']:g} t{phase}){u} "
            f"({d['frequency']:g} Hz)"
        )
    if kind == "square":
        high = d["baseline"] + d["amplitude"]
        return (
            f"a square wave between {d['baseline']:.6g} and {high:.6g}{u} at {d['frequency']:g} Hz "
            f"(duty {d['duty']:g}, delayed {d['phase']:g} period)"
        )
    return (
        f"a piecewise-linear table through {len(d['times'])} points "
        f"({d['times'][0]:g}–{d['times'][-1]:g} s, {min(d['values']):.6g} to "
        f"{max(d['values']):.6g}{u})"
    )


def _fmt(value, spec=".3g") -> str:
    if value is None:
        return "—"
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        if not value:
            return "—"
        return ", ".join("not settled" if v is None else f"{v:.3g} s" for v in value)
    return format(value, spec)


def _present(value) -> bool:
    return value is not None and value != []


def _rows(cases, items) -> list[str]:
    """The numbers table; a row whose every cell is absent is left out."""
    head = "| quantity | " + " | ".join(c.name for c in cases) + " |"
    sep = "| --- |" + " ---: |" * len(cases)
    lines = [head, sep]
    for label, getter in items:
        values = [getter(c) for c in cases]
        if any(_present(v) for v in values):
            lines.append(f"| {label} | " + " | ".join(_fmt(v) for v in values) + " |")
    return lines


def _settling(case):
    """The settling times of a case (list, possibly empty) or None (no step-like moment)."""
    return case.metrics.get("settling_times")


def _longest_settling(case) -> float | None:
    """The longest settling time over the steps; inf if a step does not settle; None if none."""
    st = _settling(case)
    if not st:
        return None
    return math.inf if any(v is None for v in st) else max(st)


# ----------------------------------------------------------------------------- figures


def _figure(ylabel: str, title: str):
    fig = Figure(figsize=(8, 3.6))
    ax = fig.subplots()
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _save(fig, ax, path: Path) -> None:
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    save_figure(fig, path)


def _overlay(ax, cases, columns: tuple[str, ...], label) -> None:
    """Every controller's `columns` (one line style per controller)."""
    for case, ls in zip(cases, _STYLES, strict=False):
        tab = case.result.table
        for col in columns:
            ax.plot(tab["t"], tab[col], ls, lw=0.9, label=label(col, case.name))


def write_figures(sim, cases, out_dir: Path) -> None:
    """fig07 … fig13 (one PNG each); references from the scenario (eq. 17, eq. 19). The titles
    carry the paper's figure numbers only for the paper's scenario."""
    first = cases[0].result.table
    t = first["t"]
    p = sim.plant.params
    r, x0, th0 = p.pulley_radius, p.mid_stroke, p.theta_mid
    by_name = lambda col, name: name  # noqa: E731
    with_col = lambda col, name: f"{col} ({name})"  # noqa: E731
    paper = is_paper_scenario(sim)
    title = lambda n, text: f"Fig. {n} — {text}" if paper else text[0].upper() + text[1:]  # noqa: E731

    fig, ax = _figure("moment [N m]", title(7, "joint torque against external moment"))
    ax.plot(t, -first["tau_ext"], **_REF, label="−τ_ext")
    _overlay(ax, cases, ("tau",), with_col)
    _save(fig, ax, out_dir / "fig07_torque.png")

    fig, ax = _figure("θ [rad]", title(8, "joint angle against desired"))
    ax.plot(t, first["theta_ref"], **_REF, label="θ_d")
    _overlay(ax, cases, ("theta",), by_name)
    _save(fig, ax, out_dir / "fig08_angle.png")

    fig, ax = _figure("K_joint [N m/rad]", title(9, "joint stiffness against desired"))
    ax.plot(t, first["K_joint_ref"], **_REF, label="K_joint,d")
    _overlay(ax, cases, ("K_joint",), by_name)
    _save(fig, ax, out_dir / "fig09_stiffness.png")

    fig = Figure(figsize=(5, 5))
    ax = fig.subplots()
    L = p.link_length
    ax.plot(L * np.cos(first["theta_ref"]), L * np.sin(first["theta_ref"]), **_REF, label="desired")
    for case, ls in zip(cases, _STYLES, strict=False):
        th = case.result.table["theta"]
        ax.plot(L * np.cos(th), L * np.sin(th), ls, lw=0.9, label=case.name)
    ax.plot([0], [0], "ko", ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title(title(10, "point B in the X–Y plane"), fontsize=10)
    ax.grid(True, alpha=0.3)
    _save(fig, ax, out_dir / "fig10_point_B.png")

    fig, ax = _figure("piston position [m]", title(11, "actuator positions"))
    dx = r * (first["theta_ref"] - th0)
    ax.plot(t, x0 + dx, **_REF, label="x_j* (eq. 17)")
    ax.plot(t, x0 - dx, **_REF)
    _overlay(ax, cases, ("x1", "x2"), with_col)
    _save(fig, ax, out_dir / "fig11_positions.png")

    fig, ax = _figure("actuator stiffness [N/m]", title(12, "actuator stiffness"))
    ax.plot(t, first["K_joint_ref"] / (2 * r**2), **_REF, label="K_j* = K_joint,d/(2r²)")
    _overlay(ax, cases, ("K1", "K2"), with_col)
    _save(fig, ax, out_dir / "fig12_actuator_stiffness.png")

    fig, ax = _figure("cable tension [N]", title(13, "cable tensions"))
    ax.axhline(0.0, **_REF, label="0 N (slack)")
    _overlay(ax, cases, ("T1", "T2"), with_col)
    _save(fig, ax, out_dir / "fig13_tensions.png")


# ----------------------------------------------------------------------------- report


def write_report(sim, cases, out_dir: Path) -> None:
    """README.md: the scenario, the numbers controller by controller, the figures with what
    they show, observations computed from the numbers, the limit monitor. For the paper's
    scenario also what the paper shows per figure and the disagreements, explained."""
    with atomic_file(Path(out_dir) / "README.md") as handle:
        handle.write(report_text(sim, cases))


def report_text(sim, cases) -> str:
    """The text of README.md (see `write_report`)."""
    paper = is_paper_scenario(sim)
    m = lambda key: lambda c: c.metrics.get(key)  # noqa: E731
    lim = lambda key, field: lambda c: c.limits.get(key, {}).get(field)  # noqa: E731
    sc = sim.spec.scenario
    title = (
        f"# {sim.name}: reproduction of the paper's Section IV (Figs. 7–13)"
        if paper
        else f"# {sim.name}: closed-loop report"
    )

    def controller(c) -> str:
        extra = f", F_pre = {c.preload_force:g} N" if c.preload_force else ""
        return f"`{c.name}` ({c.type}, {c.dt * 1e3:g} ms, {c.resolved_objective} objective{extra})"

    lines = [
        title,
        "",
        "Generated by `bmvsa-ocp simulate " + str(sim.source) + "` — do not edit by hand.",
        "",
        f"Scenario: {sc.duration:g} s; θ_d = {_describe(sc.theta_ref, 'rad')}; "
        f"K_joint,d = {_describe(sc.stiffness_ref, 'N m/rad')}; "
        f"τ_ext = {_describe(sc.tau_ext, 'N m')}. "
        + ("The paper's Section IV scenario, Table I parameters. " if paper else "")
        + f"Plant: {_plant_words(sim)}, {sim.plant.integrator} (tol {sim.plant.tolerance:g}); "
        "controllers: " + ", ".join(controller(c) for c in sim.spec.controllers) + ".",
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
                ("equilibrium angle error RMS [rad]", m("theta_eq_rms_error")),
                (
                    "mean angle offset, loaded − unloaded [rad]",
                    m("theta_offset_loaded_minus_unloaded"),
                ),
                (
                    "virtual-spring prediction τ_ext/(2 K_E r²) [rad]",
                    lambda c: virtual_spring_prediction(sim, c),
                ),
                (
                    "equilibrium prediction τ_ext/K_joint,d [rad]",
                    lambda c: stiffness_prediction(sim, c),
                ),
                ("felt stiffness K_apparent [N m/rad]", m("K_apparent")),
                ("K_apparent / K_joint,d", m("K_apparent_ratio")),
                ("passive stiffness K_joint, mean over the fit [N m/rad]", m("K_joint_mean")),
                ("K_joint,d, mean over the fit [N m/rad]", m("K_d_mean")),
                ("log ends at [s]", lambda c: float(c.result.table["t"][-1])),
                (
                    "a cable would push at [s] (rigid model left)",
                    lambda c: None if c.result.slack is None else c.result.slack["time"],
                ),
                ("minimum cable tension [N]", m("tension_min")),
                ("time with a slack cable (T < T_min) [s]", lim("tension_min", "time_outside")),
                ("torque settling after each step (10 % band)", m("settling_times")),
                ("time commanding beyond q_max [s]", lim("flow_max", "time_outside")),
                ("time below v_min [s]", lim("gas_volume_min", "time_outside")),
                ("time above v_max [s]", lim("gas_volume_max", "time_outside")),
                ("max |P2 − P1| / mean pressure", _pressure_imbalance),
                ("oil moved [m³]", m("oil_moved")),
                ("controller step, median [s]", m("controller_time_median")),
                (
                    "re-simulation θ error [rad]",
                    lambda c: c.resim_errors.get("resim_theta_error"),
                ),
            ],
        ),
        "",
        "## Figure by figure" if paper else "## Figures",
        "",
        *_figure_notes(sim, cases, paper),
        "",
        "## Disagreements with the paper, explained" if paper else "## Observations",
        "",
        *_discussion(sim, cases, paper),
        "",
        "## Limit monitor",
        "",
        "Time outside and worst excursion of every limit (docs/physics.md#limits; commanded flow "
        "for q_max).",
        "",
        *_limit_rows(cases),
        "",
    ]
    return "\n".join(lines)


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


def _each(cases, value, unit="", spec=".3g") -> str:
    """'`a`: 1.2 unit; `b`: 3.4 unit' over the cases with a value."""
    parts = []
    for c in cases:
        v = value(c)
        if _present(v):
            parts.append(f"`{c.name}` {_fmt(v, spec)}{unit}")
    return "; ".join(parts)


def _figure_notes(sim, cases, paper: bool) -> list[str]:
    """Per figure what it shows, with the numbers; for the paper's scenario, the paper's claim
    beside them."""
    met = lambda key: lambda c: c.metrics.get(key)  # noqa: E731
    settling = _each(cases, _settling)
    if any(_settling(c) is not None for c in cases) and not settling:
        settle_text = "no moment step falls within the run"
    elif settling:
        settle_text = "settling after each step (10 % band) — " + settling
    else:
        settle_text = None
    tension = "minimum tension " + _each(cases, met("tension_min"), " N")
    loaded = _each(cases, met("theta_rms_error_loaded"), " rad")
    unloaded = _each(cases, met("theta_rms_error_unloaded"), " rad")
    angle = "RMS angle error " + _each(cases, met("theta_rms_error"), " rad")
    if loaded:
        angle += "; with τ_ext " + loaded
    if unloaded and loaded:
        angle += "; without " + unloaded
    angle += "; maximum " + _each(cases, met("theta_max_error"), " rad")
    stiffness = "max relative stiffness error " + _each(cases, met("stiffness_max_rel_error"))
    point_b = "largest distance of B from its desired position " + _each(
        cases, lambda c: 1e3 * _point_b_error(sim, c), " mm"
    )
    positions = "largest |x_j − x_j*| " + _each(
        cases, lambda c: 1e3 * _position_error(sim, c), " mm"
    )
    actuators = "largest |K_j − K_j*| / K_j* " + _each(
        cases, lambda c: _actuator_stiffness_error(sim, c)
    )
    if not paper:
        return [
            "- `fig07_torque.png` — joint torque τ against −τ_ext"
            + (f": {settle_text}." if settle_text else "."),
            f"- `fig08_angle.png` — θ against θ_d: {angle}.",
            f"- `fig09_stiffness.png` — K_joint against K_joint,d: {stiffness}.",
            f"- `fig10_point_B.png` — the link end l_link (cos θ, sin θ): {point_b}.",
            "- `fig11_positions.png` — piston positions against x_j* = x0 ± r(θ_d − θ0): "
            f"{positions}.",
            "- `fig12_actuator_stiffness.png` — actuator stiffnesses K_j against "
            f"K_j* = K_joint,d/(2r²): {actuators}.",
            f"- `fig13_tensions.png` — cable tensions: {tension}.",
        ]
    return [
        "- **Fig. 7, joint torque vs external moment.** Paper: the torque compensates the "
        'external moment "with a minimum settling time".'
        + (f" Here: {settle_text}." if settle_text else ""),
        '- **Fig. 8, angle vs desired.** Paper: "properly tracked but not reached due to the low '
        f'stiffness of the system". Here: {angle}.',
        '- **Fig. 9, joint stiffness vs desired.** Paper: the desired stiffness "is always '
        f'obtained". Here: {stiffness}.',
        f"- **Fig. 10, point B.** The link end l_link (cos θ, sin θ) against θ_d: {point_b}.",
        f"- **Fig. 11, actuator positions.** x_j against x_j* = x0 ± r(θ_d − θ0): {positions}.",
        f"- **Fig. 12, actuator stiffness.** K_j against K_j* = K_joint,d/(2r²): {actuators}.",
        '- **Fig. 13, cable tensions.** Paper: "never zero due to pre-tensioning". '
        f"Here: {tension}.",
    ]


def _discussion(sim, cases, paper: bool) -> list[str]:
    """Observations, each computed from the numbers and naming the controllers it holds for;
    for the paper's scenario, framed as agreements and disagreements with the paper."""
    items = [
        _validity(sim, cases),
        _cables(sim, cases, paper),
        _settling_note(sim, cases, paper),
        _offsets(sim, cases, paper),
        _felt_stiffness(cases),
        _stiffness_note(sim, cases, paper),
        _paper_variant(sim, cases, paper),
        _valves(sim, cases),
        _limits_left(cases),
    ]
    return [f"- {text}" for text in items if text]


def _validity(sim, cases) -> str | None:
    """Which runs left the rigid-cable model (a cable would push), and what that means for
    their numbers; None when every run stayed inside it."""
    stopped = [c for c in cases if c.result.slack is not None]
    if not stopped:
        return None
    stop = sim.plant.cable_slack == "stop"
    inside = [c for c in cases if c.result.slack is None]
    text = "**Rigid-cable model left.** Cables only pull; " + ", ".join(
        f"in `{c.name}` cable {c.result.slack['cable']} would push at t = "
        f"{c.result.slack['time']:.4g} s (tension {c.result.slack['tension']:.3g} N)"
        for c in stopped
    )
    if stop:
        text += (
            ": those runs stop there (`plant.cable_slack: stop`), so their numbers cover only "
            "the time before it and are not comparable with full-length runs."
        )
    else:
        text += ": from there on those logs are outside the model (`plant.cable_slack: flag`)."
    if inside:
        text += " Inside the model throughout: " + ", ".join(f"`{c.name}`" for c in inside) + "."
    return text


def _cables(sim, cases, paper: bool) -> str | None:
    p = sim.plant.params
    r, t_pre = p.pulley_radius, p.cable_pretension
    t_min = sim.limits.resolved(p).tension_min
    t = np.asarray(cases[0].result.table["t"], dtype=float)
    moment = np.asarray(sim.spec.scenario.tau_ext(t), dtype=float)
    step = float(np.max(np.abs(np.diff(moment)))) if step_like(sim.spec.scenario.tau_ext, t) else 0
    slack = [c for c in cases if left(c.limits["tension_min"])]
    taut = [c for c in cases if not left(c.limits["tension_min"])]
    head = "**Cable tension"
    if paper:
        head += " (Fig. 13): the cables do go slack.**" if slack else " (Fig. 13) agrees.**"
    else:
        head += ".**"
    parts = [head]
    if step > 1e-9:
        drop = step / (2 * r)
        parts.append(
            "With rigid cables the link's balance sets T1 − T2 = −τ_ext/r the instant the moment "
            f"steps, before any valve acts: the largest step, {step:.3g} N m, lowers the unloading "
            f"cable's tension by Δτ/(2r) = {drop:.3g} N at once — from T_pre = {t_pre:g} N without "
            f"co-contraction to {t_pre - drop:.3g} N"
            + (
                f"; keeping it taut needs (F1 + F2)/2 ≥ {drop - t_pre:.3g} N "
                "(docs/physics.md#cable-pre-load)."
                if drop > t_pre
                else "."
            )
        )
    if slack:
        parts.append(
            f"Below T_min = {t_min:g} N: "
            + ", ".join(
                f"`{c.name}` ({c.limits['tension_min']['time_outside']:.3g} s, minimum "
                f"{_fmt(c.metrics.get('tension_min'))} N)"
                for c in slack
            )
            + "."
        )
    if taut:
        parts.append(
            "At or above T_min throughout: "
            + ", ".join(
                f"`{c.name}` (minimum {_fmt(c.metrics.get('tension_min'))} N)" for c in taut
            )
            + "."
        )
    return " ".join(parts)


def _settling_note(sim, cases, paper: bool) -> str | None:
    timed = [c for c in cases if _settling(c)]
    if not timed:
        return None
    head = (
        '**Settling (Fig. 7; the paper: "with a minimum settling time").** The paper does not '
        "say what it counts as settled; we use a 10 % band of the step."
        if paper
        else "**Torque settling (10 % band of the step).**"
    )
    settled = sorted((c for c in timed if _longest_settling(c) < math.inf), key=_longest_settling)
    unsettled = [c for c in timed if _longest_settling(c) == math.inf]
    parts = [head]
    if settled:
        parts.append(
            "Longest settling time over the steps, fastest first: "
            + ", ".join(f"`{c.name}` {_longest_settling(c):.3g} s" for c in settled)
            + "."
        )
    if unsettled:
        parts.append(
            "Not settled after every step: "
            + ", ".join(
                f"`{c.name}` ({sum(v is None for v in _settling(c))} of {len(_settling(c))})"
                for c in unsettled
            )
            + "."
        )
    p = sim.plant.params
    r, J = p.pulley_radius, p.effective_inertia
    springs: dict[float, list] = {}
    for c in timed:
        spec = _spec(sim, c)
        if spec is not None and spec.type in _PAPER_TYPES and spec.resolved_objective == "position":
            springs.setdefault(spec.gains.spring_gain, []).append(c)
    for k_e, group in springs.items():
        k = 2 * k_e * r**2
        parts.append(
            f"The virtual springs of {_names(group)} make the joint a spring of 2 K_E r² = "
            f"{k:.3g} N m/rad on J_eff = {J:.3g} kg m² ({np.sqrt(k / J) / (2 * np.pi):.2g} Hz), "
            f"damped by the pistons' k_v (ζ ≈ {p.joint_damping / (2 * np.sqrt(k * J)):.2g}) "
            "and by the force loop's sampled lag."
        )
    printed = [c for c in settled if _kind(sim, c) == "paper"]
    exact = [c for c in settled if _kind(sim, c) == "exact"]
    if (
        printed
        and exact
        and len(printed) + len(exact) == len([c for c in timed if _kind(sim, c) in _PAPER_TYPES])
    ):
        if max(map(_longest_settling, printed)) < min(map(_longest_settling, exact)):
            parts.append(
                f"{_names(printed)} (paper variant) rings down faster than {_names(exact)} "
                "(exact variant): the printed w_p term (15) feeds the piston velocity into the "
                "mean-pressure loop, which the exact law does not — extra damping consistent "
                "with the shorter settling (an observation, not separately tested)."
            )
        elif max(map(_longest_settling, exact)) < min(map(_longest_settling, printed)):
            parts.append(
                f"{_names(exact)} (exact variant) rings down faster than {_names(printed)} "
                "(paper variant)."
            )
    return " ".join(parts)


def _offsets(sim, cases, paper: bool) -> str | None:
    with_offset = [c for c in cases if _finite(c.metrics.get("theta_offset_loaded_minus_unloaded"))]
    if not with_offset:
        return None
    parts, agree, disagree = [], [], []
    for c in with_offset:
        measured = c.metrics["theta_offset_loaded_minus_unloaded"]
        spec = _spec(sim, c)
        spring, equil = virtual_spring_prediction(sim, c), stiffness_prediction(sim, c)
        if spring is not None:
            pred, how = (
                spring,
                f"virtual spring τ_ext/(2 K_E r²), K_E = {spec.gains.spring_gain:g} N/m",
            )
        elif equil is not None:
            pred, how = equil, "equilibrium objective, τ_ext/K_joint,d"
        else:
            pred = None
            how = (
                "position objective: it rejects the moment (prediction ≈ 0)"
                if spec is not None and spec.resolved_objective == "position"
                else None
            )
        text = f"`{c.name}` {measured:.3g} rad"
        if pred is not None:
            text += f" against {pred:.3g} rad predicted ({how})"
            (agree if abs(measured - pred) <= PREDICTION_BAND * abs(pred) else disagree).append(c)
        elif how:
            text += f" ({how})"
        parts.append(text)
    head = (
        '**"Tracked but not reached" (Fig. 8).**' if paper else "**Angle offset under the moment.**"
    )
    out = f"{head} Mean angle offset, loaded − unloaded: " + "; ".join(parts) + "."
    if agree:
        out += f" Within {PREDICTION_BAND * 100:g} % of the prediction: {_names(agree)}."
    if disagree:
        out += f" Farther than {PREDICTION_BAND * 100:g} % from it: {_names(disagree)}."
    return out


def _felt_stiffness(cases) -> str | None:
    parts = []
    for c in cases:
        k_app = c.metrics.get("K_apparent")
        if not _finite(k_app):
            continue
        k_d, ratio = c.metrics.get("K_d_mean"), c.metrics.get("K_apparent_ratio")
        if not _finite(ratio) and _finite(k_d) and k_d != 0:
            ratio = k_app / k_d
        if not _finite(ratio):
            continue
        text = f"`{c.name}` feels {k_app:.3g} N m/rad, {ratio:.3g} × K_joint,d"
        if _finite(k_d):
            text += f" (K_joint,d {k_d:.3g} N m/rad on average over the fit"
            k_joint = c.metrics.get("K_joint_mean")
            text += (
                f"; passive gas-spring stiffness {k_joint:.3g} N m/rad)"
                if _finite(k_joint)
                else ")"
            )
        parts.append(text + ".")
    if not parts:
        return None
    return "**Felt stiffness (quasi-static moment–deflection fit).** " + " ".join(parts)


def _frequency(signal) -> float | None:
    return getattr(signal, "frequency", None)


def _stiffness_note(sim, cases, paper: bool) -> str | None:
    errs = {c.name: c.metrics.get("stiffness_max_rel_error") for c in cases}
    within = [c for c in cases if _finite(errs[c.name]) and errs[c.name] <= STIFFNESS_BAND]
    beyond = [c for c in cases if _finite(errs[c.name]) and errs[c.name] > STIFFNESS_BAND]
    if not within and not beyond:
        return None
    if paper:
        head = (
            "**Stiffness is obtained (Figs. 9, 12) — agrees.**"
            if not beyond
            else "**Stiffness (Figs. 9, 12; the paper: always obtained).**"
        )
    else:
        head = "**Stiffness tracking.**"
    parts = [head]
    if within:
        parts.append(f"Max relative error within {STIFFNESS_BAND * 100:g} %: {_names(within)}.")
    if beyond:
        parts.append(
            f"Beyond {STIFFNESS_BAND * 100:g} %: "
            + ", ".join(f"`{c.name}` ({errs[c.name]:.3g})" for c in beyond)
            + "."
        )
    loops: dict[float, list] = {}
    for c in cases:
        spec = _spec(sim, c)
        if spec is not None and spec.type in _PAPER_TYPES:
            loops.setdefault(abs(spec.gains.lam), []).append(c)
    f_ref = _frequency(sim.spec.scenario.stiffness_ref)
    for lam, group in loops.items():
        text = (
            f"The mean-pressure loop (eq. 8–9) of {_names(group)} has |λ| = {lam:g} 1/s "
            f"({lam / (2 * np.pi):.3g} Hz)"
        )
        if f_ref:
            text += (
                f", {lam / (2 * np.pi) / f_ref:.3g} times the stiffness reference's {f_ref:g} Hz"
            )
        parts.append(text + ".")
    return " ".join(parts)


def _paper_variant(sim, cases, paper: bool) -> str | None:
    printed = [c for c in cases if _kind(sim, c) == "paper"]
    if not printed:
        return None
    exact = [c for c in cases if _kind(sim, c) == "exact"]
    parts = [
        "**The paper variant's approximate inverse (10)–(11)** is exact only at P1 = P2; in this "
        "run max |P2 − P1| / mean pressure is "
        + ", ".join(f"{_pressure_imbalance(c):.3g} (`{c.name}`)" for c in printed + exact)
        + "."
    ]
    if exact:
        parts.append(
            "RMS angle error "
            + _each(printed + exact, lambda c: c.metrics.get("theta_rms_error"), " rad")
            + "; max relative stiffness error "
            + _each(printed + exact, lambda c: c.metrics.get("stiffness_max_rel_error"))
            + "."
        )
    if paper:
        parts.append(
            "Where pressures differ the variants part: with 200 N of co-contraction the paper "
            "variant's pressure error no longer decays at |λ| (tests/test_closed_loop.py). The "
            "printed (15) also has S² where S belongs (corrected) and (P1² + P2²) where the model "
            "gives (P1² − P2²) (kept in `paper`)."
        )
    return " ".join(parts)


def _valves(sim, cases) -> str:
    q_max = sim.limits.resolved(sim.plant.params).flow_max
    over = [c for c in cases if left(c.limits["flow_max"])]
    within = [c for c in cases if not left(c.limits["flow_max"])]
    head = f"**Valve limit q_max = {q_max:.3g} m³/s.**"
    if not over:
        return f"{head} No controller commands beyond q_max."
    text = (
        f"{head} Commanding beyond q_max: "
        + ", ".join(
            f"`{c.name}` ({c.limits['flow_max']['time_outside']:.3g} s, first at "
            f"{c.limits['flow_max']['first_time']:.3g} s)"
            for c in over
        )
        + (
            "; the plant's valves saturate, so the plant gets at most q_max."
            if sim.plant.valve_saturation
            else "; the plant is simulated without valve saturation and gets the commanded flow."
        )
    )
    if within:
        text += f" Within q_max throughout: {_names(within)}."
    return text


def _limits_left(cases) -> str:
    keys = [k for k in cases[0].limits if k != "flow_max"]
    outside = {
        k: [c for c in cases if left(c.limits[k])]
        for k in keys
        if any(left(c.limits[k]) for c in cases)
    }
    clean = [c for c in cases if all(not left(c.limits[k]) for k in keys)]
    head = "**Limits left (limit monitor; the valve limit above).**"
    if not outside:
        return f"{head} Every controller stays within every state limit ({', '.join(keys)})."
    text = (
        f"{head} Outside: "
        + "; ".join(
            f"{k} — "
            + ", ".join(f"`{c.name}` ({c.limits[k]['time_outside']:.3g} s)" for c in group)
            for k, group in outside.items()
        )
        + "."
    )
    if clean:
        text += f" Within every state limit: {_names(clean)}."
    return text
