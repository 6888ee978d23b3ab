"""Closed-loop logs are verified interval by interval (issue 17, item 4): each logged sample
interval is re-integrated from its own logged state with its logged input and moment and
compared with the next logged state. A long, lightly damped, correct log verifies even where
an open-loop replay of the whole run drifts; one corrupted row is caught at that row."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulations
from bmvsa_ocp.verify import Tolerances, resimulation_errors, resimulation_ok, worst_interval


@pytest.fixture(scope="module")
def light_damping_run(tmp_path_factory):
    """The passive joint (valves closed) with k_v = 0.01 N s/m (Q ≈ 100 at 17 Hz), rung by a
    moment step and a sine: 8 s, 8000 samples."""
    doc = {
        "model": {"parameters": "lugo2019", "overrides": {"viscous_damping": 0.01}},
        "scenario": {
            "duration": 8.0,
            "theta_ref": 1.5707963267948966,
            "stiffness_ref": 60.0,
            "initial": {"preload_force": 10.0},
            "tau_ext": {"type": "sine", "offset": 0.2, "amplitude": 0.2, "frequency": 3.0},
        },
        "controllers": [{"name": "passive", "type": "passive", "sample_time": 0.001}],
    }
    path = tmp_path_factory.mktemp("log") / "light.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    (sim,) = load_simulations(path)
    (controller,) = sim.controllers()
    return sim, run_controller(sim, controller)


def test_a_long_lightly_damped_correct_log_verifies(light_damping_run):
    _, case = light_damping_run
    assert case.verified, case.resim_errors
    assert case.resim_errors["resim_theta_error"] < 1e-8
    # the whole-run replay is reported beside the verdict, and is not it
    replay = case.resim_errors["replay"]
    assert replay["resim_theta_error"] >= case.resim_errors["resim_theta_error"]


def test_one_corrupted_row_is_caught_at_that_row(light_damping_run):
    sim, case = light_damping_run
    table = {k: np.array(v, dtype=float) for k, v in case.result.table.items()}
    row = 5123
    table["theta"][row] += 2e-5  # 20 µrad: within the whole-run tolerance (1e-4 rad)
    model = joint_model_of(sim)
    tol = Tolerances().per_interval()
    errors = resimulation_errors(model, table, sim.plant.params, sim.tau_ext, per_interval=True)
    assert not resimulation_ok(errors, sim.plant.params, tol)
    worst = worst_interval(model, table, sim.plant.params, sim.tau_ext, tol)
    assert worst["row"] in (row, row + 1) and worst["state"] in ("theta", "omega")
    assert worst["time"] == pytest.approx(table["t"][worst["row"]])


def joint_model_of(sim):
    from bmvsa_ocp.models.joint import joint_model

    return joint_model(sim.plant.components)
