"""The gas's heat exchange as a design field (issue 14, item 4): τ_th of `gas_law: thermal`
swept in a design study; the polytropic exponent refused as a design field (no input-file gas
law reads it), with a message saying what to vary instead
(docs/physics.md#the-gas-as-a-design-choice).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.models.components import thermal
from bmvsa_ocp.runner import run_batch
from bmvsa_ocp.spec import SpecError, load
from bmvsa_ocp.studies.fields import DESIGN_FIELDS, DESIGN_UNITS
from bmvsa_ocp.studies.study import design_id, load_study, run_study

#: A loaded quarter-turn move holding 30 N m/rad, on a 20 ms grid (quick).
MOVE = {
    "kind": "point_to_point",
    "duration": 0.6,
    "theta_start": float(np.pi / 2),
    "theta_end": float(3 * np.pi / 4),
    "stiffness": 30.0,
    "stiffness_tolerance": 0.01,
    "tau_ext": 0.3,
    "weights": {"stiffness": 10.0, "flow": 1e-3},
}
#: τ_th [s] from much faster than the move (nearly isothermal) to much slower (nearly adiabatic).
TIME_CONSTANTS = [0.03, 0.3, 3.0]


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _task(folder: Path, gas_law: str = "thermal") -> Path:
    """The task file: MOVE with a gas with heat transfer (τ_th 1 s, which the study replaces)
    or an isothermal one."""
    model = {"gas_law": "thermal", "thermal_time_constant": 1.0} if gas_law == "thermal" else {}
    data = {
        "name": "move",
        "model": model,
        "limits": {"flow_max": 3.3333333e-5},
        "transcription": {"step": 0.02},
        "problem": MOVE,
    }
    return _write(folder / f"task_{gas_law}.yaml", data)


def _study(folder: Path, designs: dict, task: str | None = "thermal") -> Path:
    data = {"name": "tau_study", "designs": designs}
    if task is not None:
        data["task"] = {"file": _task(folder, task).name}
    return _write(folder / "study.yaml", data)


def test_every_design_field_has_its_unit_and_the_exponent_is_none():
    assert set(DESIGN_FIELDS) == set(DESIGN_UNITS)
    assert DESIGN_UNITS["thermal_time_constant"] == "s"
    assert "polytropic_exponent" not in DESIGN_FIELDS


def test_a_sweep_of_the_thermal_time_constant_moves_the_task_not_the_static_figures(tmp_path):
    """Each design's task is solved with its own τ_th (its exported case says so); the static
    figures are those of the gas at rest, at wall temperature, so they do not depend on τ_th;
    the slower the exchange, the more the motion heats and cools the gas: the largest gas
    temperature excursion from the wall's grows with τ_th."""
    path = _study(tmp_path, {"sweep": {"thermal_time_constant": TIME_CONSTANTS}})
    out = tmp_path / "out"
    results = run_study(path, out, executor="serial", log=lambda *_: None)
    assert [r["status"] for r in results] == ["ok"] * len(TIME_CONSTANTS), results
    with open(out / "summary.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [float(r["thermal_time_constant"]) for r in rows] == TIME_CONSTANTS
    assert all(r["task_feasible"] == "True" for r in rows), rows
    for column in ("joint_stiffness_min", "joint_stiffness_max", "pressure_peak"):
        assert len({r[column] for r in rows}) == 1, column
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["units"]["thermal_time_constant"] == "s"
    excursion = []
    for row, tau in zip(rows, TIME_CONSTANTS, strict=True):
        (case,) = [d for d in (out / "designs" / row["design"]).iterdir() if d.is_dir()]
        case_meta = json.loads((case / "metadata.json").read_text())
        assert case_meta["components"]["thermal_time_constant"] == tau
        with open(case / "trajectory.csv", newline="") as handle:
            traj = list(csv.DictReader(handle))
        excursion.append(
            max(
                abs(float(t[f"Tg{k}"]) - thermal.WALL_TEMPERATURE)
                for t in traj
                for k in ("11", "12", "21", "22")
            )
        )
    assert np.all(np.diff(excursion) > 0), excursion
    assert excursion[0] > 0, excursion
    # the same task file with that τ_th in its own model section: the same solve
    middle = rows[1]
    data = yaml.safe_load((tmp_path / "task_thermal.yaml").read_text())
    data["model"]["thermal_time_constant"] = TIME_CONSTANTS[1]
    task = _write(tmp_path / "task_middle.yaml", data)
    (direct,) = run_batch(load(task), tmp_path / "direct", plots=False).results
    for column, metric in (
        ("task_oil_moved", "oil_moved"),
        ("task_pressure_peak", "pressure_peak"),
    ):
        assert float(middle[column]) == pytest.approx(direct.metrics[metric], rel=1e-5), column


def _error(path: Path) -> SpecError:
    """The SpecError that loading the study (or the problem) file raises; the CLI exits with
    bad input and writes nothing."""
    loader = load_study if path.name == "study.yaml" else load
    with pytest.raises(SpecError) as info:
        loader(path)
    out = path.parent / "out"
    command = "study" if path.name == "study.yaml" else "solve"
    assert cli.main([command, str(path), "--out", str(out)]) == cli.EXIT_BAD_INPUT
    assert not out.exists()
    assert info.value.file == str(path)
    return info.value


@pytest.mark.parametrize(
    ("designs", "task", "where", "says"),
    [
        (
            {"sweep": {"polytropic_exponent": [1.0, 1.3]}},
            "thermal",
            "designs.sweep.polytropic_exponent",
            "vary thermal_time_constant",
        ),
        (
            {
                "search": {
                    "ranges": {"polytropic_exponent": {"min": 1.0, "max": 1.4}},
                    "objectives": {"task_oil_moved": "min"},
                }
            },
            "thermal",
            "designs.search.ranges.polytropic_exponent",
            "no gas law of an input file uses it",
        ),
        (
            {"sweep": {"thermal_time_constant": [1.0, -0.5]}},
            "thermal",
            "designs.sweep",
            "positive values",
        ),
        (
            {"sweep": {"thermal_time_constant": ["fast"]}},
            "thermal",
            "designs.sweep.thermal_time_constant[0]",
            "valid number",
        ),
        (
            {"sweep": {"thermal_time_constant": 1.0}},
            "thermal",
            "designs.sweep.thermal_time_constant",
            "valid list",
        ),
        (
            {"sweep": {"thermal_time_constant": [1.0]}},
            "isothermal",
            "designs.sweep.thermal_time_constant",
            "has gas_law: isothermal: expected thermal",
        ),
        (
            {"sweep": {"thermal_time_constant": [1.0]}},
            None,
            "designs.sweep.thermal_time_constant",
            "expected a task",
        ),
        (
            {
                "search": {
                    "ranges": {"thermal_time_constant": {"min": 0.1, "max": 3.0}},
                    "objectives": {"task_oil_moved": "min"},
                }
            },
            "isothermal",
            "designs.search.ranges.thermal_time_constant",
            "expected thermal",
        ),
    ],
)
def test_a_bad_thermal_design_field_is_a_clear_error(tmp_path, designs, task, where, says):
    """Each mistake names the file, the field and what to give instead."""
    error = _error(_study(tmp_path, designs, task))
    assert error.path == where, str(error)
    assert says in error.message, str(error)


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("polytropic_exponent", "no gas law of an input file uses it"),
        ("thermal_time_constant", "designs.sweep.thermal_time_constant"),
    ],
)
def test_the_gas_fields_are_no_codesign_variables(tmp_path, name, says):
    """A co-design asked to vary the exponent (read by no gas law) or τ_th (compiled into the
    model) says why and where to vary the heat exchange instead."""
    data = yaml.safe_load(_task(tmp_path).read_text())
    data["codesign"] = {
        "hpa_volume": {"min": 5e-5, "max": 1e-3},
        name: {"min": 1.0, "max": 1.4},
    }
    error = _error(_write(tmp_path / "codesign.yaml", data))
    assert error.path == "codesign", str(error)
    assert says in error.message, str(error)


@pytest.mark.parametrize("omega_tau", [0.1, 1.0, 10.0])
def test_the_effective_exponent_is_that_of_the_temperature_law(omega_tau):
    """A small volume oscillation, v = v̄ (1 + ε sin ωt), through the model's own temperature
    law (`thermal.temperature_rate`, `thermal.pressure`), integrated to its periodic steady
    state: the pressure's fundamental over the volume's is −n, n = `effective_exponent`."""
    from scipy.integrate import solve_ivp

    tau, eps, C, v_mean = 1.0, 1e-4, 300.0, 1.5e-4
    omega = omega_tau / tau
    period = 2 * np.pi / omega

    def volume(t):
        return v_mean * (1 + eps * np.sin(omega * t)), v_mean * eps * omega * np.cos(omega * t)

    def rate(t, y):
        v, v_dot = volume(t)
        return [thermal.temperature_rate(v, v_dot, y[0], tau)]

    settle = 20 * max(tau, period)  # the transient decays as exp(−t/τ_th)
    t = settle + np.linspace(0, period, 2001)[:-1]
    sol = solve_ivp(rate, (0, t[-1]), [thermal.WALL_TEMPERATURE], t_eval=t, rtol=1e-11, atol=1e-11)
    v, _ = volume(sol.t)
    pressure = thermal.pressure(v, sol.y[0], C)
    phase = np.exp(-1j * omega * sol.t)
    dp = 2 * np.mean((pressure / np.mean(pressure)) * phase)
    dv = 2 * np.mean((v / v_mean) * phase)
    n = thermal.effective_exponent(omega, tau)
    assert -dp / dv == pytest.approx(n, rel=1e-3), (-dp / dv, n)
    assert 1 < abs(n) < thermal.HEAT_CAPACITY_RATIO


def test_a_search_over_the_thermal_time_constant_stays_in_its_range(tmp_path):
    """`designs.search.ranges.thermal_time_constant`: every proposal within the range, each
    solved with its τ_th (the exported case's components)."""
    bounds = {"min": 0.05, "max": 2.0}
    search = {
        "ranges": {"thermal_time_constant": bounds},
        "objectives": {"task_oil_moved": "min"},
        "population": 2,
        "generations": 1,
    }
    out = tmp_path / "out"
    results = run_study(_study(tmp_path, {"search": search}), out, "serial", log=lambda *_: None)
    assert results and all(r["status"] == "ok" for r in results), results
    for r in results:
        tau = r["design"]["thermal_time_constant"]
        assert bounds["min"] <= tau <= bounds["max"], tau
        folder = out / "designs" / design_id(r["design"])
        (case,) = [d for d in folder.iterdir() if d.is_dir()]
        assert json.loads((case / "metadata.json").read_text())["components"][
            "thermal_time_constant"
        ] == pytest.approx(tau, rel=1e-12)
