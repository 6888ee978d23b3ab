"""An extended Kalman filter on the controller's own model (issue 12, item 4).

The filter's state is the model's, z = [θ, θ̇, va11, va12, va21, va22, τ_ext], with the
external moment a random walk (it changes in steps the filter cannot foresee). It predicts
with the joint model integrated over one sample (classical RK4, `SUBSTEPS` steps) under the
flows commanded over that sample, and corrects with what the sensors give: the encoder's θ
and the four gauges' pressures (eq. 2 of the gas volumes, eq. 3). Neither θ̇ nor τ_ext is
measured: both come out of the filter, which is the point — a rate differenced from a
quantised encoder is noise at 200 Hz, and the momentum observer needs a rate.

Noise model (the covariances are those of the sensors, not tuning knobs):
- R: the encoder's quantisation, resolution² / 12, and the gauges' σ² (`gauge_noise`);
- Q per sample: the moment's random walk σ_τ² dt (`moment_rate` σ_τ [N m/√s]: a 0.5 N m step
  is followed in a few samples), the model's acceleration error (`acceleration_noise`
  [rad/s²/√s]) on θ̇, and the valves' flow error (`flow_noise`, a fraction of q_max) on the oil.
A dropped-out gauge (NaN) is left out of that sample's correction.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from bmvsa_ocp.control.base import Measurement
from bmvsa_ocp.models.description import GAUGES
from bmvsa_ocp.params import JointParameters

#: RK4 steps per sample in the filter's prediction
SUBSTEPS = 2


@dataclass(frozen=True)
class EkfNoise:
    """The filter's covariances (module docstring), SI units."""

    encoder_resolution: float = 2 * np.pi / 65536
    gauge_noise: float = 5000.0
    moment_rate: float = 20.0
    acceleration_noise: float = 50.0
    flow_noise: float = 0.02


class ExtendedKalmanFilter:
    """θ, θ̇, the oil volumes and τ_ext from the encoder and the gauges (module docstring)."""

    def __init__(
        self,
        model,
        params: JointParameters,
        dt: float,
        flow_max: float,
        noise: EkfNoise | None = None,
    ) -> None:
        self.model, self.params, self.dt = model, params, dt
        self.noise = noise or EkfNoise()
        self._p = params.vector()
        n = self.noise
        nx = model.nx
        self.nz = nx + 1
        self._predict, self._measure = self._functions()
        q = np.zeros(self.nz)
        q[1] = n.acceleration_noise**2 * dt
        q[2:6] = (n.flow_noise * flow_max) ** 2 * dt
        q[nx] = n.moment_rate**2 * dt
        self._Q = np.diag(q)
        self._R = np.diag([n.encoder_resolution**2 / 12] + [max(n.gauge_noise, 1.0) ** 2] * 4)
        self.z: np.ndarray | None = None
        self.P: np.ndarray | None = None

    def _functions(self) -> tuple[ca.Function, ca.Function]:
        """(z, u) -> (z⁺, ∂z⁺/∂z) over one sample, and z -> (y, ∂y/∂z)."""
        m, nx = self.model, self.model.nx
        z = ca.SX.sym("z", nx + 1)
        u = ca.SX.sym("u", m.nu)
        x, tau = z[:nx], z[nx]
        h = self.dt / SUBSTEPS
        for _ in range(SUBSTEPS):
            k1 = m.ode(x, u, tau, self._p)
            k2 = m.ode(x + h / 2 * k1, u, tau, self._p)
            k3 = m.ode(x + h / 2 * k2, u, tau, self._p)
            k4 = m.ode(x + h * k3, u, tau, self._p)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        z_next = ca.vertcat(x, tau)
        predict = ca.Function("ekf_predict", [z, u], [z_next, ca.jacobian(z_next, z)])
        out = m.output_function(GAUGES)
        y = ca.vertcat(z[0], out(z[:nx], ca.DM.zeros(m.nu), z[nx], self._p))
        measure = ca.Function("ekf_measure", [z], [y, ca.jacobian(y, z)])
        return predict, measure

    def reset(self, x0: np.ndarray, tau0: float = 0.0) -> None:
        """Start from the state `x0` (e.g. the gauges' estimate at rest) and the moment τ0."""
        self.z = np.concatenate([np.asarray(x0, dtype=float), [tau0]])
        scale = np.concatenate([np.asarray(self.model.state_scale, dtype=float), [1.0]])
        self.P = np.diag((1e-2 * scale) ** 2)

    def update(self, m: Measurement, flows: np.ndarray) -> tuple[np.ndarray, float]:
        """One sample: predict with the `flows` commanded over the sample that ended, correct
        with the encoder and the gauges that read. Returns (state, τ_ext estimate)."""
        z_pred, F = self._predict(self.z, flows)
        z = np.array(z_pred).ravel()
        F = np.array(F)
        P = F @ self.P @ F.T + self._Q
        y_hat, H = self._measure(z)
        y = np.concatenate([[m.theta], np.asarray(m.pressures, dtype=float)])
        rows = np.isfinite(y)
        H = np.array(H)[rows]
        innovation = y[rows] - np.array(y_hat).ravel()[rows]
        S = H @ P @ H.T + self._R[np.ix_(rows, rows)]
        K = np.linalg.solve(S, H @ P).T
        self.z = z + K @ innovation
        self.P = (np.eye(self.nz) - K @ H) @ P
        return self.z[:-1].copy(), float(self.z[-1])
