"""Physics components beyond the paper's ideal joint, and their registration.

`ModelComponents` is the one list of them: each field is a file key of the `model:` section
(and of a simulation's `plant:` section) and names the module that implements it. The default
of every field is the paper's ideal model, so a file without them gives today's results. The
joint model (`models/joint.py`) asks each component for its states, inputs and terms; see
docs/extending.md for adding one.

| key                     | module          | adds                                             |
|-------------------------|-----------------|--------------------------------------------------|
| gas_law: thermal        | thermal.py      | 4 gas temperatures; fast stiffness γ × slow       |
| valve: {type: orifice}  | valve.py        | spool-command inputs (and 4 spool states)        |
| friction                | friction.py     | Stribeck seal friction on each piston            |
| line                    | line.py         | hose damping 2 S² R and mass 2 S² I per piston   |
| cable                   | cable.py        | 4 piston states, elastic pull-only cables        |
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from bmvsa_ocp.models.components.cable import ElasticCable
from bmvsa_ocp.models.components.friction import SealFriction
from bmvsa_ocp.models.components.line import HoseLine
from bmvsa_ocp.models.components.valve import IdealValve, OrificeValve
from bmvsa_ocp.params import JointParameters

GasLaw = Literal["isothermal", "polytropic", "thermal"]
#: Parameters (`JointParameters` fields, entries of the models' parameter vector) whose file key
#: is a component's (`model.thermal_time_constant`), not `model.overrides`: the components carry
#: them into the parameters (`ModelComponents.into_parameters`).
COMPONENT_PARAMETERS: tuple[str, ...] = ("thermal_time_constant",)
Valve = Annotated[IdealValve | OrificeValve, Field(discriminator="type")]
#: the `type` tags of the valve models
VALVE_TYPES: tuple[str, ...] = tuple(
    m.model_fields["type"].default for m in (IdealValve, OrificeValve)
)


class ModelComponents(BaseModel):
    """Which physics the joint model carries (module docstring). Hashable: models and
    solvers are cached by it."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    gas_law: GasLaw = Field(
        "isothermal",
        description="isothermal (eq. 2), polytropic (P v^n about the precharge: analysis "
        "only), or thermal (gas temperature states, `thermal_time_constant`)",
    )
    thermal_time_constant: float | None = Field(
        None, gt=0, description="τ_th [s] of `gas_law: thermal`"
    )
    valve: Valve = Field(
        default_factory=IdealValve,
        description="ideal flow sources (the input is the flow), or orifice valves (the input "
        "is the spool command)",
    )
    friction: SealFriction | None = Field(
        None, description="Stribeck seal friction on each piston; null: none"
    )
    line: HoseLine | None = Field(
        None, description="a hose per HPA line (damping and mass on the piston); null: none"
    )
    cable: ElasticCable | None = Field(
        None, description="elastic pull-only cables (pistons and link separate); null: rigid"
    )

    @model_validator(mode="after")
    def _thermal_needs_time_constant(self):
        if self.gas_law == "thermal" and self.thermal_time_constant is None:
            raise ValueError("gas_law: thermal needs thermal_time_constant [s]")
        if self.gas_law != "thermal" and self.thermal_time_constant is not None:
            raise ValueError("thermal_time_constant is only used with gas_law: thermal")
        return self

    def into_parameters(self, params: JointParameters) -> JointParameters:
        """`params` with the numbers of these components that the model reads from its
        parameter vector (`COMPONENT_PARAMETERS`): τ_th of a thermal gas. Other gas laws read
        none, so their parameters are returned as they are."""
        if self.gas_law != "thermal" or params.thermal_time_constant == self.thermal_time_constant:
            return params
        return params.with_values(thermal_time_constant=self.thermal_time_constant)

    @property
    def ideal(self) -> bool:
        """True for the paper's model (no component beyond it; any gas law but thermal)."""
        return (
            self.gas_law != "thermal"
            and self.orifice is None
            and self.friction is None
            and self.line is None
            and self.cable is None
        )

    @property
    def orifice(self) -> OrificeValve | None:
        """The orifice valve, None for ideal flow sources."""
        return self.valve if isinstance(self.valve, OrificeValve) else None

    @property
    def static_gas_law(self) -> str:
        """The gas law of slow changes (the equilibrium): a thermal gas is at wall
        temperature, isothermal."""
        return "isothermal" if self.gas_law == "thermal" else self.gas_law

    def describe(self) -> dict[str, str]:
        """What each component adds, in words (the model card)."""
        out = {"gas": _GAS_WORDS[self.gas_law]}
        if self.gas_law == "thermal":
            out["gas"] += f", τ_th = {self.thermal_time_constant:g} s"
        v = self.orifice
        out["valve"] = (
            "ideal flow sources (the input is the flow)"
            if v is None
            else f"orifice valves, P_s = {v.supply_pressure:g} Pa, P_t = {v.tank_pressure:g} Pa, "
            f"q_rated = {v.rated_flow:g} m^3/s at {v.rated_pressure_drop:g} Pa, "
            + (f"spool bandwidth {v.bandwidth:g} Hz" if v.bandwidth else "no spool lag")
            + (f", deadband {v.deadband:g}" if v.deadband else "")
            + " (the input is the spool command)"
        )
        f = self.friction
        out["friction"] = (
            "none"
            if f is None
            else f"Stribeck seal friction, F_c = {f.coulomb:g} N, F_s = {f.breakaway:g} N, "
            f"v_s = {f.stribeck_velocity:g} m/s, σ = {f.viscous:g} N s/m"
        )
        if self.line is None:
            out["line"] = "none"
        else:
            R, inertance = self.line.lumped
            out["line"] = f"hoses, R = {R:.4g} Pa s/m^3, I = {inertance:.4g} kg/m^4"
        c = self.cable
        out["cable"] = (
            "rigid (the paper)"
            if c is None
            else f"elastic pull-only, k_c = {c.stiffness:g} N/m (pistons and link separate)"
        )
        return out


_GAS_WORDS = {
    "isothermal": "isothermal ideal gas (eq. 2)",
    "polytropic": "polytropic about the precharge, P = P0 (v0/v)^n",
    "thermal": "ideal gas with heat transfer to the wall (gas temperature states)",
}

IDEAL = ModelComponents()


def as_components(value) -> ModelComponents:
    """A `ModelComponents` from itself or from a gas-law name (the older call form)."""
    if isinstance(value, ModelComponents):
        return value
    return ModelComponents(gas_law=value)
