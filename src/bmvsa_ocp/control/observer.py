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
from bmvsa_ocp.models.gas import gas_volume
from bmvsa_ocp.params import JointParameters


def estimate_state(params: JointParameters, m: Measurement) -> np.ndarray:
    """[θ, θ̇, va11, va12, va21, va22] from one measurement (the controller's model)."""
    p = params
    S, C, v0 = p.piston_area, p.gas_constant, p.hpa_volume
    dx = p.pulley_radius * (m.theta - p.theta_mid)
    pos = (dx, -dx)  # x_j − x0 (eq. 17)
    v = [gas_volume(P, C, v0, 1.0) for P in m.pressures]
    va = [
        v0 - v[0] - S * pos[0],
        v0 - v[1] + S * pos[0],
        v0 - v[2] - S * pos[1],
        v0 - v[3] + S * pos[1],
    ]
    return np.array([m.theta, m.omega, *va])


class MomentObserver:
    """Generalised-momentum observer of τ_ext (module docstring), discretised at `dt`."""

    def __init__(self, params: JointParameters, dt: float, gain: float = 50.0) -> None:
        self.p, self.dt, self.gain = params, dt, gain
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
        r, S = p.pulley_radius, p.piston_area
        P = m.pressures
        tau = r * S * ((P[1] - P[0]) - (P[3] - P[2]))  # r (F1 − F2), F = S (P2 − P1)
        momentum = p.effective_inertia * m.omega
        if self._p0 is None:
            self._p0 = momentum
        damping = p.joint_damping * m.omega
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
