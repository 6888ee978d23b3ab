"""`bmvsa-ocp info FILE`: the model card of any input file (problem, simulation or study).

What the file's joint *is*, before anything is solved: its states and inputs with units, the
parameters and the limits as resolved (every default filled in), the reachable joint stiffness
range (both actuators, zero net force, every gas volume within its limits and every pressure
below P_max and the valves' supply pressure, so the bladder bound `limits.gas_pressure_min_ratio`
and the supply cap 4 r² S² P_s² / C included; elastic cables in series), the natural frequency of
the rigid-body joint mode over that range, f = √(K_s/J_eff)/(2π) with K_s = K_joint − m_l g l_c
sin θ0 and J_eff = J_link + 2 r² (m + 2 S² I) (hoses add mass), and the model's components:
their settings, what each does, and the states, inputs and columns each adds (a thermal gas
also gives the fast, adiabatic stiffness range, γ times the slow one), and the ideal gas's
error against real nitrogen at the highest pressure (CoolProp, optional). For a simulation file
the card is that of the controllers' model, with the plant's parameters beside it and the
plant's own card when its components differ; for a study, that of the base design.
"""

from __future__ import annotations

import math
from pathlib import Path

from bmvsa_ocp.models.components import ModelComponents, as_components, thermal
from bmvsa_ocp.models.components.line import piston_damping_and_mass
from bmvsa_ocp.models.joint import joint_model, stiffness_range
from bmvsa_ocp.models.real_gas import ideal_gas_error
from bmvsa_ocp.params import PARAMETER_UNITS, JointParameters, Limits


def _joint_inertia(params: JointParameters, c: ModelComponents) -> float:
    """J_eff [kg m²] of the rigid-body joint mode: J_link + 2 r² (m + 2 S² I) (hoses add mass)."""
    hose_mass = 0.0 if c.line is None else piston_damping_and_mass(c.line, params.piston_area)[1]
    return params.effective_inertia + 2 * params.pulley_radius**2 * hose_mass


def _natural_frequency(params: JointParameters, stiffness: float, c: ModelComponents) -> float:
    k_s = stiffness - params.link_weight_moment * math.sin(params.theta_mid)
    return math.sqrt(max(k_s, 0.0) / _joint_inertia(params, c)) / (2 * math.pi)


def _adds(c: ModelComponents) -> dict[str, list[str]]:
    """The states, inputs and table columns the components add to the paper's model."""
    ideal, model = joint_model(), joint_model(c)
    return {
        "states": [n for n in model.state_names if n not in ideal.state_names],
        "inputs": [n for n in model.input_names if n not in ideal.input_names],
        "columns": [n for n in model.table_columns if n not in ideal.table_columns],
    }


def card(params: JointParameters, limits: Limits, components: ModelComponents | str) -> dict:
    """The model card of one parameter set, its limits and components (module docstring)."""
    c = as_components(components)
    params = c.into_parameters(params)  # τ_th of a thermal gas is listed with the parameters
    model = joint_model(c)
    lo, hi = stiffness_range(params, limits, components=c)
    units = {v.name: v.unit for v in model.states + model.inputs}
    out = {
        "states": {n: units[n] for n in model.state_names},
        "inputs": {n: units[n] for n in model.input_names},
        "disturbances": {n: "N m" for n in model.disturbance_names},
        "parameters": {
            k: {"value": v, "unit": PARAMETER_UNITS[k]} for k, v in params.as_dict().items()
        },
        "limits": limits.resolved(params, c).as_dict(),
        "stiffness_range": {"min": lo, "max": hi, "unit": "N m/rad"},
        "natural_frequency": {
            "min": _natural_frequency(params, lo, c),
            "max": _natural_frequency(params, hi, c),
            "unit": "Hz",
        },
        "components": {
            "settings": c.model_dump(mode="json"),
            "effects": c.describe(),
            "adds": _adds(c),
        },
    }
    # the ideal gas against real nitrogen at the highest pressure the limits allow
    out["real_gas"] = ideal_gas_error(out["limits"]["pressure_max"])
    if c.gas_law == "thermal":  # fast motion is adiabatic: the gas springs γ times stiffer
        fast = c.model_copy(update={"cable": None})
        lo_gas, hi_gas = stiffness_range(params, limits, components=fast)
        gamma, k_c = thermal.HEAT_CAPACITY_RATIO, c.cable.stiffness if c.cable else None

        def side(k):  # one side's joint stiffness, the gas spring γ k in series with the cable
            k_gas = gamma * k
            return k_gas if k_c is None else k_gas * k_c * r2 / (k_gas + k_c * r2)

        r2 = params.pulley_radius**2
        out["stiffness_range_fast"] = {
            "min": 2 * side(lo_gas / 2),
            "max": 2 * side(hi_gas / 2),
            "unit": "N m/rad",
        }
    return out


def _fault_line(fault) -> str:
    """One injected fault as a line: its type, then its fields (`scenario.faults`)."""
    fields = fault.model_dump(exclude={"type"})
    return f"{fault.type} " + ", ".join(
        f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in fields.items()
    )


def model_card(path: str | Path) -> dict:
    """The model card of an input file; raises `SpecError` on bad input (as `validate`)."""
    from bmvsa_ocp.sim.scenario import load_simulations
    from bmvsa_ocp.spec import _read_yaml, load
    from bmvsa_ocp.studies.study import load_study

    path = Path(path)
    raw = _read_yaml(path)
    if "designs" in raw:
        spec, designs = load_study(path)
        out = card(spec.model.joint_parameters(), spec.limits.limits(), spec.model.components())
        return {"file": str(path), "kind": "study", "designs": len(designs), **out}
    if "scenario" in raw:
        sims = load_simulations(path)
        sim = sims[0]
        out = card(sim.model_params, sim.limits, sim.model_components)
        plant = {
            k: v for k, v in sim.plant.params.as_dict().items() if v != getattr(sim.model_params, k)
        }
        out = {"file": str(path), "kind": "simulation", **out, "plant_differs": plant}
        out["cases"] = [s.name for s in sims]
        out["faults"] = {s.name: [_fault_line(f) for f in s.faults] for s in sims if s.faults}
        if sim.plant.components != sim.model_components:
            out["plant"] = card(sim.plant.params, sim.limits, sim.plant.components)
        return out
    batch = load(path)
    ocp = batch.cases[0].ocp
    out = card(ocp.params, ocp.given_limits, ocp.components)
    return {"file": str(path), "kind": "problem", "cases": len(batch.cases), **out}
