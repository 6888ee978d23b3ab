"""The gas's heat exchange as a design field (issue 14, item 4): τ_th of `gas_law: thermal`
swept in a design study and a co-design decision variable (checked against a sweep of fixed
τ_th); the polytropic exponent refused as a design field (no input-file gas law reads it), with
a message saying what to vary instead (docs/physics.md#the-gas-as-a-design-choice).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.models.components import ModelComponents, thermal
from bmvsa_ocp.ocp.codesign import CodesignSettings
from bmvsa_ocp.ocp.kinds import PointToPoint
from bmvsa_ocp.ocp.problems import JointOcp, TranscriptionSettings
from bmvsa_ocp.ocp.result import trajectory_table
from bmvsa_ocp.params import PARAMETER_NAMES, JointParameters, Limits
from bmvsa_ocp.runner import run_batch
from bmvsa_ocp.sim.scenario import load_simulations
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


def test_the_exponent_is_no_codesign_variable(tmp_path):
    """A co-design asked to vary the exponent (read by no gas law) says why and that the heat
    exchange, τ_th, is what to vary instead."""
    data = yaml.safe_load(_task(tmp_path).read_text())
    data["codesign"] = {
        "hpa_volume": {"min": 5e-5, "max": 1e-3},
        "polytropic_exponent": {"min": 1.0, "max": 1.4},
    }
    error = _error(_write(tmp_path / "codesign.yaml", data))
    assert error.path == "codesign", str(error)
    assert "no gas law of an input file uses it" in error.message, str(error)


# ------------------------------------------------------------- τ_th as a co-design variable
#: A stiffening at rest: K_joint ramped from 30 to 38 N m/rad over 0.5 s and held to 1 s, the
#: flow effort its cost (a 20 ms grid keeps the solves quick). Compressing the gas heats it;
#: while the heat stays (a long τ_th) the gas is stiffer than at wall temperature, so less oil
#: reaches and holds the target (docs/physics.md#the-gas-as-a-design-choice).
STIFFENING = {
    "kind": "point_to_point",
    "duration": 1.0,
    "theta_start": float(np.pi / 2),
    "theta_end": float(np.pi / 2),
    "stiffness": {"type": "ramp", "start_time": 0.0, "end_time": 0.5, "start": 30.0, "end": 38.0},
    "stiffness_tolerance": 0.01,
    "tau_ext": 0.3,
    "weights": {"stiffness": 10.0, "flow": 1e-3},
}
#: The co-design's box for τ_th [s], from faster than the ramp to slower than the task.
TAU_BOUNDS = {"min": 0.05, "max": 5.0}
#: Fixed τ_th [s] of the sweep: the box's ends and two points between.
TAU_GRID = [0.05, 0.3, 1.5, 5.0]
#: Half-width of a "fixed" τ_th's box, relative: the sweep's points are the same co-design
#: pinned there, so that they are the same NLP as the free co-design (its free initial
#: equilibrium, its cost) but for the box.
PINNED = 1e-6


def _tau_codesign(bounds: dict):
    """The STIFFENING task with τ_th within `bounds` (the model's τ_th, 1 s, is replaced)."""
    ocp = JointOcp(
        PointToPoint(**STIFFENING),
        JointParameters(),
        Limits(flow_max=3.3333333e-5),
        TranscriptionSettings(step=0.02),
        ModelComponents(gas_law="thermal", thermal_time_constant=1.0),
        CodesignSettings(thermal_time_constant=bounds),
    )
    sol, _ = ocp.solve(ocp.build())
    assert sol.success, (bounds, sol.status)
    return ocp, sol


def test_the_codesign_of_the_thermal_time_constant_is_the_best_of_a_sweep():
    """τ_th free in TAU_BOUNDS against the same co-design pinned at each of TAU_GRID: the
    sweep's flow effort falls as τ_th grows (the compression heat kept stiffens the gas, so
    less oil is moved), so its best point is the box's upper end; the co-design lies in the
    bracket of the sweep's best point, at that same bound, and its cost is no more than the
    best point's."""
    sweep = [
        _tau_codesign({"min": tau * (1 - PINNED), "max": tau * (1 + PINNED)})[1] for tau in TAU_GRID
    ]
    cost = [s.objective for s in sweep]
    assert np.all(np.diff(cost) < 0), cost
    i = int(np.argmin(cost))
    assert i == len(TAU_GRID) - 1, cost
    ocp, best = _tau_codesign(TAU_BOUNDS)
    (tau_opt,) = best.design
    assert TAU_GRID[max(i - 1, 0)] <= tau_opt <= TAU_GRID[min(i + 1, len(TAU_GRID) - 1)]
    assert tau_opt == pytest.approx(TAU_BOUNDS["max"], rel=1e-5)
    assert best.objective <= cost[i] * (1 + 1e-5), (best.objective, cost)
    # the design is the model's τ_th at the optimum: parameters and components alike
    at = ocp.at_solution(best)
    assert at.params.thermal_time_constant == pytest.approx(tau_opt, rel=1e-12)
    assert at.components.thermal_time_constant == at.params.thermal_time_constant


def test_a_free_initial_thermal_gas_starts_at_the_wall_temperature():
    """Under co-design the initial state is free but at rest, and a gas at rest is at the wall
    temperature: the solve may not start from a hot gas that cools to change the stiffness."""
    ocp, sol = _tau_codesign(TAU_BOUNDS)
    at = ocp.at_solution(sol)
    table = trajectory_table(at, at.model, sol)
    for k in ("11", "12", "21", "22"):
        assert table[f"Tg{k}"][0] == pytest.approx(thermal.WALL_TEMPERATURE, abs=1e-6)


def test_a_codesign_of_the_thermal_time_constant_is_exported_with_it(tmp_path):
    """The file key `codesign.thermal_time_constant`: the case is valid (re-simulated at the
    optimal τ_th), its design report and summary row carry τ_th, and its metadata's components
    and parameters agree on it."""
    data = {
        "name": "tau_codesign",
        "model": {"gas_law": "thermal", "thermal_time_constant": 1.0},
        "limits": {"flow_max": 3.3333333e-5},
        "transcription": {"step": 0.02},
        "problem": STIFFENING,
        "codesign": {"thermal_time_constant": TAU_BOUNDS},
    }
    out = tmp_path / "out"
    report = run_batch(load(_write(tmp_path / "tau.yaml", data)), out, plots=False)
    (result,) = report.results
    assert result.status == "optimal" and result.valid, result.reason
    tau = result.design["thermal_time_constant"]
    assert tau == pytest.approx(TAU_BOUNDS["max"], rel=1e-5)
    assert result.design["variables"] == ["thermal_time_constant"]
    assert result.design["at_bounds"] == ["thermal_time_constant_max"]
    meta = json.loads((out / "case" / "metadata.json").read_text())
    assert meta["components"]["thermal_time_constant"] == pytest.approx(tau, rel=1e-12)
    assert meta["parameters"]["thermal_time_constant"] == pytest.approx(tau, rel=1e-12)
    with open(out / "summary.csv", newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    assert float(row["design_thermal_time_constant"]) == pytest.approx(tau, rel=1e-6)


def test_the_thermal_time_constant_needs_a_thermal_gas_to_be_a_codesign_variable(tmp_path):
    """`codesign.thermal_time_constant` with an isothermal model: an error naming the file and
    the field, saying which gas law it needs."""
    data = yaml.safe_load(_task(tmp_path, "isothermal").read_text())
    data["codesign"] = {"thermal_time_constant": TAU_BOUNDS}
    error = _error(_write(tmp_path / "codesign.yaml", data))
    assert error.path == "codesign.thermal_time_constant", str(error)
    assert "expected model.gas_law: thermal" in error.message, str(error)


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


def _simulation(folder: Path, plant: dict) -> Path:
    """A simulation file: the isothermal Table I model as the controllers', `plant` the
    simulated joint's components and parameters."""
    data = {
        "name": "thermal_plant",
        "model": {"parameters": "lugo2019"},
        "plant": plant,
        "scenario": {"duration": 0.1, "theta_ref": 1.5708, "stiffness_ref": 60.0},
        "controllers": [{"name": "exact", "type": "exact", "sample_time": 0.001}],
    }
    return _write(folder / "simulation.yaml", data)


def test_a_thermal_plant_carries_its_time_constant_in_its_parameters(tmp_path):
    """`plant.thermal_time_constant` reaches the plant's parameter vector (the thermal gas reads
    it there); the controllers' isothermal model keeps the default, 0 s, which it does not
    read. τ_th is not a `plant.scale` key: the file names the field and what to give."""
    plant = {"gas_law": "thermal", "thermal_time_constant": 2.0}
    (sim,) = load_simulations(_simulation(tmp_path, plant))
    assert sim.plant.params.thermal_time_constant == 2.0
    assert sim.plant.params.vector()[PARAMETER_NAMES.index("thermal_time_constant")] == 2.0
    assert sim.model_params.thermal_time_constant == 0.0
    scaled = {**plant, "scale": {"thermal_time_constant": 2.0}}
    with pytest.raises(SpecError) as info:
        load_simulations(_simulation(tmp_path, scaled))
    assert info.value.path.startswith("plant"), str(info.value)
    assert "give plant.thermal_time_constant" in info.value.message, str(info.value)
