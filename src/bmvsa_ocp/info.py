"""`bmvsa-ocp info FILE`: the model card of any input file (problem, simulation or study).

What the file's joint *is*, before anything is solved: its states and inputs with units, the
parameters and the limits as resolved (every default filled in), the reachable joint stiffness
range (both actuators, zero net force, every gas volume within its limits, so the bladder bound
`limits.gas_pressure_min_ratio` included), the natural frequency of the passive joint over that
range, f = √(K_s/J_eff)/(2π) with K_s = K_joint − m_l g l_c sin θ0, and the model's components.
For a simulation file the card is that of the controllers' model, with the plant's parameters
beside it; for a study, that of the base design (the designs vary it).
"""

from __future__ import annotations

import math
from pathlib import Path

from bmvsa_ocp.models.joint import JointModel, stiffness_range
from bmvsa_ocp.ocp.result import COLUMN_UNITS
from bmvsa_ocp.params import PARAMETER_UNITS, JointParameters, Limits

#: What today's model is made of (each becomes a choice as components are added).
COMPONENTS = {
    "valve": "ideal flow source per HPA line, |q| ≤ q_max",
    "cable": "rigid, pre-tensioned; valid while both tensions are ≥ 0",
    "friction": "viscous k_v on each piston",
    "line": "none (HPA on the cylinder)",
}


def _natural_frequency(params: JointParameters, stiffness: float) -> float:
    k_s = stiffness - params.link_weight_moment * math.sin(params.theta_mid)
    return math.sqrt(max(k_s, 0.0) / params.effective_inertia) / (2 * math.pi)


def card(params: JointParameters, limits: Limits, gas_law: str) -> dict:
    """The model card of one parameter set and its limits (module docstring)."""
    model = JointModel(gas_law)
    lo, hi = stiffness_range(params, limits)
    return {
        "states": {n: COLUMN_UNITS[n] for n in model.state_names},
        "inputs": {n: COLUMN_UNITS[n] for n in model.input_names},
        "disturbances": {n: COLUMN_UNITS[n] for n in model.disturbance_names},
        "parameters": {
            k: {"value": v, "unit": PARAMETER_UNITS[k]} for k, v in params.as_dict().items()
        },
        "limits": limits.resolved(params).as_dict(),
        "stiffness_range": {"min": lo, "max": hi, "unit": "N m/rad"},
        "natural_frequency": {
            "min": _natural_frequency(params, lo),
            "max": _natural_frequency(params, hi),
            "unit": "Hz",
        },
        "components": {"gas": gas_law, **COMPONENTS},
    }


def model_card(path: str | Path) -> dict:
    """The model card of an input file; raises `SpecError` on bad input (as `validate`)."""
    from bmvsa_ocp.sim.scenario import load_simulations
    from bmvsa_ocp.spec import _read_yaml, load
    from bmvsa_ocp.studies.study import load_study

    path = Path(path)
    raw = _read_yaml(path)
    if "designs" in raw:
        spec, designs = load_study(path)
        out = card(spec.model.joint_parameters(), spec.limits.limits(), spec.model.gas_law)
        return {"file": str(path), "kind": "study", "designs": len(designs), **out}
    if "scenario" in raw:
        sim = load_simulations(path)[0]
        out = card(sim.model_params, sim.limits, sim.spec.model.gas_law)
        plant = {
            k: v for k, v in sim.plant.params.as_dict().items() if v != getattr(sim.model_params, k)
        }
        return {"file": str(path), "kind": "simulation", **out, "plant_differs": plant}
    batch = load(path)
    ocp = batch.cases[0].ocp
    out = card(ocp.params, ocp.given_limits, ocp.gas_law)
    return {"file": str(path), "kind": "problem", "cases": len(batch.cases), **out}
