"""The design fields of a study, for its sweep and its search alike: which they are, their SI
units, and why the polytropic exponent is not one (docs/physics.md#the-gas-as-a-design-choice).

A design field is a `JointParameters` field (but the polytropic exponent, which only the
retired polytropic law reads) or the precharge P0 (`precharge_pressure`: then C = P0 v0). Of
the parameters, those a physics component of the task's model gives in files
(`COMPONENT_PARAMETERS`: τ_th of `gas_law: thermal`, `thermal_time_constant`, the
accumulator's heat exchange) replace that component's number as well.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator

from bmvsa_ocp.models.components import COMPONENT_PARAMETERS
from bmvsa_ocp.models.gas import EXPONENT_NOT_A_DESIGN
from bmvsa_ocp.params import PARAMETER_NAMES, PARAMETER_UNITS

#: Parameters a study may not vary, and why.
RETIRED_DESIGN_FIELDS = {"polytropic_exponent": EXPONENT_NOT_A_DESIGN}
#: Design fields that are also a number of a physics component (`ModelComponents`) of the
#: task's model, and their SI units.
COMPONENT_DESIGN_UNITS = {n: PARAMETER_UNITS[n] for n in COMPONENT_PARAMETERS}
#: Every design field and its SI unit (the summary's units for the swept columns).
DESIGN_UNITS = {
    **{n: PARAMETER_UNITS[n] for n in PARAMETER_NAMES if n not in RETIRED_DESIGN_FIELDS},
    "precharge_pressure": "Pa",
}
DESIGN_FIELDS = tuple(DESIGN_UNITS)


def design_field(key: str) -> str:
    """`key` if it is a design field; else a ValueError saying what to give instead."""
    if key in RETIRED_DESIGN_FIELDS:
        raise ValueError(RETIRED_DESIGN_FIELDS[key])
    if key not in DESIGN_FIELDS:
        raise ValueError(f"unknown design field {key!r}; expected one of {DESIGN_FIELDS}")
    return key


#: A design field as the key of a sweep or of search ranges (an error names the key).
DesignField = Annotated[str, AfterValidator(design_field)]
