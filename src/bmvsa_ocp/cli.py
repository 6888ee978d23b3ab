"""`bmvsa-ocp`: the command line. It only wires the library together.

    bmvsa-ocp solve FILE [--out DIR] [--no-plots] [--cold]   solve a problem file (or batch)
    bmvsa-ocp validate FILE                                  check a problem file, solve nothing
    bmvsa-ocp info FILE [--json]                             the model card of an input file
    bmvsa-ocp simulate FILE [--out DIR] [--no-plots] [--duration S]  closed-loop simulation file
    bmvsa-ocp study FILE [--out DIR] [--executor process|serial|dask] [--workers N]
                    [--scheduler tcp://HOST:PORT]
    bmvsa-ocp codegen FILE --controller NAME [--out DIR] [--case NAME] [--duration S]
                                                  C code of an NMPC controller's step

Exit codes: 0 every case is a valid reference; 1 at least one case failed, violated a limit
or could not be verified (all cases are still written, marked); 2 bad input (nothing written);
130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from bmvsa_ocp import __version__

EXIT_OK, EXIT_FAILED_CASES, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bmvsa-ocp",
        description="Optimal control of a cable-driven joint with two biphasic-media VSAs.",
    )
    parser.add_argument("--version", action="version", version=f"bmvsa-ocp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    solve = sub.add_parser("solve", help="solve every case of a problem file, write tables")
    solve.add_argument("file", type=Path, help="problem file (YAML)")
    solve.add_argument(
        "--out", type=Path, default=None, help="output directory (default: results/<problem name>/)"
    )
    solve.add_argument("--no-plots", action="store_true", help="write tables only")
    solve.add_argument(
        "--cold", action="store_true", help="no warm starts between neighbouring cases"
    )
    solve.add_argument("--quiet", action="store_true", help="no summary table on the terminal")
    _force_option(solve)
    study = sub.add_parser("study", help="run a design study (HPA sizing)")
    study.add_argument("file", type=Path, help="study file (YAML)")
    study.add_argument("--out", type=Path, default=None, help="default: results/<name>/")
    study.add_argument(
        "--executor",
        choices=("process", "serial", "dask"),
        default="process",
        help="local process pool (default, all cores), serial, or a Dask cluster",
    )
    study.add_argument(
        "--scheduler",
        default=None,
        help="tcp://HOST:PORT of an existing Dask cluster (default: start a local one)",
    )
    study.add_argument("--workers", type=int, default=None, help="process-pool size")
    _force_option(study)
    validate = sub.add_parser("validate", help="check a problem file without solving")
    validate.add_argument("file", type=Path)
    info = sub.add_parser("info", help="the model card of an input file (solves nothing)")
    info.add_argument("file", type=Path, help="problem, simulation or study file (YAML)")
    info.add_argument("--json", action="store_true", help="the card as JSON")
    simulate = sub.add_parser("simulate", help="run a closed-loop simulation file")
    simulate.add_argument("file", type=Path, help="simulation file (YAML)")
    simulate.add_argument(
        "--out", type=Path, default=None, help="output directory (default: results/<name>/)"
    )
    simulate.add_argument("--no-plots", action="store_true", help="tables only, no report")
    simulate.add_argument(
        "--duration",
        type=float,
        default=None,
        help="run every case for this many seconds instead of its scenario.duration",
    )
    _force_option(simulate)
    codegen = sub.add_parser(
        "codegen", help="C code of an NMPC controller's step, with a Makefile and a replay"
    )
    codegen.add_argument("file", type=Path, help="simulation file (YAML)")
    codegen.add_argument("--controller", required=True, help="name of an nmpc controller")
    codegen.add_argument(
        "--out", type=Path, default=None, help="output directory (default: codegen/<controller>/)"
    )
    codegen.add_argument("--case", default=None, help="the file's case (default: its first)")
    codegen.add_argument(
        "--duration",
        type=float,
        default=None,
        help="length of the example log [s] (default 2)",
    )
    _force_option(codegen)
    return parser


def _force_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into --out even if it is not a bmvsa-ocp output folder (it is replaced)",
    )


def _fmt(scale: float, spec: str):
    """A cell formatter: value × scale in `spec`, '-' for an empty cell."""
    return lambda v: "-" if v is None else format(scale * v, spec)


#: What `solve`'s table shows of a case's figures, per kind: (header, summary column, format).
_FIGURE_COLUMNS = {
    "max_velocity": (
        ("release [rad/s]", "release_speed", _fmt(1, ".4g")),
        ("vs constant", "release_speed_vs_constant", _fmt(1, ".4f")),
    ),
    "phases": (("release [rad/s]", "release_speed", _fmt(1, ".4g")),),
    "periodic": (
        ("θ RMS [rad]", "theta_rms_error", _fmt(1, ".3g")),
        ("oil/cycle [mL]", "oil_moved", _fmt(1e6, ".4g")),
        ("oil saving [%]", "oil_saving_vs_constant", _fmt(100, ".3g")),
    ),
}
_STIFFNESS_MISS = (("K miss [%]", "stiffness_max_rel_error", _fmt(100, ".3g")),)


def _summary_table(report) -> Table:
    table = Table(title=f"{len(report.rows)} cases, {report.wall_time:.1f} s")
    codesign = any("design_hpa_volume" in row for row in report.rows)
    kind = report.results[0].ocp.kind.kind if report.results else ""
    figures = _FIGURE_COLUMNS.get(kind, _STIFFNESS_MISS)
    for col in (
        "case",
        "status",
        *(("v0 [L]", "P0 [MPa]", "S [cm²]", "r [mm]") if codesign else ()),
        *(header for header, _, _ in figures),
        "gas margin/v0",
        "peak |q|/q_max",
        "T_min [N]",
        "active limits",
        "intervals",
        "solve [s]",
    ):
        table.add_column(col)
    for row, result in zip(report.rows, report.results, strict=True):
        record = result.refinement.as_dict() if result.refinement is not None else None
        grid = (
            "→".join(str(n) for n in record["intervals"])  # the rounds of mesh refinement
            if record is not None and record["rounds"]
            else str(row["intervals"])
        )
        style = None if row["valid"] else "red"
        design = (
            (
                f"{1e3 * row['design_hpa_volume']:.5g}",
                f"{1e-6 * row['design_precharge_pressure']:.4g}",
                f"{1e4 * row['design_piston_area']:.4g}",
                f"{1e3 * row['design_pulley_radius']:.4g}",
            )
            if codesign
            else ()
        )
        table.add_row(
            row["case"],
            row["status"],
            *design,
            *(show(row.get(column)) for _, column, show in figures),
            f"{row['gas_volume_margin_rel']:.3g}",
            f"{row['flow_peak_ratio']:.2f}",
            f"{row['tension_min']:.2f}",
            ",".join(row["active_limits"]) or "-",
            grid,
            f"{row['solve_time']:.2f}",
            style=style,
        )
    return table


def _say(out: Console, text: str) -> None:
    """One line as it is, ending with a newline: no markup read from file names, no colours,
    no wrapping at the terminal's width."""
    out.print(text, markup=False, highlight=False, soft_wrap=True)


def _print_error(err: Console, exc: Exception) -> None:
    """One line naming the file, the key path and what was expected (no markup from input)."""
    err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)


def _load(file: Path, err: Console):
    from bmvsa_ocp.spec import SpecError, load

    try:
        return load(file)
    except SpecError as exc:
        _print_error(err, exc)
        return None


def _cmd_solve(args, out: Console, err: Console) -> int:
    from bmvsa_ocp.runner import run_batch

    batch = _load(args.file, err)
    if batch is None:
        return EXIT_BAD_INPUT
    out_dir = args.out or Path("results") / batch.name
    plots = batch.spec.output.plots and not args.no_plots
    report = run_batch(
        batch, out_dir, plots=plots, console=err, warm_start=not args.cold, force=args.force
    )
    if not args.quiet:
        out.print(_summary_table(report))
    out.print(f"wrote {len(report.rows)} case(s) and summary.csv to {out_dir}")
    if report.failures:
        err.print(
            f"[bold red]{len(report.failures)} case(s) are not valid references:[/] "
            + ", ".join(report.failures)
        )
        return EXIT_FAILED_CASES
    return EXIT_OK


def _cmd_simulate(args, out: Console, err: Console) -> int:
    from bmvsa_ocp.export import atomic_directory
    from bmvsa_ocp.provenance import check_output_folder
    from bmvsa_ocp.runner import progress_bar
    from bmvsa_ocp.sim.runner import (
        comparison_rows,
        run_simulation,
        write_case_tables,
        write_comparison,
    )
    from bmvsa_ocp.sim.scenario import load_simulations
    from bmvsa_ocp.spec import SpecError

    try:
        sims = load_simulations(args.file, args.duration)
    except SpecError as exc:
        _print_error(err, exc)
        return EXIT_BAD_INPUT
    out_dir = args.out or Path("results") / (sims[0].spec.name or args.file.stem)
    check_output_folder(out_dir, args.force)
    results = []
    # the bar counts simulated seconds: every controller of every case runs the scenario
    total = sum(s.spec.scenario.duration * len(s.spec.controllers) for s in sims)
    bar = progress_bar(err, counter="{task.completed:.1f}/{task.total:.1f} s simulated")
    # replaced as a whole when every run is written
    with atomic_directory(out_dir) as tmp, bar:
        task = bar.add_task(sims[0].spec.name or args.file.stem, total=total)
        for sim in sims:
            sim_dir = tmp if len(sims) == 1 else tmp / sim.name
            plots = sim.spec.output.plots and not args.no_plots
            cases = run_simulation(
                sim,
                sim_dir,
                plots=plots,
                log=lambda msg: err.print(msg),
                progress=lambda seconds: bar.advance(task, seconds),
            )
            results.append((sim.name, cases))
        rows = comparison_rows(results)
        write_comparison(tmp, rows)
        write_case_tables(tmp, sims, rows)
        if len(sims) > 1 and not args.no_plots and sims[0].spec.output.plots:
            from bmvsa_ocp.sim.case_plots import plot_case_matrix

            plot_case_matrix(rows, tmp / "cases.png")
    out.print(f"wrote {len(rows)} closed-loop run(s) and comparison.csv to {out_dir}")
    bad = [f"{s}/{c.name}" for s, cases in results for c in cases if not c.verified]
    if bad:
        err.print("[bold red]re-simulation disagrees for:[/] " + ", ".join(bad))
        return EXIT_FAILED_CASES
    return EXIT_OK


def _cmd_study(args, out: Console, err: Console) -> int:
    from bmvsa_ocp.spec import SpecError
    from bmvsa_ocp.studies.study import load_study, run_study

    try:
        spec, _ = load_study(args.file)
    except SpecError as exc:
        _print_error(err, exc)
        return EXIT_BAD_INPUT
    out_dir = args.out or Path("results") / (spec.name or args.file.stem)
    results = run_study(
        args.file,
        out_dir,
        args.executor,
        args.workers,
        log=err.print,
        scheduler=args.scheduler,
        force=args.force,
    )
    failed = [r for r in results if r["status"] != "ok"]
    out.print(f"wrote {len(results)} design(s), summary.csv and plots to {out_dir}")
    if failed:
        err.print(f"[bold red]{len(failed)} design(s) failed[/]")
        return EXIT_FAILED_CASES
    return EXIT_OK


def _cmd_codegen(args, out: Console, err: Console) -> int:
    from bmvsa_ocp.codegen.emit import DEFAULT_DURATION, generate
    from bmvsa_ocp.provenance import check_output_folder
    from bmvsa_ocp.spec import SpecError

    out_dir = args.out or Path("codegen") / args.controller
    check_output_folder(out_dir, args.force)
    duration = DEFAULT_DURATION if args.duration is None else args.duration
    try:
        summary = generate(args.file, args.controller, out_dir, args.case, duration)
    except SpecError as exc:
        _print_error(err, exc)
        return EXIT_BAD_INPUT
    except ValueError as exc:
        _print_error(err, exc)
        return EXIT_BAD_INPUT
    _say(
        out,
        f"wrote the C step of {summary['controller']} and a {summary['rows']}-row log to "
        f"{out_dir} (the step in Python vs the live controller: max |Δq|/q_max "
        f"{summary['python_step_vs_live_max_rel_error']:.2e}); build: make -C {out_dir}, "
        f"run: (cd {out_dir} && ./replay log.csv)",
    )
    return EXIT_OK


def _cmd_validate(args, out: Console, err: Console) -> int:
    """Problem, simulation (a `scenario` section) and study files (a `designs` section)."""
    from bmvsa_ocp.sim.scenario import load_simulations
    from bmvsa_ocp.spec import SpecError, _read_yaml
    from bmvsa_ocp.studies.study import load_study

    try:
        raw = _read_yaml(args.file)
        if "designs" in raw:
            _, designs = load_study(args.file)
            _say(out, f"{args.file}: valid study, {len(designs)} design(s)")
            return EXIT_OK
        if "scenario" in raw:
            sims = load_simulations(args.file)
            n = len(sims[0].spec.controllers)
            _say(out, f"{args.file}: valid simulation, {len(sims)} case(s), {n} controller(s)")
            return EXIT_OK
    except SpecError as exc:
        _print_error(err, exc)
        return EXIT_BAD_INPUT
    batch = _load(args.file, err)
    if batch is None:
        return EXIT_BAD_INPUT
    cd = batch.spec.codesign
    design = f", co-design of {' and '.join(cd.names)}" if cd is not None else ""
    kind = batch.spec.problem.kind
    _say(out, f"{args.file}: valid, {len(batch.cases)} case(s) of kind {kind}{design}")
    return EXIT_OK


def _cmd_info(args, out: Console, err: Console) -> int:
    """States, inputs, parameters, limits, stiffness range and frequencies of a file."""
    import json

    from bmvsa_ocp.export import json_safe
    from bmvsa_ocp.info import model_card
    from bmvsa_ocp.spec import SpecError

    try:
        card = model_card(args.file)
    except SpecError as exc:
        _print_error(err, exc)
        return EXIT_BAD_INPUT
    if args.json:
        print(json.dumps(json_safe(card), indent=2))
        return EXIT_OK

    def say(text: str) -> None:
        out.print(text, markup=False, highlight=False)

    k, f = card["stiffness_range"], card["natural_frequency"]
    say(f"{args.file}: {card['kind']}")
    say(f"  states  {', '.join(f'{n} [{u}]' for n, u in card['states'].items())}")
    say(f"  inputs  {', '.join(f'{n} [{u}]' for n, u in card['inputs'].items())}")
    say(f"  stiffness range {k['min']:.4g} … {k['max']:.4g} N m/rad")
    say(f"  natural frequency {f['min']:.3g} … {f['max']:.3g} Hz (passive joint)")
    for name, what in card["components"].items():
        say(f"  {name:8s} {what}")
    for case, faults in card.get("faults", {}).items():
        say(f"  faults  {case}: " + "; ".join(faults))
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `bmvsa-ocp` console script."""
    args = _parser().parse_args(argv)
    out, err = Console(width=None if sys.stdout.isatty() else 150), Console(stderr=True)
    commands = {
        "solve": _cmd_solve,
        "validate": _cmd_validate,
        "info": _cmd_info,
        "simulate": _cmd_simulate,
        "study": _cmd_study,
        "codegen": _cmd_codegen,
    }
    from bmvsa_ocp.provenance import OutputFolderError

    try:
        return commands[args.command](args, out, err)
    except OutputFolderError as exc:
        _print_error(err, exc)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        left = {
            "study": "the designs completed so far are kept, a re-run resumes from them",
        }.get(args.command, "the output folder is left as it was before the run")
        err.print(f"interrupted; {left}")
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
