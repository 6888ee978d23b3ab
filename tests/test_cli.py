"""The command line's own output: `validate` prints one plain line per file, and `simulate`
shows a progress bar with an ETA on a terminal, as `solve` and `study` do."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import pytest
import yaml
from rich.console import Console

from bmvsa_ocp import cli
from bmvsa_ocp.sim.runner import run_simulation
from bmvsa_ocp.sim.scenario import load_simulations

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


@pytest.mark.parametrize(
    ("name", "line"),
    [
        ("point_to_point_example.yaml", "valid, 1 case(s) of kind point_to_point"),
        ("paper_lugo2019.yaml", "valid simulation, 1 case(s), 3 controller(s)"),
    ],
)
def test_validate_prints_one_plain_line_ending_with_a_newline(tmp_path, capsys, name, line):
    """The file name as it is (brackets are not markup), on one line however long (no wrapping
    at the console's width), and the line ends with a newline."""
    folder = tmp_path / "[draft]" / ("a_long_folder_name_" * 8)
    folder.mkdir(parents=True)
    path = folder / name
    shutil.copy(PROBLEMS / name, path)
    assert cli.main(["validate", str(path)]) == cli.EXIT_OK
    assert capsys.readouterr().out == f"{path}: {line}\n"


def _short_paper_file(tmp_path: Path, **scenario) -> Path:
    """The paper's scenario for a few samples, two of its controllers."""
    doc = yaml.safe_load((PROBLEMS / "paper_lugo2019.yaml").read_text())
    doc["scenario"].update({"duration": 0.05, **scenario})
    doc["controllers"] = doc["controllers"][:2]
    doc["output"] = {"plots": False}
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_simulate_shows_a_progress_bar_with_an_eta_on_a_terminal(tmp_path):
    path = _short_paper_file(tmp_path)
    args = cli._parser().parse_args(["simulate", str(path), "--out", str(tmp_path / "out")])
    err = Console(file=io.StringIO(), force_terminal=True, width=120)
    out = Console(file=io.StringIO())
    assert cli._cmd_simulate(args, out, err) == cli.EXIT_OK
    shown = err.file.getvalue()
    assert "ETA" in shown
    assert "0.1/0.1 s simulated" in shown  # 2 controllers × 0.05 s, all of it done
    assert "paper_lugo2019" in shown  # the bar's description: the simulation's name


def test_simulate_shows_no_bar_in_a_log(tmp_path):
    path = _short_paper_file(tmp_path)
    args = cli._parser().parse_args(["simulate", str(path), "--out", str(tmp_path / "out")])
    err = Console(file=io.StringIO(), force_terminal=False)
    assert cli._cmd_simulate(args, Console(file=io.StringIO()), err) == cli.EXIT_OK
    assert "ETA" not in err.file.getvalue()


def test_progress_counts_every_scenario_second_also_of_a_run_that_stops(tmp_path):
    """A 0.5 N m step at 0.025 s slackens the paper controller's cable and its run stops there
    (`cable_slack: stop`); the progress still reaches duration × controllers."""
    step = {"type": "step", "time": 0.025, "before": 0.0, "after": 0.5}
    path = _short_paper_file(tmp_path, tau_ext=step)
    doc = yaml.safe_load(path.read_text())
    doc["plant"]["cable_slack"] = "stop"
    path.write_text(yaml.safe_dump(doc))
    (sim,) = load_simulations(path)
    told: list[float] = []
    cases = run_simulation(
        sim, tmp_path / "out", plots=False, log=lambda _: None, progress=told.append
    )
    assert any(c.result.slack is not None for c in cases), "no run stopped: the test is void"
    assert sum(told) == pytest.approx(0.05 * len(cases), abs=1e-9)
    assert all(seconds >= 0 for seconds in told)
