"""Estimating what the controller cannot measure, from the encoder and the pressure gauges only.

• Oil volumes: each gauge gives its chamber's gas volume through the gas law (v = C/P,
  isothermal), and eq. 3 turns it into the oil added, va = v0 − v ∓ S (x − x0).
• Oil volumes, filtered (`OilVolumeObserver`): the oil moves only through the valves, whose
  flows the controller commands, so the estimate is predicted by the commanded flow and
  corrected towards the gauges' value at a rate L (1/s): the gauges' noise is filtered, the
  commanded changes are not delayed.
• The external moment: a generalised-momentum observer (De Luca's residual) on the joint,
      τ̂ = K_o [ J_eff (θ̇ − θ̇(0)) − ∫ (τ − 2 k_v r² θ̇ + τ_g + τ̂) dt ],   τ = r (F1 − F2) from the
  gauges, τ_g = −m_l g l_c cos θ from the encoder (the model's gravity moment), a first-order
  estimate of τ_ext with bandwidth K_o (default 50 1/s), no acceleration needed.
"""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.control.base import Measurement
from bmvsa_ocp.models.components import IDEAL, ModelComponents, thermal
from bmvsa_ocp.models.components.friction import force as friction_force
from bmvsa_ocp.models.components.line import piston_damping_and_mass
from bmvsa_ocp.models.description import CHAMBERS
from bmvsa_ocp.models.gas import gas_volume
from bmvsa_ocp.models.joint import state_variables
from bmvsa_ocp.models.kinematics import (
    added_oil,
    joint_moment,
    piston_positions,
    piston_velocities,
)
from bmvsa_ocp.params import JointParameters


def estimate_state(
    params: JointParameters,
    m: Measurement,
    components: ModelComponents = IDEAL,
    predicted: np.ndarray | None = None,
) -> np.ndarray:
    """The state of the controller's model from one measurement: θ and θ̇ measured, the
    pistons' positions from the encoder (eq. 17; on elastic cables shifted by the stretch
    F_j/k_c that carries the gauges' force), the gas volumes from the gauges through the gas
    law, the oil added from both (eq. 3). What no sensor sees — gas temperatures, spool
    positions — is taken from `predicted` (the model's prediction of this sample, e.g. the
    last plan's next state), or the state at rest without one."""
    p = params.vector()
    C, v0 = params.gas_constant, params.hpa_volume
    c = components
    names = state_variables(c) if not c.ideal else ()
    prior = (
        dict(zip((v.name for v in names), predicted, strict=True))
        if predicted is not None and names
        else {}
    )
    P = m.pressures
    if c.gas_law == "thermal":
        temps = [prior.get(f"Tg{k}", thermal.WALL_TEMPERATURE) for k in CHAMBERS]
        v = [C * T / (thermal.WALL_TEMPERATURE * Pi) for T, Pi in zip(temps, P, strict=True)]
    else:
        v = [gas_volume(Pi, C, v0, 1.0) for Pi in P]
    x1, x2 = piston_positions(m.theta, p)
    if c.cable is not None:
        S = params.piston_area
        x1 += S * (P[1] - P[0]) / c.cable.stiffness
        x2 += S * (P[3] - P[2]) / c.cable.stiffness
    va1 = added_oil(x1, v[0], v[1], p)
    va2 = added_oil(x2, v[2], v[3], p)
    base = np.array([m.theta, m.omega, *va1, *va2])
    if not names:
        return base
    xd1, xd2 = piston_velocities(m.omega, p)
    values = {"x1": x1, "x2": x2, "xd1": xd1, "xd2": xd2}
    values.update(
        {f"Tg{k}": T for k, T in zip(CHAMBERS, temps, strict=True)}
        if c.gas_law == "thermal"
        else {}
    )
    values.update({f"spool{k}": prior.get(f"spool{k}", 0.0) for k in CHAMBERS})
    return np.concatenate([base, [values[v.name] for v in names[6:]]])


class MomentObserver:
    """Generalised-momentum observer of τ_ext (module docstring), discretised at `dt`."""

    def __init__(
        self,
        params: JointParameters,
        dt: float,
        gain: float = 50.0,
        components: ModelComponents = IDEAL,
    ) -> None:
        self.p, self.dt, self.gain = params, dt, gain
        self._p = params.vector()
        # hoses add mass and damping to each piston; seal friction is a known moment: both are
        # in the model's momentum balance, so that τ̂ is the external moment alone
        self._friction = components.friction
        hose = (0.0, 0.0)
        if components.line is not None:
            hose = piston_damping_and_mass(components.line, params.piston_area)
        r2 = 2 * params.pulley_radius**2
        self._inertia = params.effective_inertia + r2 * hose[1]
        self._damping = params.joint_damping + r2 * hose[0]
        self.reset()

    def reset(self) -> None:
        """Forget the history: the next `update` starts a new estimate from zero."""
        self._p0: float | None = None
        self._integral = 0.0
        self.estimate = 0.0

    def update(self, m: Measurement) -> float:
        """Advance the generalised-momentum observer by one sample and return the estimated external
        moment τ_ext [N m]."""
        p = self.p
        S = p.piston_area
        P = m.pressures
        tau = joint_moment(S * (P[1] - P[0]), S * (P[3] - P[2]), self._p)  # F = S (P2 − P1)
        momentum = self._inertia * m.omega
        if self._p0 is None:
            self._p0 = momentum
        damping = self._damping * m.omega
        if self._friction is not None:  # −r (F_f(ẋ1) − F_f(ẋ2)), ẋ1 = −ẋ2 = r θ̇
            damping += (
                2
                * p.pulley_radius
                * float(friction_force(self._friction, p.pulley_radius * m.omega))
            )
        tau_g = p.gravity_moment(m.theta)  # the link's weight, as the model has it
        self.estimate = self.gain * (momentum - self._p0 - self._integral)
        self._integral += self.dt * (tau - damping + tau_g + self.estimate)
        return self.estimate


class OilVolumeObserver:
    """vâ ← vâ + dt q + L dt (va_gauges − vâ): prediction by the commanded flows q (the only
    way oil moves), correction towards the gauges' oil volumes at the rate `gain` L [1/s].
    With exact gauges and valves it returns the gauges' value; with noisy gauges it is their
    first-order filter (bandwidth L) around the flow-driven prediction."""

    def __init__(self, dt: float, gain: float = 50.0) -> None:
        if not 0 < gain * dt <= 1:
            raise ValueError(f"oil observer gain × dt must be in (0, 1], got {gain * dt:g}")
        self.dt, self.gain = dt, gain
        self.reset()

    def reset(self) -> None:
        """Forget the estimate: the next `update` starts from the gauges' value."""
        self.estimate: np.ndarray | None = None

    def update(self, measured: np.ndarray, flows: np.ndarray) -> np.ndarray:
        """One sample: `measured` oil volumes from the gauges [m³], `flows` the flows commanded
        over the sample that ended [m³/s]; returns the filtered oil volumes [m³]."""
        measured = np.asarray(measured, dtype=float)
        if self.estimate is None:
            self.estimate = measured.copy()
        else:
            predicted = self.estimate + self.dt * np.asarray(flows, dtype=float)
            self.estimate = predicted + self.gain * self.dt * (measured - predicted)
        return self.estimate.copy()
