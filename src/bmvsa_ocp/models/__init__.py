"""Symbolic CasADi models: gas laws, one BMVSA, the cable-driven joint."""

from bmvsa_ocp.models.actuator import ActuatorModel, actuator_state
from bmvsa_ocp.models.base import OdeModel
from bmvsa_ocp.models.gas import (
    GAS_LAWS,
    gas_energy,
    gas_pressure,
    gas_stiffness_term,
    gas_volume,
)
from bmvsa_ocp.models.joint import JointModel, equilibrium_state

__all__ = [
    "GAS_LAWS",
    "ActuatorModel",
    "JointModel",
    "OdeModel",
    "actuator_state",
    "equilibrium_state",
    "gas_energy",
    "gas_pressure",
    "gas_stiffness_term",
    "gas_volume",
]
