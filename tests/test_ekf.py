"""The EKF of `control.ekf` (issue 12, item 4): θ̇ and τ_ext from the encoder and the gauges.

The plant is the ideal joint at rest on 60 N m/rad with the valves closed, a 0.5 N m moment
step at 0.1 s and a lightly damped swing after it; the sensors are a 16-bit encoder and 5 kPa
gauges. The filter must know the rate far better than differencing the encoder, follow the
moment step, and know the oil volumes (which do not move) better than the gauges alone.
"""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.control.base import Measurement
from bmvsa_ocp.control.ekf import EkfNoise, ExtendedKalmanFilter
from bmvsa_ocp.control.observer import estimate_state
from bmvsa_ocp.models.joint import equilibrium_state, joint_model
from bmvsa_ocp.ocp.guess import _rk4_step
from bmvsa_ocp.params import JointParameters, Limits

DT = 0.005
RESOLUTION = 2 * np.pi / 65536
GAUGE_SIGMA = 5000.0


def _swing(seconds: float = 0.6):
    """The true states, the moment and the measurements, sample by sample."""
    params = JointParameters()
    model = joint_model("isothermal")
    x = equilibrium_state(params, np.pi / 2, 60.0, mean_force=10.0)
    step = _rk4_step(model.name, model.ode)
    pressures = model.output_function(("P11", "P12", "P21", "P22"))
    rng = np.random.default_rng(3)
    p, u = params.vector(), np.zeros(4)
    truth, moments, meas = [], [], []
    for k in range(round(seconds / DT) + 1):
        t = k * DT
        tau = 0.5 if t >= 0.1 else 0.0
        P = np.array(pressures(x, u, tau, p)).ravel() + rng.normal(0, GAUGE_SIGMA, 4)
        theta = np.round(x[0] / RESOLUTION) * RESOLUTION
        truth.append(x.copy())
        moments.append(tau)
        meas.append(Measurement(t, theta, np.nan, P))
        for _ in range(10):
            x = np.array(step(x, u, tau, p, DT / 10)).ravel()
    return params, model, np.array(truth), np.array(moments), meas


def test_ekf_knows_the_rate_the_moment_and_the_oil():
    params, model, truth, _, meas = _swing()
    flow_max = Limits().resolved(params).flow_max
    ekf = ExtendedKalmanFilter(model, params, DT, flow_max, EkfNoise(RESOLUTION, GAUGE_SIGMA))
    ekf.reset(truth[0])
    states, taus = [], []
    for m in meas[1:]:
        x, tau = ekf.update(m, np.zeros(4))
        states.append(x)
        taus.append(tau)
    states, taus = np.array(states), np.array(taus)
    true = truth[1:]
    rate_error = np.sqrt(np.mean((states[:, 1] - true[:, 1]) ** 2))
    theta = np.array([m.theta for m in meas])
    differenced = np.diff(theta) / DT
    difference_error = np.sqrt(np.mean((differenced - true[:, 1]) ** 2))
    assert rate_error < difference_error / 3, (rate_error, difference_error)
    t = np.array([m.t for m in meas[1:]])
    settled = t >= 0.2  # 0.1 s after the step; the gauges' noise alone is ±0.13 N m of moment
    assert abs(taus[settled].mean() - 0.5) < 0.02
    assert np.sqrt(np.mean((taus[settled] - 0.5) ** 2)) < 0.08
    assert np.sqrt(np.mean(taus[t < 0.1] ** 2)) < 0.1  # no moment yet: the noise alone
    rise = t[np.argmax((t > 0.1) & (taus > 0.45))] - 0.1
    assert rise < 0.05  # 90 % of the step within 10 samples (measured 25 ms)
    gauges = np.array(
        [estimate_state(params, Measurement(m.t, m.theta, 0.0, m.pressures))[2:6] for m in meas[1:]]
    )
    ekf_oil = np.sqrt(np.mean((states[:, 2:6] - true[:, 2:6]) ** 2))
    gauge_oil = np.sqrt(np.mean((gauges - true[:, 2:6]) ** 2))
    assert ekf_oil < gauge_oil / 2, (ekf_oil, gauge_oil)  # the oil does not move: filtered


def test_a_dropped_gauge_is_left_out_of_the_correction():
    params, model, truth, _, meas = _swing(0.3)
    ekf = ExtendedKalmanFilter(model, params, DT, 3.3e-5)
    ekf.reset(truth[0])
    for m in meas[1:]:
        pressures = m.pressures.copy()
        pressures[1] = np.nan
        x, _ = ekf.update(Measurement(m.t, m.theta, m.omega, pressures), np.zeros(4))
        assert np.all(np.isfinite(x))
    assert abs(x[3] - truth[-1][3]) < 1e-3 * params.hpa_volume


#: the filter's estimates [θ, θ̇, va11, va12, va21, va22, τ_ext] after samples 10, 25 and 60
#: of `test_the_filter_is_the_one_before_its_casadi_function`, and diag P after the last, as
#: the filter computed them before its sample became one CasADi Function (commit d814eb0:
#: the prediction by CasADi, the correction in NumPy on the rows that read)
BEFORE_FUNCTION = np.array(
    [
        [1.5707964138272077, 2.2145096706310451e-02, 6.9109635708944123e-05,
         6.9821048906928659e-05, 6.9128443964717250e-05, 6.9652260363517682e-05,
         -1.2707373658476939e-01],
        [1.5870949855564616, 2.3208294536371316e-01, 6.9204391010795489e-05,
         6.9764326912819194e-05, 6.9142827984718721e-05, 6.9733463214945803e-05,
         4.6699164827979395e-01],
        [1.5836432877325641, -7.1866977526932829e-01, 6.9155109125940459e-05,
         6.9726321583590624e-05, 6.9191594387575111e-05, 6.9653232490178522e-05,
         4.6618230834409169e-01],
    ]
)  # fmt: skip
BEFORE_FUNCTION_P = np.array(
    [7.6594935004231042e-10, 1.3912235527878213e01, 4.1182086413822482e-15,
     4.1015797782415256e-15, 4.1790779105704194e-15, 6.2663854013544620e-15,
     6.4290565273965834],
)  # fmt: skip


def test_the_filter_is_the_one_before_its_casadi_function():
    """The Python filter, now one call of `ExtendedKalmanFilter.function` (the graph the
    generated C step also has), gives the estimates and covariance of the filter it replaced
    to 1e-9 (measured: 4e-12), with flows commanded and a gauge dropped every seventh sample."""
    params, model, truth, _, meas = _swing(0.3)
    flow_max = Limits().resolved(params).flow_max
    ekf = ExtendedKalmanFilter(model, params, DT, flow_max, EkfNoise(RESOLUTION, GAUGE_SIGMA))
    ekf.reset(truth[0])
    rng = np.random.default_rng(1)
    out = []
    for k, m in enumerate(meas[1:]):
        pressures = m.pressures.copy()
        if k % 7 == 3:
            pressures[k % 4] = np.nan
        flows = rng.uniform(-1, 1, 4) * 1e-6
        x, tau = ekf.update(Measurement(m.t, m.theta, m.omega, pressures), flows)
        out.append(np.append(x, tau))
    np.testing.assert_allclose(np.array(out)[[9, 24, 59]], BEFORE_FUNCTION, rtol=1e-9, atol=0)
    np.testing.assert_allclose(np.diag(ekf.P), BEFORE_FUNCTION_P, rtol=1e-9, atol=0)
