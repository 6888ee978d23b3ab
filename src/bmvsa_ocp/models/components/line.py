"""Hoses between each HPA and its cylinder chamber (`model.line: {resistance, inertance}`, or
`{length, diameter}` with the oil's viscosity and density).

The oil is incompressible and the hose lumped: the flow through the hose of a chamber is the
piston's displacement flow S ẋ (the valve feeds the line at the accumulator), and the pressure
at the piston face differs from the gauge's (gas) pressure by R S ẋ + I S ẍ. On the piston the
two hoses add the damping 2 S² R and the mass 2 S² I (S² R and S² I per chamber). From a hose
of length L and bore d (laminar): R = 128 μ L/(π d⁴), I = ρ L/(π d²/4); ISO VG32 oil has
μ ≈ 0.028 Pa s and ρ ≈ 870 kg/m³.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator


class HoseLine(BaseModel):
    """One hose per HPA line, the same for all four (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    resistance: float | None = Field(None, ge=0, description="R [Pa s/m³]")
    inertance: float | None = Field(None, ge=0, description="I [kg/m⁴]")
    length: float | None = Field(None, gt=0, description="L [m]")
    diameter: float | None = Field(None, gt=0, description="bore d [m]")
    viscosity: float = Field(0.028, gt=0, description="μ [Pa s]")
    density: float = Field(870.0, gt=0, description="ρ [kg/m³]")

    @model_validator(mode="after")
    def _one_description(self):
        lumped = self.resistance is not None or self.inertance is not None
        hose = self.length is not None or self.diameter is not None
        if lumped and hose:
            raise ValueError("give either resistance/inertance or length/diameter, not both")
        if hose and (self.length is None or self.diameter is None):
            raise ValueError("a hose needs both length and diameter")
        if not lumped and not hose:
            raise ValueError("expected resistance and inertance, or length and diameter")
        return self

    @property
    def lumped(self) -> tuple[float, float]:
        """(R [Pa s/m³], I [kg/m⁴]) of one hose."""
        if self.length is not None:
            R = 128 * self.viscosity * self.length / (np.pi * self.diameter**4)
            inertance = self.density * self.length / (np.pi * self.diameter**2 / 4)
            return float(R), float(inertance)
        return float(self.resistance or 0.0), float(self.inertance or 0.0)


def piston_damping_and_mass(line: HoseLine, piston_area) -> tuple:
    """(2 S² R [N s/m], 2 S² I [kg]): what the two hoses of one actuator add to its piston."""
    R, inertance = line.lumped
    return 2 * piston_area**2 * R, 2 * piston_area**2 * inertance
