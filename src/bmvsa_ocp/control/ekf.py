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

One sample of the filter — prediction and correction, z and P in, z⁺ and P⁺ out — is one
CasADi Function (`ExtendedKalmanFilter.function`): the Python filter calls it, and the
generated C step of the NMPC (`codegen.step`) has the same Function in its graph, so that
the filter exists once.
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
        q = np.zeros(self.nz)
        q[1] = n.acceleration_noise**2 * dt
        q[2:6] = (n.flow_noise * flow_max) ** 2 * dt
        q[nx] = n.moment_rate**2 * dt
        self._Q = np.diag(q)
        self._R = np.diag([n.encoder_resolution**2 / 12] + [max(n.gauge_noise, 1.0) ** 2] * 4)
        #: one sample of the filter, `update_function`: the Python filter calls it, and the
        #: generated C step (`codegen.step`) has it in its graph
        self.function = self.update_function()
        self.z: np.ndarray | None = None
        self.P: np.ndarray | None = None

    def numbers(self) -> dict[str, np.ndarray]:
        """The filter's numbers, by name (the inputs of `update_function(constants="input")`
        after y, in this order): the model's parameters, the process noise's diagonal and
        the sensors' σ."""
        return {
            "ekf_params": self._p,
            "ekf_process_noise": np.diag(self._Q).copy(),
            "ekf_sensor_sigma": np.sqrt(np.diag(self._R)),
        }

    def update_function(self, constants: str = "baked") -> ca.Function:
        """One sample of the filter as an SX Function,

            ekf_update(z[nz], P[nz×nz], u[nu], y[5]) -> (z⁺[nz], P⁺[nz×nz])

        with y = [θ, P11, P12, P21, P22] as measured: the prediction over the sample (RK4,
        `SUBSTEPS` steps, under the flows u commanded over it) and the correction. A reading
        that is not finite (a dropped-out gauge: NaN) is left out: its row of H and its
        innovation are zero, which decouples it in S = H P Hᵀ + R and zeroes its gain column —
        the same as correcting with the other rows alone.

        With `constants="input"` the filter's numbers (`numbers`) are three more inputs
        (p, the process noise's diagonal, the sensors' σ) instead of constants: one graph
        for every design (the compiled NMPC step, `codegen.step`)."""
        m, nx, nz = self.model, self.model.nx, self.nz
        if constants == "input":
            numbers = [ca.SX.sym(name, v.size) for name, v in self.numbers().items()]
            p, q_diag, sigma = numbers
            process_noise = ca.diag(q_diag)
        else:
            numbers, p = [], ca.DM(self._p)
            process_noise = ca.DM(self._Q)
            sigma = ca.DM(np.sqrt(np.diag(self._R)))
        z = ca.SX.sym("z", nz)
        P = ca.SX.sym("P", nz, nz)
        u = ca.SX.sym("u", m.nu)
        y = ca.SX.sym("y", 5)
        x, tau = z[:nx], z[nx]
        h = self.dt / SUBSTEPS
        for _ in range(SUBSTEPS):
            k1 = m.ode(x, u, tau, p)
            k2 = m.ode(x + h / 2 * k1, u, tau, p)
            k3 = m.ode(x + h / 2 * k2, u, tau, p)
            k4 = m.ode(x + h * k3, u, tau, p)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        z_pred = ca.vertcat(x, tau)
        F = ca.jacobian(z_pred, z)
        P_pred = F @ P @ F.T + process_noise
        # the measurement at the predicted state (eq. 2 of the gas volumes, eq. 3)
        zs = ca.SX.sym("zs", nz)
        ps = ca.SX.sym("ps", self._p.size)  # the parameters an input: symbolic ones included
        out = m.output_function(GAUGES)
        y_of = ca.vertcat(zs[0], out(zs[:nx], ca.DM.zeros(m.nu), zs[nx], ps))
        measure = ca.Function("ekf_measure", [zs, ps], [y_of, ca.jacobian(y_of, zs)])
        y_hat, H = measure(z_pred, p)
        # whitened by the sensors' σ (R becomes I): unwhitened, S's diagonal spans 1e-9 rad²
        # to 1e7 Pa²
        read = ca.fabs(y) < np.inf  # false for NaN (and ±inf)
        innovation = ca.if_else(read, (y - y_hat) / sigma, 0.0)
        H = ca.repmat(ca.if_else(read, 1 / sigma, 0.0), 1, nz) * H
        S = H @ P_pred @ H.T + ca.DM.eye(5)
        # S (symmetric positive definite) solved by its Cholesky factor, S = Cᵀ C: CasADi's
        # symbolic QR of the whitened S (cond ≈ 4e5) lost up to 2e-7 of θ̇ per sample against
        # NumPy's LU, the Cholesky solve 2e-12 (measured)
        C = ca.chol(S)
        K = ca.solve(C, ca.solve(C.T, H @ P_pred)).T
        z_next = z_pred + K @ innovation
        P_next = (ca.DM.eye(nz) - K @ H) @ P_pred
        names = ["z", "P", "u", "y", *(self.numbers() if numbers else [])]
        return ca.Function(
            "ekf_update", [z, P, u, y, *numbers], [z_next, P_next], names, ["z_next", "P_next"]
        )

    def reset(self, x0: np.ndarray, tau0: float = 0.0) -> None:
        """Start from the state `x0` (e.g. the gauges' estimate at rest) and the moment τ0."""
        self.z = np.concatenate([np.asarray(x0, dtype=float), [tau0]])
        scale = np.concatenate([np.asarray(self.model.state_scale, dtype=float), [1.0]])
        self.P = np.diag((1e-2 * scale) ** 2)

    def update(self, m: Measurement, flows: np.ndarray) -> tuple[np.ndarray, float]:
        """One sample: predict with the `flows` commanded over the sample that ended, correct
        with the encoder and the gauges that read. Returns (state, τ_ext estimate)."""
        y = np.concatenate([[m.theta], np.asarray(m.pressures, dtype=float)])
        z, P = self.function(self.z, self.P, np.asarray(flows, dtype=float), y)
        self.z, self.P = np.array(z).ravel(), np.array(P)
        return self.z[:-1].copy(), float(self.z[-1])
