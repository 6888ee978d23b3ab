"""Physical parameter sets and the limits every problem must respect (docs/physics.md#limits).

Parameters are plain frozen dataclasses in SI units. The symbolic models take them as one
numeric vector (`JointParameters.vector()`), in the order of `PARAMETER_NAMES`, so that a design
study can vary any of them without rebuilding a CasADi Function or a solver.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

#: Flow rate of one litre per minute, in m³/s.
LITRE_PER_MINUTE = 1e-3 / 60.0


@dataclass(frozen=True)
class JointParameters:
    """Parameters of two identical BMVSAs driving a cable pulley (Table I of the paper).

    The paper's symbols: r = pulley_radius, m = piston_mass, k_v = viscous_damping,
    S = piston_area, C = gas_constant (P v = C, eq. 2), v(0) = hpa_volume, n = polytropic
    exponent, T_pre = cable_pretension, x(0) = mid_stroke, θ0 = theta_mid.

    `thermal_time_constant` is τ_th of a gas with heat transfer (`gas_law: thermal`): a
    parameter, not a constant of the compiled model, so that a co-design can vary it. Files
    give it as `model.thermal_time_constant` (`ModelComponents.into_parameters` copies it
    here); its default, 0 s, is instant heat exchange, the isothermal gas, which reads no τ_th
    (the thermal law divides by it, so a thermal model evaluated without it is not finite).
    """

    pulley_radius: float = 0.0477  # r [m]
    piston_mass: float = 1.0  # m [kg]
    viscous_damping: float = 0.5  # k_v [N s/m]
    piston_area: float = 3.776e-4  # S [m²]
    gas_constant: float = 300.0  # C = P0 v0 [Pa m³]
    hpa_volume: float = 1.5e-4  # v0, gas volume at precharge [m³]
    polytropic_exponent: float = 1.0  # n (1 = isothermal, the paper)
    cable_pretension: float = 1.0  # T_pre [N]
    link_inertia: float = 0.0  # J_link about the pulley axis [kg m²]
    link_mass: float = 0.0  # for gravity; 0 = off (the paper)
    link_com_distance: float = 0.075  # pulley axis to link centre of mass [m]
    gravity: float = 9.81  # [m/s²]
    mid_stroke: float = 0.075  # x0 [m]
    theta_mid: float = math.pi / 2  # θ0, both pistons at mid-stroke [rad]
    link_length: float = 0.15  # l_link, pulley centre A to link end B [m] (geometry only)
    thermal_time_constant: float = 0.0  # τ_th [s] of gas_law: thermal (docstring)

    def vector(self) -> np.ndarray:
        """The parameters in `PARAMETER_NAMES` order, as the models expect them."""
        return np.array([getattr(self, name) for name in PARAMETER_NAMES], dtype=float)

    def with_values(self, **values: float) -> JointParameters:
        """A copy with some fields replaced."""
        return replace(self, **values)

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain dict (field name → SI value)."""
        return asdict(self)

    @property
    def effective_inertia(self) -> float:
        """J_eff = J_link + 2 m r²: the pistons' masses reflected through the pulley."""
        return self.link_inertia + 2.0 * self.piston_mass * self.pulley_radius**2

    @property
    def joint_damping(self) -> float:
        """B = 2 k_v r² [N m s/rad]: the pistons' viscous damping reflected to the joint."""
        return 2.0 * self.viscous_damping * self.pulley_radius**2

    @property
    def link_weight_moment(self) -> float:
        """m_l g l_c [N m]: the link's weight times its lever arm about the pulley axis."""
        return self.link_mass * self.gravity * self.link_com_distance

    def gravity_moment(self, theta):
        """τ_g = −m_l g l_c cos θ [N m] on the link at angle θ (the model's gravity term)."""
        return -self.link_weight_moment * np.cos(theta)

    @property
    def precharge_pressure(self) -> float:
        """P0 = C / v0 [Pa]."""
        return self.gas_constant / self.hpa_volume


#: SI unit of every `JointParameters` field.
PARAMETER_UNITS: dict[str, str] = {
    "pulley_radius": "m",
    "piston_mass": "kg",
    "viscous_damping": "N s/m",
    "piston_area": "m^2",
    "gas_constant": "Pa m^3",
    "hpa_volume": "m^3",
    "polytropic_exponent": "1",
    "cable_pretension": "N",
    "link_inertia": "kg m^2",
    "link_mass": "kg",
    "link_com_distance": "m",
    "gravity": "m/s^2",
    "mid_stroke": "m",
    "theta_mid": "rad",
    "link_length": "m",
    "thermal_time_constant": "s",
}

#: Order of the numeric parameter vector that every symbolic model takes.
PARAMETER_NAMES: tuple[str, ...] = tuple(
    f.name for f in fields(JointParameters) if f.name != "link_length"
)


@dataclass(frozen=True)
class Limits:
    """Physical limits (docs/physics.md#limits).

    `None` means "the default that follows from the parameters": gas volume between v0/4
    (a bladder HPA's 4:1 compression) and v0; pressure implied by the gas-volume limit.
    `gas_pressure_min_ratio` (a bladder's bound in operation, typically 1.1: P ≥ 1.1 P0, so that
    the bladder never touches the poppet) caps the gas volume at v0 · ratio^(−1/n), the tighter
    of that and `gas_volume_max`.
    """

    gas_volume_min: float | None = None  # v_min [m³], default v0/4
    gas_volume_max: float | None = None  # v_max [m³], default v0
    stroke_min: float = 0.0  # x_min [m]
    stroke_max: float = 0.15  # x_max [m]
    flow_max: float = 2.0 * LITRE_PER_MINUTE  # q_max per valve [m³/s], a small proportional valve
    tension_min: float = 0.0  # T_min [N]
    pressure_max: float | None = None  # P_max [Pa], default implied by v_min
    gas_pressure_min_ratio: float | None = None  # P ≥ ratio × P0 in operation (bladder)

    def resolved(self, params: JointParameters, components=None) -> Limits:
        """The limits with every default filled in from `params` and, given the model's
        `components` (`models.components.ModelComponents`), their physical bounds: orifice
        valves cap the pressure at the supply pressure (a chamber cannot be charged above it)
        and bound the flow by the valve's full-open flow."""
        v_min = params.hpa_volume / 4.0 if self.gas_volume_min is None else self.gas_volume_min
        v_max = params.hpa_volume if self.gas_volume_max is None else self.gas_volume_max
        if self.gas_pressure_min_ratio is not None:  # P0 (v0/v)^n ≥ ratio P0
            bladder = params.hpa_volume * self.gas_pressure_min_ratio ** (
                -1.0 / params.polytropic_exponent
            )
            v_max = min(v_max, bladder)
        p_max = self.pressure_max
        if p_max is None:
            p0 = params.precharge_pressure
            p_max = p0 * (params.hpa_volume / v_min) ** params.polytropic_exponent
        q_max = self.flow_max
        valve = getattr(components, "orifice", None)
        if valve is not None:
            p_max = min(p_max, valve.supply_pressure)
            q_max = valve.flow_max
        return replace(
            self, gas_volume_min=v_min, gas_volume_max=v_max, pressure_max=p_max, flow_max=q_max
        )

    def check(self) -> list[str]:
        """Human-readable problems with these limits (empty when they are consistent)."""
        errors = []
        vmin, vmax = self.gas_volume_min, self.gas_volume_max
        if vmin is not None and vmin <= 0:
            errors.append(f"gas_volume_min must be > 0 m³, got {vmin}")
        if vmin is not None and vmax is not None and vmin >= vmax:
            errors.append(f"gas_volume_min ({vmin}) must be < gas_volume_max ({vmax})")
        if self.stroke_min >= self.stroke_max:
            errors.append(
                f"stroke_min ({self.stroke_min}) must be < stroke_max ({self.stroke_max})"
            )
        if self.flow_max <= 0:
            errors.append(f"flow_max must be > 0 m³/s, got {self.flow_max}")
        if self.tension_min < 0:
            errors.append(f"tension_min must be ≥ 0 N (cables only pull), got {self.tension_min}")
        if self.pressure_max is not None and self.pressure_max <= 0:
            errors.append(f"pressure_max must be > 0 Pa, got {self.pressure_max}")
        ratio = self.gas_pressure_min_ratio
        if ratio is not None and ratio < 1:
            errors.append(f"gas_pressure_min_ratio must be ≥ 1 (P ≥ ratio × P0), got {ratio}")
        return errors

    def as_dict(self) -> dict[str, float | None]:
        """The limits as a plain dict (None where a default applies)."""
        return asdict(self)


@dataclass(frozen=True)
class PaperGains:
    """Gains of the paper's model-based controller (Table I): K_E [N/m], γ and λ [1/s]."""

    spring_gain: float = 2500.0  # K_E
    gamma: float = -70.0
    lam: float = -100.0


#: The parameter sets by name; `lugo2019` is Table I of the paper.
PARAMETER_SETS: dict[str, JointParameters] = {"lugo2019": JointParameters()}


def parameter_set(name: str) -> JointParameters:
    """Look up a named parameter set."""
    try:
        return PARAMETER_SETS[name]
    except KeyError:
        known = ", ".join(sorted(PARAMETER_SETS))
        raise KeyError(f"unknown parameter set {name!r}; known: {known}") from None
