"""Co-design of the joint: the HPA gas volume v0, the precharge, the piston area S, the
pulley radius r and the gas's thermal time constant τ_th as decision variables of the OCP,
together with the trajectory (issue 5, part 2; S, r and τ_th: issue 14, item 4).

The design variables z enter the generic transcription as a `DesignSpace` (see
`collocation.py`); this module says which they are and how they set the model's parameters:

precharge              design z                  model parameters
  fixed_pressure       [v0]                      v0 = z0, C = P0 v0, P0 = C/v0 of `model` kept
  fixed_gas_constant   [v0]                      v0 = z0, C of `model` kept (P0 = C/v0 falls)
  {min, max}           [v0, P0]                  v0 = z0, C = z1 z0
Each of v0, S, r and τ_th is a decision variable only when its bounds are given (at least one
of them, or the precharge's); without `hpa_volume` v0 is the model's, and the two fixed
precharge modes coincide. S, r and τ_th, when given, follow v0 and P0 in z, and replace the
model's values: z = [v0?, P0?, S?, r?, τ_th?]. τ_th needs `model.gas_law: thermal` (it is the
time constant of that law's heat exchange, an entry of the parameter vector; the other laws
read none); what it trades is in docs/physics.md#the-gas-as-a-design-choice.

Cost: `volume_weight` · (total HPA volume 4 v0) / 1 L, plus the problem's own running cost
(its `weights`, at least the flow effort) as a small trajectory regularisation. The goal "the
smallest v0 that performs the task" is lexicographic; the regularisation still pulls v0 up
where a larger accumulator needs less flow, by about its gradient over `volume_weight`. On
problems/hpa_codesign.yaml (10 N m/rad) v0* was 0.258287 L at weight 1, 0.258136 L at 10,
0.2581310 L at 100 (the default), 0.2581305 L at 1e3 and 1e4: at 100 the pull is 2e-6 of v0.
Without v0 among the design variables the volume term is left out (it would be a constant):
the design then minimises the trajectory's own cost, e.g. the flow effort over r. With v0
free, S and r go to their lower bounds: the softest state's stiffness grows with (r S)² (below),
so a smaller lever or piston needs a smaller accumulator for the same stiffness.

The gas-volume limits follow the design (v_min = v0/4, v_max = v0: the path rows are v/v0,
bounded by the ratios), so absolute `limits.gas_volume_min/max` are refused while v0 is a
design variable.
The stiffness band is a hard constraint (the task is "hold the stiffness"; a design that
cannot is infeasible, not a miss), and the initial state is free: an equilibrium of the
design, constrained by the rows `INITIAL_ROWS` below instead of x(0) = x_init.

Closed form (static hold, isothermal, no load): the softest state has all four gas volumes
at v_max = v0, K_joint = 2 r² · 2 C S² / v0² (eq. 4, 19). Holding K ≤ K_target (1 + tol)
then needs, with C = P0 v0, v0 ≥ 4 r² P0 S² / (K_target (1 + tol)), and with C fixed,
v0 ≥ sqrt(4 r² C S² / (K_target (1 + tol))). Under a static moment τ (external and gravity)
the actuators must differ in force, F1 − F2 = −τ/r; an actuator with force F is softest with
its low-pressure chamber at v0 and the other at 1/v = 1/v0 + |F|/(S C), so
K_joint,min = r² C S² Σ_j [1/v0² + (1/v0 + |F_j|/(S C))²], least for F1 = −F2 unless a cable
would go slack (T_pre + F_j ≥ T_min), and v0_min solves K_joint,min(v0) = K_target (1 + tol):
`static_minimum_volume`.
"""

from __future__ import annotations

from typing import Literal

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from bmvsa_ocp.models.components import ModelComponents, thermal
from bmvsa_ocp.models.description import names
from bmvsa_ocp.models.gas import EXPONENT_NOT_A_DESIGN
from bmvsa_ocp.ocp.collocation import DesignSpace
from bmvsa_ocp.params import PARAMETER_NAMES, JointParameters

_STRICT = ConfigDict(extra="forbid", frozen=True, validate_default=True)
PRECHARGE_MODES = ("fixed_pressure", "fixed_gas_constant")
#: Scales of the design variables in the NLP: v0 in 0.1 L, P0 in MPa, S in cm², r in cm, τ_th
#: in s.
DESIGN_SCALE = {
    "hpa_volume": 1e-4,
    "precharge_pressure": 1e6,
    "piston_area": 1e-4,
    "pulley_radius": 1e-2,
    "thermal_time_constant": 1.0,
}
#: The design fields that take bounds, in the NLP's order (the precharge's: `precharge`).
BOUNDED_FIELDS = ("hpa_volume", "piston_area", "pulley_radius", "thermal_time_constant")
#: Fields asked for as co-design variables that are not, and why (instead of "extra input").
NOT_DESIGN_VARIABLES = {"polytropic_exponent": EXPONENT_NOT_A_DESIGN}
#: The volume cost is the total HPA volume (four accumulators) in litres.
TOTAL_VOLUME_UNIT = 1e-3
#: Rows of the free initial equilibrium: θ = θ0, θ̇ = 0, θ̈ = 0 (static under τ_ext(0) and
#: gravity). Every path row (gas volumes, stroke, tensions, pressures, the stiffness band) holds
#: at t = 0 too, so the pre-load and the two actuators' stiffness split are the design's choice.
INITIAL_ROWS = ("theta", "omega", "omega_dot")
INITIAL_SCALE = np.array([1.0, 1.0, 10.0])


class DesignBounds(BaseModel):
    """Bounds (and an optional guess) of one design variable, SI units."""

    model_config = _STRICT
    min: float = Field(
        gt=0,
        description="lower bound, the field's SI unit (v0 [m³], P0 [Pa], S [m²], r [m], τ_th [s])",
    )
    max: float = Field(gt=0, description="upper bound, the field's SI unit")
    guess: float | None = Field(
        None, gt=0, description="default: see `CodesignSettings.guess`, within [min, max]"
    )

    @model_validator(mode="after")
    def _ordered(self):
        if self.min >= self.max:
            raise ValueError(f"min ({self.min}) must be < max ({self.max})")
        if self.guess is not None and not self.min <= self.guess <= self.max:
            raise ValueError(f"guess ({self.guess}) must lie within [min, max]")
        return self


class CodesignSettings(BaseModel):
    """The `codesign:` section of a problem file: which design fields are decision variables."""

    model_config = _STRICT
    hpa_volume: DesignBounds | None = Field(
        None, description="v0, gas volume at precharge [m³]; null: the model's v0, fixed"
    )
    piston_area: DesignBounds | None = Field(
        None, description="S, piston area [m²]; null: the model's S, fixed"
    )
    pulley_radius: DesignBounds | None = Field(
        None, description="r, pulley radius [m]; null: the model's r, fixed"
    )
    thermal_time_constant: DesignBounds | None = Field(
        None,
        description="τ_th, the gas's thermal time constant [s] (needs `model.gas_law: "
        "thermal`); null: the model's τ_th, fixed",
    )
    precharge: Literal["fixed_pressure", "fixed_gas_constant"] | DesignBounds = Field(
        "fixed_pressure",
        description="keep P0 (C = P0 v0), keep C, or bounds of P0 [Pa] as a decision variable",
    )
    volume_weight: float = Field(
        100.0,
        gt=0,
        description="on the total HPA volume 4 v0 in litres (the trajectory's own "
        "cost is the regularisation); unused while v0 is fixed",
    )

    @model_validator(mode="before")
    @classmethod
    def _not_design_variables(cls, data):
        """Say why a field that is no co-design variable is refused (`NOT_DESIGN_VARIABLES`)."""
        for name, why in NOT_DESIGN_VARIABLES.items():
            if isinstance(data, dict) and name in data:
                raise ValueError(why)
        return data

    @field_validator("precharge", mode="before")
    @classmethod
    def _one_precharge(cls, v):
        """One message for either form (not pydantic's one per union member)."""
        if isinstance(v, dict):
            try:
                return DesignBounds.model_validate(v)
            except ValidationError as exc:
                err = exc.errors()[0]
                where = ".".join(str(p) for p in err["loc"])
                raise ValueError(
                    f"bounds of P0 [Pa]: {where + ': ' if where else ''}{err['msg']}"
                ) from None
        if v not in PRECHARGE_MODES:
            raise ValueError(
                f"expected one of {', '.join(map(repr, PRECHARGE_MODES))} or bounds "
                "{min, max} of P0 [Pa] as a decision variable"
            )
        return v

    @model_validator(mode="after")
    def _some_design(self):
        """A co-design without a design variable is an ordinary problem: refused, so that a
        misspelt or forgotten key is not silently a fixed design."""
        if not self.names:
            raise ValueError(
                "expected at least one design variable: bounds {min, max} of "
                + ", ".join(BOUNDED_FIELDS)
                + ", or of the precharge"
            )
        return self

    @property
    def names(self) -> tuple[str, ...]:
        """The design variables, in the NLP's order: v0, P0, S, r, τ_th (those given)."""
        free = isinstance(self.precharge, DesignBounds)
        return (
            (("hpa_volume",) if self.hpa_volume is not None else ())
            + (("precharge_pressure",) if free else ())
            + tuple(n for n in BOUNDED_FIELDS[1:] if getattr(self, n) is not None)
        )

    @property
    def mode(self) -> str:
        """How the precharge follows v0: fixed_pressure, fixed_gas_constant or free_pressure."""
        return "free_pressure" if isinstance(self.precharge, DesignBounds) else self.precharge

    def _bounds(self) -> list[DesignBounds]:
        """The bounds of each design variable, in `names` order."""
        return [
            self.precharge if n == "precharge_pressure" else getattr(self, n) for n in self.names
        ]

    def lower(self) -> np.ndarray:
        """Lower bounds of the design variables (SI)."""
        return np.array([b.min for b in self._bounds()])

    def upper(self) -> np.ndarray:
        """Upper bounds of the design variables (SI)."""
        return np.array([b.max for b in self._bounds()])

    def guess(self, params: JointParameters, stiffness: tuple[float, float]) -> np.ndarray:
        """The design the solve starts from: the given guesses; else P0, S and r in the
        geometric middle of their bounds, and v0 in the geometric middle of the range that
        holds the task's lowest and highest stiffness targets at rest (`static_volume_range`,
        at the guessed P0, S and r; τ_th does not change a state at rest), clipped to its
        bounds."""
        z = {
            n: (np.sqrt(b.min * b.max) if b.guess is None else b.guess)
            for n, b in zip(self.names, self._bounds(), strict=True)
            if n != "hpa_volume"
        }
        if self.hpa_volume is not None and self.hpa_volume.guess is not None:
            z["hpa_volume"] = self.hpa_volume.guess
        elif self.hpa_volume is not None:
            fixed = {n: z[n] for n in ("piston_area", "pulley_radius") if n in z}
            if "precharge_pressure" in z:  # the precharge guess sets C = P0 v0
                fixed["gas_constant"] = z["precharge_pressure"] * params.hpa_volume
            at = params.with_values(**fixed)
            mode = "fixed_gas_constant" if self.mode == "fixed_gas_constant" else "fixed_pressure"
            soft, stiff = static_volume_range(at, stiffness, mode)
            v0 = np.sqrt(soft * stiff) if stiff > soft else soft
            z["hpa_volume"] = float(np.clip(v0, self.hpa_volume.min, self.hpa_volume.max))
        return np.array([z[n] for n in self.names], dtype=float)


def design_space(settings: CodesignSettings) -> DesignSpace:
    """The symbolic design map and cost for the transcription (module docstring table)."""
    names = settings.names
    z = ca.SX.sym("z", len(names))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    zi = {n: z[i] for i, n in enumerate(names)}
    i_v0, i_c = PARAMETER_NAMES.index("hpa_volume"), PARAMETER_NAMES.index("gas_constant")
    v0 = zi.get("hpa_volume", p[i_v0])
    if settings.mode == "fixed_pressure":
        gas_constant = p[i_c] / p[i_v0] * v0  # P0 of the call-time parameters, kept
    elif settings.mode == "fixed_gas_constant":
        gas_constant = p[i_c]
    else:
        gas_constant = zi["precharge_pressure"] * v0
    rows = [p[i] for i in range(len(PARAMETER_NAMES))]
    rows[i_v0], rows[i_c] = v0, gas_constant
    for name in BOUNDED_FIELDS[1:]:
        if name in zi:
            rows[PARAMETER_NAMES.index(name)] = zi[name]
    # with v0 fixed the volume term is a constant: the trajectory's cost alone (module docstring)
    volume = settings.volume_weight * 4 * v0 / TOTAL_VOLUME_UNIT
    cost = volume if "hpa_volume" in zi else ca.SX(0.0)
    return DesignSpace(
        names=names,
        scale=np.array([DESIGN_SCALE[n] for n in names]),
        parameters=ca.Function("design_parameters", [z, p], [ca.vertcat(*rows)]),
        cost=ca.Function("design_cost", [z, p], [cost]),
    )


def design_components(components: ModelComponents, params: JointParameters) -> ModelComponents:
    """The model's components at a design's parameters `params`: a thermal gas with their
    τ_th (a decision variable of the co-design, so that the components exported with the
    optimum say which); other components as they are."""
    tau = params.thermal_time_constant
    if components.gas_law != "thermal" or components.thermal_time_constant == tau:
        return components
    return components.model_copy(update={"thermal_time_constant": tau})


def design_parameters(params: JointParameters, settings: CodesignSettings, z) -> JointParameters:
    """The joint's parameters for the design z (the same map as the NLP's)."""
    vec = np.array(design_space(settings).parameters(z, params.vector())).ravel()
    return params.with_values(**dict(zip(PARAMETER_NAMES, vec.tolist(), strict=True)))


#: The gas temperatures of a thermal model: a joint at rest has them at the wall temperature
#: (with the volumes still, dT/dt = 0 only at T = T_w), so a free initial state at rest pins them;
#: left free, the solve would start from a hot gas and let it cool to soften the joint.
GAS_TEMPERATURE_ROWS = names(thermal.states())
#: Rows a free initial state may be constrained by (`initial_rows`): the link's angle, rate
#: and acceleration, log K_joint_eq, the oil's equilibrium stiffness (a level to pin), and the
#: gas temperatures of a thermal model (in its state scale, 10 K).
INITIAL_ROW_SCALES = {
    "theta": 1.0,
    "omega": 1.0,
    "omega_dot": 10.0,
    "log_stiffness_eq": 1.0,
    **{v.name: v.scale for v in thermal.states()},
}


def initial_rows(model, names: tuple[str, ...] = INITIAL_ROWS, references: int = 2) -> ca.Function:
    """(x, u, d, r, p) -> the named rows of a free initial state (`INITIAL_ROW_SCALES`; the
    default, `INITIAL_ROWS`, is a static equilibrium: θ, θ̇, θ̈; a thermal model's at rest adds
    `GAS_TEMPERATURE_ROWS`); r has `references` rows."""
    x, u, d = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("d", model.nd)
    r, p = ca.SX.sym("r", references), ca.SX.sym("p", model.np)
    y = model.outputs(x, u, d, p)
    out = {name: y[i] for i, name in enumerate(model.output_names)}
    values = {
        "theta": x[0],
        "omega": x[1],
        "omega_dot": out["omega_dot"],
        "log_stiffness_eq": ca.log(out["K_joint_eq"]),
    }
    values.update(
        {n: x[model.state_names.index(n)] for n in GAS_TEMPERATURE_ROWS if n in model.state_names}
    )
    rows = ca.vertcat(*[values[n] for n in names]) if names else ca.SX(0, 1)
    return ca.Function("initial_rows", [x, u, d, r, p], [rows])


def static_forces(params: JointParameters, theta: float, tau_ext: float, tension_min: float):
    """The actuator forces (F1, F2) [N] of the softest static hold at θ: F1 − F2 = −τ/r, equal
    magnitudes unless the slack cable's tension T_pre + F ≥ T_min binds."""
    diff = -(tau_ext + params.gravity_moment(theta)) / params.pulley_radius
    low = max(-abs(diff) / 2, tension_min - params.cable_pretension)
    high = low + abs(diff)
    return (high, low) if diff >= 0 else (low, high)


def static_minimum_volume(
    params: JointParameters,
    stiffness: float,
    mode: str,
    band: float = 0.0,
    forces: tuple[float, float] = (0.0, 0.0),
) -> float:
    """The smallest v0 that holds `stiffness` (1 + band) at rest with actuator `forces`,
    isothermal (module docstring); `mode` "fixed_pressure" keeps P0 = C/v0 of `params`,
    "fixed_gas_constant" keeps C."""
    from scipy.optimize import brentq

    if mode not in ("fixed_pressure", "fixed_gas_constant"):
        raise ValueError(f"no closed form for precharge mode {mode!r}")
    r, S = params.pulley_radius, params.piston_area

    def softest(v0: float) -> float:
        C = params.precharge_pressure * v0 if mode == "fixed_pressure" else params.gas_constant
        return r**2 * C * S**2 * sum(1 / v0**2 + (1 / v0 + abs(f) / (S * C)) ** 2 for f in forces)

    target = stiffness * (1 + band)
    return float(brentq(lambda v: np.log(softest(v) / target), 1e-9, 10.0, xtol=1e-16, rtol=1e-14))


def static_volume_range(
    params: JointParameters, stiffness: tuple[float, float], mode: str
) -> tuple[float, float]:
    """v0 from which the softest state holds the lowest target (all gas volumes at v0) to the
    v0 up to which the stiffest holds the highest (all at v0/4: 16 times as stiff), at rest,
    unloaded, isothermal; the first exceeds the second when no v0 spans both."""
    low, high = stiffness
    return (
        static_minimum_volume(params, low, mode),
        static_minimum_volume(params, high / 16, mode),
    )


def design_report(settings: CodesignSettings, params: JointParameters) -> dict:
    """The optimal design as exported: v0, P0, C, S, r, total HPA volume (and τ_th when it is
    a decision variable), which bounds bind."""
    z = [getattr(params, n) for n in settings.names]
    lo, hi = settings.lower(), settings.upper()
    at = [
        f"{n}_{side}"
        for n, zi, a, b in zip(settings.names, z, lo, hi, strict=True)
        for side, hit in (("min", zi <= a * (1 + 1e-6)), ("max", zi >= b * (1 - 1e-6)))
        if hit
    ]
    return {
        "variables": list(settings.names),
        "precharge": settings.mode,
        "hpa_volume": params.hpa_volume,
        "precharge_pressure": params.precharge_pressure,
        "gas_constant": params.gas_constant,
        "piston_area": params.piston_area,
        "pulley_radius": params.pulley_radius,
        "total_hpa_volume": 4 * params.hpa_volume,
        **(
            {"thermal_time_constant": params.thermal_time_constant}
            if "thermal_time_constant" in settings.names
            else {}
        ),
        "bounds": {n: [float(a), float(b)] for n, a, b in zip(settings.names, lo, hi, strict=True)},
        "at_bounds": at,
    }
