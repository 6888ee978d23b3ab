"""Benchmark: what one NMPC step costs per solver option, and what it buys, in closed loop.

Runs, in one run, on the machine it is run on, the closed loop of the paper's scenario (θ_ref
and K_joint_ref sines at 0.1 Hz, a 0.5 N m square-wave moment switching on at 5 s; the plant
is the simulator's CVODES model from the equilibrium at θ = π/2, K_joint = 50 N m/rad) once per
controller option:

    ipopt_d2        NMPC, IPOPT to convergence each step, on the default's transcription
                    (Radau degree 2, limits at the interval boundaries): the baseline
    default         the library default (`NmpcSettings()`): one Gauss-Newton SQP iteration a
                    sample on the stage-wise QP (`solver: rti_riccati`, ocp/riccati_rti.py:
                    the collocation states eliminated per interval, the Riccati interior point
                    of codegen/c/ocpqp.c), Radau degree 2, the steady step compiled
                    (codegen/compiled.py)
    position        the default with objective position (θ held on θ_d: the servo of before)
    python_step     the default with its whole step in Python (`compiled_step: false`: the
                    same graph evaluated by CasADi, the QP solver the same compiled C)
    sqp_rti         the default before rti_riccati: one sqpmethod iteration with qrqp and the
                    exact, eigen-clipped Hessian (compiled step); sqp_rti_python its Python step
    default_nojit   the default without JIT (and so without the compiled step)
    rti_2iter       sqp_rti with two SQP iterations per sample instead of one
    no_governor     the default without its reference governor (the stiffness reference is
                    tracked as given, also beyond the reachable range)
    rti_all_points  sqp_rti with limits at every collocation point, not only the boundaries
    rti_d1, rti_d3  the default at Radau degree 1 (implicit Euler) and 3
    ipopt_d3        IPOPT, degree 3 (the issue's reference OCP class)
    fatrop_d2       fatrop on the stage-wise layout, degree 2
    cond_row_qpoases, cond_row_daqp, cond_row_daqp_qpoases, cond_point_daqp
                    the condensed real-time iteration (`solver: rti_condensed`,
                    ocp/condensed.py): one Gauss-Newton SQP step condensed onto the 80 flows,
                    a dense QP with one slack per soft row over the horizon (row: 88
                    variables) or per row and point (point: 240), by qpOASES or DAQP (or
                    DAQP, and qpOASES for a QP DAQP does not solve)
    khz_20ms        the default at 1 kHz with a uniform horizon (20 intervals: 20 ms)
    khz_100ms       the default at 1 kHz, 20 intervals growing geometrically to 100 ms
                    (`horizon_duration: 0.1`); khz_100ms_sqp_rti the same with sqp_rti
    paper           the paper's controller (variant "paper", 1 ms): the non-NMPC reference line

Every NMPC runs at 5 ms with a horizon of 20 intervals and the estimated disturbance (momentum
observer, no preview). Per option:

* build time: constructing the controller object, which builds its solvers;
* reset time: ``controller.reset()``, which the simulator calls before the first step and does
  not time (the first plan solved to convergence, and for SQP-RTI the fast solver's first call);
  measured here through a thin wrapper, reported apart, in no step statistic;
* median / p90 / p99 / max wall time of a controller step (the simulator's ``controller_time``
  column), when the slowest step happened, and the steps longer than the sample time;
* real-time: p99 below the controller's sample time;
* the median step time relative to the baseline's (``ipopt_d2``), measured in the same run;
* mean solver iterations per step (``nmpc_iterations``; NMPC only) and fallbacks (failed steps,
  ``SimulationResult.failures``);
* RMS tracking errors of θ [rad] and K_joint [N m/rad] over the whole run;
* time outside the limits (``limit_report``), summed over every limit except ``flow_max`` (a
  commanded flow; the valves saturate it), overlapping limits counting twice; per limit in JSON.

Usage (from the repository root)::

    python benchmarks/nmpc_step.py                   # full run: 10 s of closed loop per option
    python benchmarks/nmpc_step.py --duration 20     # another duration
    python benchmarks/nmpc_step.py --json out.json   # also write every figure as JSON
    python benchmarks/nmpc_step.py --quick           # smoke test: 1 s (no disturbance step),
                                                     # ipopt_d2, default, rti_d1, paper

The solver plugins (IPOPT, qrqp, OSQP, CVODES) are loaded once first on a tiny problem, untimed,
so that loading them falls on no build time. Each figure comes from a single run; step times on
a loaded machine are noisy, so the load average before and after is printed and stored.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from rich.console import Console
from rich.table import Table

from bmvsa_ocp.control.nmpc import NmpcController, NmpcSettings
from bmvsa_ocp.control.paper import JointReference, PaperController
from bmvsa_ocp.sim.closed_loop import SimulationResult, simulate
from bmvsa_ocp.sim.monitor import limit_report
from bmvsa_ocp.sim.scenario import load_simulations
from common import environment, finish

ROOT = Path(__file__).resolve().parents[1]
NMPC_SAMPLE_TIME = 5e-3
PAPER_SAMPLE_TIME = 1e-3
HORIZON = 20
DURATION_FULL = 10.0
DURATION_QUICK = 1.0
BASELINE = "ipopt_d2"
UNCOUNTED_LIMITS = ("flow_max",)
#: the scenarios are the cases of this problem file (its plant, limits, signals, initial state)
PROBLEM = ROOT / "problems" / "nmpc_vs_paper.yaml"
SCENARIOS = ("paper", "stress", "robust")
#: option name → NmpcSettings fields over the library default (None: the paper's controller).
#: "default" is `NmpcSettings()` as shipped; the others change one or two things about it.
OPTIONS: dict[str, dict[str, Any] | None] = {
    "ipopt_d2": {"solver": "ipopt", "jit": False},
    "default": {},
    "position": {"objective": "position"},
    "python_step": {"compiled_step": False},
    "default_nojit": {"jit": False},
    "rti_2iter": {"solver": "sqp_rti", "sqp_iterations": 2},
    "no_governor": {"governor": False},
    "rti_all_points": {"solver": "sqp_rti", "path_points": "all"},
    "rti_d1": {"degree": 1},
    "rti_d3": {"degree": 3},
    "ipopt_d3": {"solver": "ipopt", "degree": 3, "jit": False},
    "fatrop_d2": {"solver": "fatrop", "jit": False},
    "cond_row_qpoases": {"solver": "rti_condensed", "qpsol": "qpoases", "condensed_slacks": "row"},
    "cond_row_daqp": {"solver": "rti_condensed", "qpsol": "daqp", "condensed_slacks": "row"},
    "cond_row_daqp_qpoases": {
        "solver": "rti_condensed",
        "qpsol": "daqp+qpoases",
        "condensed_slacks": "row",
    },
    "cond_point_daqp": {"solver": "rti_condensed", "qpsol": "daqp", "condensed_slacks": "point"},
    # 1 kHz: a uniform horizon of 20 samples (20 ms), and 20 intervals growing to 100 ms
    "khz_20ms": {"sample_time": 1e-3},
    "khz_100ms": {"sample_time": 1e-3, "horizon_duration": 0.1},
    "khz_100ms_sqp_rti": {"solver": "sqp_rti", "sample_time": 1e-3, "horizon_duration": 0.1},
    # the default before rti_riccati: sqpmethod with qrqp, exact Hessian (compiled step)
    "sqp_rti": {"solver": "sqp_rti"},
    "sqp_rti_python": {"solver": "sqp_rti", "compiled_step": False},
    "paper": None,
}
QUICK_OPTIONS = ("ipopt_d2", "default", "rti_d1", "paper")

console = Console()
if not console.is_terminal:  # piped or redirected: wide enough for the tables
    console = Console(width=160)


# --------------------------------------------------------------------------------- scenario
class Scenario:
    """One case of `PROBLEM`: its signals, plant, limits, sensors and initial state."""

    def __init__(self, case: str = "paper", problem: Path = PROBLEM) -> None:
        sims = {sim.name: sim for sim in load_simulations(problem)}
        if case not in sims:
            raise SystemExit(f"{problem} has no case {case!r}; it has {sorted(sims)}")
        self.case = case
        self.sim = sims[case]
        spec = self.sim.spec.scenario
        self.theta, self.stiffness, self.tau_ext = spec.theta_ref, spec.stiffness_ref, spec.tau_ext
        self.x_init = self.sim.x_init
        self.params = self.sim.model_params

    def joint_reference(self) -> JointReference:
        return JointReference(self.theta, self.stiffness)

    def reference(self, t: np.ndarray) -> np.ndarray:
        return self.sim.reference(t)


def nmpc_settings(fields: dict[str, Any]) -> NmpcSettings:
    base = {"sample_time": NMPC_SAMPLE_TIME, "horizon": HORIZON, "disturbance": "estimate"}
    return NmpcSettings(**{**base, **fields})


def build_controller(name: str, scenario: Scenario) -> NmpcController | PaperController:
    """The controller of option `name`, solvers built."""
    fields = OPTIONS[name]
    ref = scenario.joint_reference()
    if fields is None:
        return PaperController(
            ref, scenario.params, variant="paper", sample_time=PAPER_SAMPLE_TIME, name=name
        )
    # the scenario's load, as a simulation file's NMPC is told it
    settings = nmpc_settings({"moment_bound": scenario.sim.moment_bound(), **fields})
    return NmpcController(
        ref, scenario.params, scenario.sim.limits, settings, scenario.tau_ext, name
    )


def warm_up() -> float:
    """Load the solver plugins (IPOPT, qrqp, OSQP, CVODES) on a tiny problem, untimed."""
    t0 = time.perf_counter()
    x = ca.MX.sym("x")
    nlp = {"x": x, "f": (x - 1) ** 2, "g": x}
    quiet = {"print_time": False, "error_on_fail": False}
    ipopt = {"ipopt": {"print_level": 0, "sb": "yes"}}
    sqp = {"print_header": False, "print_iteration": False, "print_status": False}
    qp_opts = {
        "qrqp": {"print_iter": False, "print_header": False},
        "osqp": {"osqp": {"verbose": False}},
    }
    solvers = [ca.nlpsol("warm_ipopt", "ipopt", nlp, {**quiet, **ipopt})]
    for qp, opts in qp_opts.items():
        sqp_opts = {**quiet, **sqp, "qpsol": qp, "qpsol_options": opts}
        solvers.append(ca.nlpsol(f"warm_{qp}", "sqpmethod", nlp, sqp_opts))
    for solver in solvers:
        solver(x0=0.0, lbg=-2.0, ubg=2.0)
    ca.integrator("warm_cvodes", "cvodes", {"x": x, "ode": -x}, 0.0, 1e-3)(x0=1.0)
    return time.perf_counter() - t0


# ------------------------------------------------------------------------------------- runs
class TimedReset:
    """The controller, with the wall time of its `reset` (the first converged solve and the
    fast solver's first call, before the loop) measured, and the CPU time of this thread in
    every `step` (`time.thread_time`: what the step costs, whatever else runs on the machine);
    everything else is passed through."""

    def __init__(self, controller: NmpcController | PaperController) -> None:
        self._controller = controller
        self.reset_time = 0.0
        self.step_cpu: list[float] = []

    def step(self, measurement: Any) -> Any:
        t0 = time.thread_time()
        out = self._controller.step(measurement)
        self.step_cpu.append(time.thread_time() - t0)
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)

    def reset(self, measurement: Any) -> None:
        t0 = time.perf_counter()
        self._controller.reset(measurement)
        self.reset_time = time.perf_counter() - t0


def timed_run(build: Callable[[], Any], scenario: Scenario, duration: float, label: str) -> dict:
    """Build a controller with `build()` (timed), run the closed loop of `scenario` with its
    reset timed apart, and reduce the log to the figures every benchmark reports."""
    t0 = time.perf_counter()
    controller = build()
    build_time = time.perf_counter() - t0
    timed = TimedReset(controller)
    sim = scenario.sim
    result = simulate(
        timed,
        sim.plant,
        scenario.x_init,
        duration,
        scenario.tau_ext,
        scenario.reference,
        sim.limits,
        sim.sensors,
    )
    figures = {
        "sample_time": controller.sample_time,
        "build_time": build_time,
        "reset_time": timed.reset_time,
        "loop_wall_time": result.wall_time,
        "stopped": result.slack,
        **summarize(result, scenario),
        "step_cpu": step_stats(np.asarray(timed.step_cpu)),
        "step_cpu_all": timed.step_cpu,
        # steps that ran as one call of the compiled step (NMPC, `compiled_step`)
        "compiled_steps": getattr(controller, "compiled_steps", None),
    }
    console.log(
        f"{label}: compiled steps {figures['compiled_steps']}, "
        f"build {build_time:.2f} s, reset {timed.reset_time:.2f} s, "
        f"loop {result.wall_time:.2f} s, median step {1e3 * figures['step_time']['median']:.2f} ms"
        f" (CPU {1e3 * figures['step_cpu']['median']:.2f} ms, p99 "
        f"{1e3 * figures['step_cpu']['p99']:.2f} ms)"
    )
    return figures


def run_option(name: str, scenario: Scenario, duration: float) -> dict[str, Any]:
    """Build the controller of option `name` (timed), run the closed loop, reduce the log."""
    figures = timed_run(lambda: build_controller(name, scenario), scenario, duration, name)
    return {"option": name, "settings": OPTIONS[name] or {"variant": "paper"}, **figures}


def summarize(result: SimulationResult, scenario: Scenario) -> dict[str, Any]:
    """Step-time statistics, iterations, fallbacks, tracking and limits of one run."""
    table = result.table
    limits = limit_report(table, scenario.sim.limits, scenario.sim.plant.params)
    counted = {k: v["time_outside"] for k, v in limits.items() if k not in UNCOUNTED_LIMITS}
    p99 = float(np.percentile(table["controller_time"], 99))
    return {
        "steps": len(table["controller_time"]),
        "step_time": step_stats(table["controller_time"]),
        "real_time": p99 < result.sample_time,
        "overruns": int(np.sum(table["controller_time"] > result.sample_time)),
        "slowest_step": slowest_step(table),
        "mean_iterations": mean_iterations(table),
        "fallbacks": result.failures,
        "theta_rms": rms(table["theta"], table["theta_ref"]),
        "K_joint_rms": rms(table["K_joint"], table["K_joint_ref"]),
        "time_outside_limits": sum(counted.values()),
        "time_outside_by_limit": counted,
        "limit_report": limits,
    }


def step_stats(times: np.ndarray) -> dict[str, float]:
    """Median, p90, p99, max and mean of the per-step wall times [s]."""
    p50, p90, p99 = np.percentile(times, [50, 90, 99])
    return {
        "median": float(p50),
        "p90": float(p90),
        "p99": float(p99),
        "max": float(np.max(times)),
        "mean": float(np.mean(times)),
    }


def slowest_step(table: dict[str, np.ndarray]) -> dict[str, Any]:
    """When the slowest step happened, how long it took and its iterations (NMPC)."""
    k = int(np.argmax(table["controller_time"]))
    its = table.get("nmpc_iterations")
    return {
        "index": k,
        "t": float(table["t"][k]),
        "time": float(table["controller_time"][k]),
        "iterations": None if its is None else float(its[k]),
        "failed": bool(table["controller_failed"][k]),
    }


def mean_iterations(table: dict[str, np.ndarray]) -> float | None:
    """Mean solver iterations per step (NMPC only: the `nmpc_iterations` column)."""
    its = table.get("nmpc_iterations")
    if its is None or not np.isfinite(its).any():
        return None
    return float(np.nanmean(its))


def rms(value: np.ndarray, reference: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(value) - np.asarray(reference)) ** 2)))


def add_ratios(runs: list[dict[str, Any]]) -> None:
    """Median step time over the baseline's (`BASELINE`, same run), when it was run."""
    base = next((r for r in runs if r["option"] == BASELINE), None)
    for r in runs:
        ratio = None
        if base is not None and base["step_time"]["median"] > 0:
            ratio = r["step_time"]["median"] / base["step_time"]["median"]
        r["median_ratio_to_baseline"] = ratio


# ---------------------------------------------------------------------------------- helpers
def _f(value: float | None, fmt: str = ".3f") -> str:
    return "—" if value is None else format(value, fmt)


def _ms(seconds: float) -> str:
    return f"{1e3 * seconds:.2f}"


# ---------------------------------------------------------------------------------- printing
def print_timing(runs: list[dict[str, Any]], duration: float, scenario: str) -> None:
    title = f"Controller step wall time (ms), {scenario} scenario, {duration:g} s closed loop"
    table = Table(title=title)
    cols = ("option", "Ts", "build (s)", "reset (s)", "median", "p90", "p99", "max")
    cols += ("max at t (s)", "overruns", "real-time", f"÷ {BASELINE}", "iters/step")
    for col in cols:
        table.add_column(col, justify="left" if col == "option" else "right")
    for r in runs:
        s = r["step_time"]
        rt = "[green]yes[/green]" if r["real_time"] else "[red]no[/red]"
        table.add_row(
            r["option"],
            _ms(r["sample_time"]),
            _f(r["build_time"], ".2f"),
            _f(r["reset_time"], ".2f"),
            _ms(s["median"]),
            _ms(s["p90"]),
            _ms(s["p99"]),
            _ms(s["max"]),
            _f(r["slowest_step"]["t"], ".3f"),
            f"{r['overruns']}/{r['steps']}",
            rt,
            _f(r["median_ratio_to_baseline"], ".3g"),
            _f(r["mean_iterations"], ".2f"),
        )
    console.print(table)
    console.print(
        "reset: the untimed controller.reset() before the loop (first converged solve)\n"
        "overruns: steps longer than the sample time Ts; real-time: p99 < Ts\n"
        f"÷ {BASELINE}: median step time over {BASELINE}'s (same run)\n"
    )


def print_cpu(runs: list[dict[str, Any]], rounds: int) -> None:
    """The CPU time of a step (this thread's, `time.thread_time`), pooled over the rounds."""
    table = Table(title=f"Controller step CPU time (ms), pooled over {rounds} interleaved round(s)")
    for col in ("option", "median", "p90", "p99", "max", "> Ts"):
        table.add_column(col, justify="left" if col == "option" else "right")
    for name in dict.fromkeys(r["option"] for r in runs):
        cpu = np.concatenate([r["step_cpu_all"] for r in runs if r["option"] == name])
        st = step_stats(cpu)
        ts = next(r["sample_time"] for r in runs if r["option"] == name)
        table.add_row(
            name, *(_ms(st[k]) for k in ("median", "p90", "p99", "max")), str(int(np.sum(cpu > ts)))
        )
    console.print(table)


def print_compiled_ratio(runs: list[dict[str, Any]]) -> None:
    """default's median step CPU time over python_step's (the compiled step against the
    Python step, pooled over the rounds of this run), when both were run."""
    cpu = {
        name: np.concatenate([r["step_cpu_all"] for r in runs if r["option"] == name])
        for name in ("default", "python_step")
        if any(r["option"] == name for r in runs)
    }
    if len(cpu) == 2:
        ratio = np.median(cpu["default"]) / np.median(cpu["python_step"])
        console.print(f"compiled step ÷ Python step (median CPU time): {ratio:.3f}\n")


def print_quality(runs: list[dict[str, Any]]) -> None:
    table = Table(title="Closed-loop quality: tracking RMS, fallbacks, time outside limits")
    cols = ("option", "fallbacks", "θ RMS (rad)", "K_joint RMS (N m/rad)", "outside (s)")
    for col in (*cols, "limits left (s)"):
        table.add_column(col, justify="left" if col in ("option", "limits left (s)") else "right")
    for r in runs:
        fb = str(r["fallbacks"]) if not r["fallbacks"] else f"[red]{r['fallbacks']}[/red]"
        left = {k: v for k, v in r["time_outside_by_limit"].items() if v > 0}
        table.add_row(
            r["option"],
            fb,
            _f(r["theta_rms"], ".3g"),
            _f(r["K_joint_rms"], ".3g"),
            _f(r["time_outside_limits"], ".3f"),
            ", ".join(f"{k} {v:.3f}" for k, v in left.items()) or "none",
        )
    console.print(table)
    console.print(
        f"outside (s): time outside, summed over the limits except {', '.join(UNCOUNTED_LIMITS)} "
        "(overlaps count twice)\n"
    )


# -------------------------------------------------------------------------------------- main
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help=f"closed-loop seconds (default {DURATION_FULL:g})",
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="write all figures as JSON")
    parser.add_argument(
        "--scenario",
        default="paper",
        help=f"case of the problem file (default paper; of {PROBLEM.relative_to(ROOT)}: "
        f"{', '.join(SCENARIOS)})",
    )
    parser.add_argument(
        "--problem",
        type=Path,
        default=PROBLEM,
        help=f"the problem file whose case is run (default {PROBLEM.relative_to(ROOT)})",
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="run the options this many times, interleaved (CPU times pooled; default 1)",
    )
    parser.add_argument(
        "--options", nargs="+", choices=tuple(OPTIONS), metavar="NAME", help="run only these"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke test: {DURATION_QUICK:g} s, options {', '.join(QUICK_OPTIONS)}",
    )
    args = parser.parse_args(argv)
    if args.duration is not None and args.duration <= 0:
        parser.error("--duration must be positive")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    duration = args.duration or (DURATION_QUICK if args.quick else DURATION_FULL)
    options = args.options or (QUICK_OPTIONS if args.quick else tuple(OPTIONS))
    out: dict[str, Any] = {
        "quick": args.quick,
        "duration": duration,
        "scenario": args.scenario,
        "horizon": HORIZON,
        "environment": environment(),
    }
    t0 = time.perf_counter()
    out["environment"]["warm_up_time"] = warm_up()
    scenario = Scenario(args.scenario, args.problem)
    out["problem"] = str(args.problem)
    runs = [run_option(name, scenario, duration) for _ in range(args.rounds) for name in options]
    add_ratios(runs)
    out["runs"] = runs
    print_timing(runs, duration, args.scenario)
    print_cpu(runs, args.rounds)
    print_compiled_ratio(runs)
    print_quality(runs)
    finish(out, t0, args.json, console)
    return 0


if __name__ == "__main__":
    sys.exit(main())
