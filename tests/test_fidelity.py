"""The physics components through the layers a user reaches from files: the static HPA study,
closed loops on a high-fidelity plant (verified by re-simulation of every state), and the
case tables of a simulation file (what a case changes against its baseline, each plant's
stiffness range)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.params import JointParameters
from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulations
from bmvsa_ocp.studies.study import StudyFile, evaluate_design

P = JointParameters()
ORIFICE = {
    "type": "orifice",
    "supply_pressure": 6.0e6,
    "rated_flow": 3.3333e-5,
    "rated_pressure_drop": 3.5e6,
    "bandwidth": 35.0,
    "deadband": 0.02,
}
FULL_PLANT = {
    "valve": ORIFICE,
    "friction": {"coulomb": 10.0, "stribeck": 15.0},
    "line": {"length": 0.5, "diameter": 0.008},
    "gas_law": "thermal",
    "thermal_time_constant": 2.0,
    "cable": {"stiffness": 1.0e6},
}


def _study(**model) -> dict:
    spec = StudyFile.model_validate(
        {
            "model": {"parameters": "lugo2019", **model},
            "designs": {"sweep": {"hpa_volume": [1.5e-4]}},
        }
    )
    return evaluate_design(spec.model_dump_json(), {})["figures"]


def test_static_study_sees_the_supply_pressure_and_the_bladder():
    """Supply 6 MPa: K_max = 4 r² S² P_s² / C = 155.7 N m/rad (276.8 without); the bladder
    bound P ≥ 1.1 P0 raises K_min to 20.94 N m/rad; the peak pressure is the supply's."""
    ideal = _study()
    capped = _study(valve=ORIFICE)
    r, S, C = P.pulley_radius, P.piston_area, P.gas_constant
    assert ideal["joint_stiffness_max"] == pytest.approx(276.83, abs=0.01)
    assert capped["joint_stiffness_max"] == pytest.approx(4 * r**2 * S**2 * 6e6**2 / C, rel=1e-9)
    assert capped["pressure_peak"] == pytest.approx(6e6, rel=1e-9)
    assert capped["joint_stiffness_min"] == pytest.approx(ideal["joint_stiffness_min"])
    spec = StudyFile.model_validate(
        {"limits": {"gas_pressure_min_ratio": 1.1}, "designs": {"sweep": {"hpa_volume": [1.5e-4]}}}
    )
    bladder = evaluate_design(spec.model_dump_json(), {})["figures"]
    assert bladder["joint_stiffness_min"] == pytest.approx(
        4 * r**2 * C * S**2 * (1.1 / P.hpa_volume) ** 2, rel=1e-9
    )


def _sim_file(tmp_path: Path, duration: float, cases: list, controllers: list) -> Path:
    doc = {
        "name": "hf",
        "model": {"parameters": "lugo2019", "overrides": {"link_inertia": 1.0e-3}},
        "scenario": {
            "duration": duration,
            "theta_ref": {"type": "sine", "offset": 1.5708, "amplitude": 0.3, "frequency": 0.5},
            "stiffness_ref": 60.0,
            "tau_ext": {"type": "step", "time": 0.1, "before": 0.0, "after": 0.3},
        },
        "controllers": controllers,
        "cases": cases,
    }
    path = tmp_path / "hf.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


PAPER = {"name": "paper", "type": "paper", "sample_time": 0.001}
NMPC = {"name": "nmpc", "type": "nmpc", "sample_time": 0.005, "nmpc": {"horizon": 10}}


def test_closed_loops_on_the_full_plant_are_verified_state_by_state(tmp_path):
    """The paper's controller (through the valve driver) and the NMPC on the ideal model,
    closed around the plant with every component: the logs carry the spool commands applied,
    the flows commanded and every component state, and re-simulate to tolerance."""
    path = _sim_file(
        tmp_path,
        0.4,
        [{"name": "full", "set": {f"plant.{k}": v for k, v in FULL_PLANT.items()}}],
        [PAPER, NMPC],
    )
    (sim,) = load_simulations(path)
    for controller in sim.controllers():
        case = run_controller(sim, controller)
        table = case.result.table
        for column in ("spool_cmd11", "q11_cmd", "spool11", "Tg22", "x1", "xd2", "q22"):
            assert column in table
        assert case.resim_errors["resim_other_error"] < 1e-4, case.resim_errors
        assert case.verified, (controller.name, case.resim_errors)
        assert min(table["T1"].min(), table["T2"].min()) >= 0.0  # pull-only cables


def test_changes_and_stiffness_ranges_of_a_file_with_cases(tmp_path):
    path = _sim_file(
        tmp_path,
        0.2,
        [
            {"name": "ideal", "set": {}},
            {"name": "valve", "baseline": "ideal", "set": {"plant.valve": ORIFICE}},
            {
                "name": "friction",
                "baseline": "ideal",
                "set": {"plant.friction": {"coulomb": 10.0}},
            },
        ],
        [PAPER],
    )
    out = tmp_path / "out"
    assert cli.main(["simulate", str(path), "--out", str(out), "--no-plots"]) == cli.EXIT_OK
    with open(out / "changes.csv", encoding="utf-8") as handle:
        changes = list(csv.DictReader(handle))
    assert [(r["case"], r["baseline"], r["controller"]) for r in changes] == [
        ("valve", "ideal", "paper"),
        ("friction", "ideal", "paper"),
    ]
    assert changes[0]["plant_components_changed"] == "valve"
    with open(out / "comparison.csv", encoding="utf-8") as handle:
        rows = {r["scenario"]: r for r in csv.DictReader(handle)}
    delta = float(rows["friction"]["theta_rms_error"]) - float(rows["ideal"]["theta_rms_error"])
    assert float(changes[1]["theta_rms_error"]) == pytest.approx(delta, rel=1e-5)
    with open(out / "stiffness_ranges.csv", encoding="utf-8") as handle:
        ranges = {r["case"]: r for r in csv.DictReader(handle)}
    assert float(ranges["valve"]["K_max"]) == pytest.approx(155.72, abs=0.01)
    assert float(ranges["valve"]["K_max_ideal"]) == pytest.approx(276.83, abs=0.01)
    assert float(ranges["ideal"]["K_max"]) == pytest.approx(276.83, abs=0.01)
    assert (out / "changes.md").exists() and (out / "stiffness_ranges.md").exists()


def test_a_baseline_must_name_another_case(tmp_path, capsys):
    path = _sim_file(tmp_path, 0.2, [{"name": "a", "baseline": "b", "set": {}}], [PAPER])
    assert cli.main(["validate", str(path)]) == cli.EXIT_BAD_INPUT
    assert "baseline 'b' must name another case" in capsys.readouterr().err
