"""An independent NumPy implementation of the joint model, written from docs/physics.md#the-joint
alone.

The tests compare the library's CasADi model against it; nothing here imports bmvsa_ocp's
model code.
"""

from __future__ import annotations

import numpy as np

TABLE_I = {
    "r": 0.0477,
    "m": 1.0,
    "k_v": 0.5,
    "S": 3.776e-4,
    "C": 300.0,
    "v0": 1.5e-4,
    "T_pre": 1.0,
    "x0": 0.075,
    "theta0": np.pi / 2,
}


def pressure(v, C, v0, n):
    return C / v0 * (v0 / v) ** n


def joint_rhs(x, q, tau_ext, p=TABLE_I, n=1.0):
    """ẋ for x = [θ, θ̇, va11, va12, va21, va22] (rigid cables, J_link = 0, no gravity)."""
    r, m, k_v, S, C, v0, x0, th0 = (p[k] for k in ("r", "m", "k_v", "S", "C", "v0", "x0", "theta0"))
    theta, omega, va = x[0], x[1], x[2:]
    xs = (x0 + r * (theta - th0), x0 - r * (theta - th0))
    forces = []
    for j in range(2):
        v1 = v0 - va[2 * j] - S * (xs[j] - x0)
        v2 = v0 - va[2 * j + 1] + S * (xs[j] - x0)
        forces.append(S * (pressure(v2, C, v0, n) - pressure(v1, C, v0, n)))
    J = 2 * m * r**2
    omega_dot = (r * (forces[0] - forces[1]) - 2 * k_v * r**2 * omega + tau_ext) / J
    return np.concatenate([[omega, omega_dot], q])


def gas_volumes(x, p=TABLE_I):
    r, S, v0, x0, th0 = (p[k] for k in ("r", "S", "v0", "x0", "theta0"))
    theta, va = x[0], x[2:]
    xs = (x0 + r * (theta - th0), x0 - r * (theta - th0))
    return np.array(
        [
            v0 - va[0] - S * (xs[0] - x0),
            v0 - va[1] + S * (xs[0] - x0),
            v0 - va[2] - S * (xs[1] - x0),
            v0 - va[3] + S * (xs[1] - x0),
        ]
    )
