"""The paper-type task the fault tests run (tests/test_fault_diagnosis.py,
tests/test_fault_screen.py): Table I, θ ± π/4 and K_d 50 ± 25 N m/rad at 0.5 Hz, a 0.5 N m
square moment at 1 Hz, CVODES at 1e-9."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import yaml

from bmvsa_ocp.sim.runner import run_controller
from bmvsa_ocp.sim.scenario import load_simulations

#: the robust scenario's sensors: a 16-bit encoder, the rate differenced from it, 5 kPa gauges
NOISY = {
    "encoder_resolution": 2 * math.pi / 65536,
    "pressure_noise": 5000.0,
    "velocity": "difference",
}


def paper_task(name: str, faults: list, duration: float, controller: dict, noisy: bool) -> dict:
    """The simulation file (as a mapping) of the task with these `faults` and one
    `controller`, the sensors `NOISY` if `noisy`."""
    return {
        "name": name,
        "model": {"parameters": "lugo2019"},
        "plant": {"integrator": "cvodes", "tolerance": 1e-9},
        "scenario": {
            "duration": duration,
            "theta_ref": {
                "type": "sine",
                "offset": math.pi / 2,
                "amplitude": math.pi / 4,
                "frequency": 0.5,
            },
            "stiffness_ref": {"type": "sine", "offset": 50.0, "amplitude": 25.0, "frequency": 0.5},
            "tau_ext": {
                "type": "square",
                "baseline": 0.0,
                "amplitude": 0.5,
                "frequency": 1.0,
                "phase": 0.5,
            },
            "faults": faults,
        },
        "controllers": [controller],
        **({"sensors": NOISY} if noisy else {}),
    }


def run_task(doc: dict):
    """(simulation, case, controller) of the file `doc`, written to a fresh folder, its one
    controller run in closed loop."""
    path = Path(tempfile.mkdtemp(prefix="bmvsa_faults_")) / f"{doc['name']}.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    (sim,) = load_simulations(path)
    (ctrl,) = sim.controllers()
    return sim, run_controller(sim, ctrl), ctrl
