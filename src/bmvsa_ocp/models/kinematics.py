"""The geometric relations of the joint, in one place (eq. 3 and eq. 17).

Every layer that needs them — the symbolic model, the observer, the paper's controller, the
initial-guess and equilibrium solvers — calls these functions; nothing re-derives them. They
work on CasADi symbols and on floats alike. `p` is the numeric parameter vector in
`PARAMETER_NAMES` order (`JointParameters.vector()`), or anything indexable the same way.

Sign convention (docs/physics.md#sign-conventions): x is the piston position from the cylinder's
left end, pointing away from the pulley; chamber 1 shrinks and chamber 2 grows as x increases.
"""

from __future__ import annotations

from bmvsa_ocp.params import PARAMETER_NAMES


def param(p, name: str):
    """Entry `name` of the parameter vector `p` (order `PARAMETER_NAMES`)."""
    return p[PARAMETER_NAMES.index(name)]


def piston_positions(theta, p) -> tuple:
    """Rigid-cable piston positions (x1, x2) [m] at joint angle θ (eq. 17):
    x1 = x0 + r (θ − θ0), x2 = x0 − r (θ − θ0)."""
    r, x0, th0 = param(p, "pulley_radius"), param(p, "mid_stroke"), param(p, "theta_mid")
    return x0 + r * (theta - th0), x0 - r * (theta - th0)


def piston_velocities(omega, p) -> tuple:
    """Rigid-cable piston velocities (ẋ1, ẋ2) = (r θ̇, −r θ̇) [m/s] (eq. 17 differentiated)."""
    r = param(p, "pulley_radius")
    return r * omega, -r * omega


def gas_volumes(position, added_oil_1, added_oil_2, p) -> tuple:
    """Gas volumes (v1, v2) [m³] of one actuator at piston position x with oil va1, va2 added
    (eq. 3, about mid-stroke): v1 = v0 − va1 − S (x − x0), v2 = v0 − va2 + S (x − x0)."""
    S, v0, x0 = param(p, "piston_area"), param(p, "hpa_volume"), param(p, "mid_stroke")
    return v0 - added_oil_1 - S * (position - x0), v0 - added_oil_2 + S * (position - x0)


def added_oil(position, gas_volume_1, gas_volume_2, p) -> tuple:
    """Inverse of `gas_volumes`: the oil (va1, va2) [m³] that gives these gas volumes at
    piston position x (eq. 3 solved for va)."""
    S, v0, x0 = param(p, "piston_area"), param(p, "hpa_volume"), param(p, "mid_stroke")
    return v0 - gas_volume_1 - S * (position - x0), v0 - gas_volume_2 + S * (position - x0)


def joint_moment(force_1, force_2, p):
    """Joint moment τ = r (F1 − F2) [N m] of the piston forces F1, F2 [N] (each positive
    along its x): the transpose of eq. 17's Jacobian, ∂(x1, x2)/∂θ = (r, −r), applied to them
    (the pistons' pressure moment; with the cable tensions it is eq. 18's τ_cable)."""
    return param(p, "pulley_radius") * (force_1 - force_2)
