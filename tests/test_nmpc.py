"""The NMPC: limits where the paper's controller leaves them, tracking under the disturbance,
the fast path against IPOPT on one OCP, and the fallback on a forced solver failure."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from bmvsa_ocp.control.base import Measurement
from bmvsa_ocp.control.nmpc import NmpcController, NmpcSettings
from bmvsa_ocp.control.paper import JointReference, PaperController
from bmvsa_ocp.models import JointModel, equilibrium_state
from bmvsa_ocp.ocp.collocation import DirectCollocation
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.signals import make_signal
from bmvsa_ocp.sim.closed_loop import PlantSettings, simulate
from bmvsa_ocp.sim.monitor import limit_report

P = JointParameters()
HALF_PI = np.pi / 2
PAPER = (
    {"type": "sine", "offset": HALF_PI, "amplitude": np.pi / 4, "frequency": 0.1},
    {"type": "sine", "offset": 50.0, "amplitude": 25.0, "frequency": 0.1},
    {"type": "square", "baseline": 0.0, "amplitude": 0.5, "frequency": 0.1, "phase": 0.5},
)
STRESS = (
    {"type": "sine", "offset": HALF_PI, "amplitude": 0.5, "frequency": 0.25},
    {"type": "sine", "offset": 255.0, "amplitude": 25.0, "frequency": 0.25},
    {"type": "square", "baseline": 0.0, "amplitude": 0.5, "frequency": 0.25, "phase": 0.5},
)


def signals(scenario):
    th, k, tau = (make_signal(s) for s in scenario)
    return JointReference(th, k), tau, lambda t: np.vstack([th(t), k(t)])


def closed_loop(controller, scenario, duration):
    ref, tau, reference = signals(scenario)
    x0 = equilibrium_state(P, float(ref.theta(0.0)), float(ref.stiffness(0.0)))
    return simulate(controller, PlantSettings(), x0, duration, tau, reference, Limits())


def nmpc(scenario, **settings) -> NmpcController:
    """An NMPC for `scenario`, told the scenario's load (its 0.5 N m moment) unless given."""
    ref, tau, _ = signals(scenario)
    settings = {"moment_bound": 0.5, **settings}
    return NmpcController(ref, P, Limits(), NmpcSettings(**settings), tau_ext=tau)


def paper(scenario, preload_force: float = 0.0) -> PaperController:
    ref, _, _ = signals(scenario)
    return PaperController(ref, P, variant="paper", preload_force=preload_force)


@pytest.mark.parametrize("objective", ["equilibrium", "position"])
def test_nmpc_respects_limits_where_the_paper_controller_leaves_them(objective):
    """Near full stiffness with a large, fast motion and a 0.5 N m step at 2 s: the paper's
    controller drives the gas below v_min (and slackens a cable); the default, real-time NMPC
    (one SQP iteration per sample) keeps every state limit within its soft-constraint tolerance
    (1e-4 v0 for gas, 0.05 N for tension); with either objective (the compliant default,
    `equilibrium`, and the servo, `position`)."""
    duration = 2.5
    ours = closed_loop(nmpc(STRESS, objective=objective), STRESS, duration)
    theirs = closed_loop(paper(STRESS), STRESS, duration)
    mon_ours = limit_report(ours.table, Limits(), P)
    mon_theirs = limit_report(theirs.table, Limits(), P)
    assert mon_theirs["gas_volume_min"]["time_outside"] > 0.1
    assert mon_theirs["tension_min"]["worst_excursion"] > 1.0
    assert mon_ours["gas_volume_min"]["worst_excursion"] < 1e-4 * P.hpa_volume
    assert mon_ours["gas_volume_max"]["worst_excursion"] < 1e-4 * P.hpa_volume
    assert mon_ours["tension_min"]["worst_excursion"] < 0.05
    assert ours.failures == 0


def test_nmpc_tracks_the_angle_better_under_the_disturbance():
    """The paper scenario through the first disturbance step (5 s): the real-time NMPC as a
    position servo (SQP-RTI, estimated moment, objective position) tracks θ an order of
    magnitude better in RMS — by not yielding to the moment at all."""
    duration = 6.0
    ours = closed_loop(nmpc(PAPER, objective="position"), PAPER, duration).table
    # the paper's controller with the co-contraction that keeps its cables taut (without it a
    # cable would push at the step and the rigid-cable plant stops the run there)
    theirs = closed_loop(paper(PAPER, preload_force=5.0), PAPER, duration).table
    rms = [
        np.sqrt(np.mean((t["theta"] - t["theta_ref"])[t["tau_ext"] > 0] ** 2))
        for t in (ours, theirs)
    ]
    assert rms[0] < 0.1 * rms[1]
    assert min(ours["T1"].min(), ours["T2"].min()) > -0.05  # the tension reserve holds


def test_fast_path_agrees_with_ipopt_on_one_ocp():
    """sqpmethod + qrqp (the fast path's solver) iterated to convergence and IPOPT solve the
    NMPC OCP alike, from a co-contracted state off the reference (30 N pre-load: the
    tension reserve the NMPC keeps is met at t = 0). On the position objective; on the default
    equilibrium objective the two stop at nearby KKT points (measured: objectives 0.025071 and
    0.025151, first inputs 1.3e-7 v0 apart, θ within 1e-6 rad; IPOPT at tol 1e-10 confirms its
    0.025071), so the objective comparison is made where the optimum is unique."""
    ctrl_ipopt = nmpc(PAPER, solver="ipopt", objective="position")
    ctrl_sqp = nmpc(PAPER, objective="position")
    sqp = DirectCollocation(
        ctrl_sqp.dc.structure,
        ctrl_sqp.dc.N,
        ctrl_sqp.dc.scheme,
        "sqpmethod",
        {
            "qpsol": "qrqp",
            "max_iter": 100,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "convexify_strategy": "eigen-clip",
            "tol_pr": 1e-9,
            "tol_du": 1e-9,
        },
        path_points=ctrl_sqp.dc.path_points,
    )
    x0 = equilibrium_state(P, HALF_PI + 0.05, 60.0, 30.0)
    model = JointModel()
    pressures = np.array(
        model.output_function(("P11", "P12", "P21", "P22"))(x0, np.zeros(4), [0.0], P.vector())
    ).ravel()
    meas = Measurement(0.0, x0[0], 0.0, pressures)
    ctrl_ipopt._prepare(meas)
    data = ctrl_ipopt._data
    guess = ctrl_ipopt._cold_guess(data.x_init)
    a = ctrl_ipopt.dc.solve(data, guess, bounds=ctrl_ipopt._bounds)
    b = sqp.solve(data, guess, bounds=ctrl_ipopt._bounds)
    # sqpmethod stops when its steps vanish (below min_step_size) before the KKT tolerance:
    # converged in the variables, which is what is compared
    converged = ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small")
    assert a.success and b.status in converged, (a.status, b.status)
    assert b.objective == pytest.approx(a.objective, rel=1e-3)
    np.testing.assert_allclose(b.inputs[:, 0], a.inputs[:, 0], atol=1e-3 * P.hpa_volume)
    # both stop at tol 1e-6: the angles agree to 1e-4 rad over the horizon (6e-5 measured at
    # its end, where the optimum is flattest)
    np.testing.assert_allclose(b.states[0], a.states[0], atol=1e-4)


def test_solver_failure_falls_back_and_the_loop_goes_on(monkeypatch):
    """Force failures at some steps: the controller applies the shifted previous plan, logs
    the event and counts it; the simulation completes. (The Python step, whose solve is
    forced to fail: the compiled step's failures, tests/test_compiled_step.py.)"""
    ctrl = nmpc(PAPER, solver="sqp_rti", compiled_step=False)
    real_solve = ctrl.dc.solve
    calls = {"n": 0}

    def flaky(*args, **kwargs):
        sol = real_solve(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] % 10 == 0:
            sol.success, sol.status = False, "forced_failure"
            sol.primal = sol.primal * np.nan  # a cached array: replaced, not the raw output
        return sol

    monkeypatch.setattr(ctrl.dc, "solve", flaky)
    res = closed_loop(ctrl, PAPER, 0.5)
    t = res.table
    assert res.failures == ctrl.failures == np.sum(t["nmpc_fallback"]) > 5
    assert np.all(np.isfinite(t["theta"]))
    assert np.all(t["controller_failed"][t["nmpc_fallback"] > 0] == 1)
    rms = np.sqrt(np.mean((t["theta"] - t["theta_ref"]) ** 2))
    assert rms < 0.01  # falling back now and then does not lose the joint


def test_stagewise_fatrop_layout_solves_the_same_ocp():
    """The stage-wise variable/constraint order (for fatrop's structure detection) is only a
    permutation: fatrop and IPOPT reach the same optimum of one NMPC OCP."""
    # the position objective: its optimum is well determined to the horizon's end (under the
    # equilibrium objective the last intervals' oil split is flat, and the two interior-point
    # solvers stop 2e-5 rad apart there)
    ctrl_ipopt = nmpc(PAPER, solver="ipopt", degree=2, objective="position")
    ctrl_fatrop = nmpc(PAPER, solver="fatrop", degree=2, objective="position")
    x0 = equilibrium_state(P, HALF_PI + 0.05, 60.0)
    pressures = np.array(
        JointModel().output_function(("P11", "P12", "P21", "P22"))(
            x0, np.zeros(4), [0.0], P.vector()
        )
    ).ravel()
    meas = Measurement(0.0, x0[0], 0.0, pressures)
    sols = []
    for ctrl in (ctrl_ipopt, ctrl_fatrop):
        ctrl._prepare(meas)
        sols.append(
            ctrl.dc.solve(ctrl._data, ctrl._cold_guess(ctrl._data.x_init), bounds=ctrl._bounds)
        )
    a, b = sols
    assert a.success and b.success, (a.status, b.status)
    assert b.objective == pytest.approx(a.objective, rel=1e-3)
    # both stop at tol 1e-6: the angles agree to 1e-4 rad over the horizon (6e-5 measured at
    # its end, where the optimum is flattest)
    np.testing.assert_allclose(b.states[0], a.states[0], atol=1e-4)


def _sqp(ctrl, qpsol: str, stagewise: bool, max_iter: int) -> DirectCollocation:
    """sqpmethod on `ctrl`'s transcription, in the block or the stage-wise layout."""
    qp = {"error_on_fail": False}
    if qpsol == "qrqp":
        qp.update(print_iter=False, print_header=False)
    opts = {
        "qpsol": qpsol,
        "qpsol_options": qp,
        "max_iter": max_iter,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "error_on_fail": False,
        "convexify_strategy": "eigen-clip",
        "tol_pr": 1e-9,
        "tol_du": 1e-9,
    }
    dc = ctrl.dc
    return DirectCollocation(
        dc.structure, dc.N, dc.scheme, "sqpmethod", opts, dc.path_points, stagewise=stagewise
    )


def _off_reference_data(ctrl):
    x0 = equilibrium_state(P, HALF_PI + 0.05, 60.0, 30.0)
    pressures = np.array(
        JointModel().output_function(("P11", "P12", "P21", "P22"))(
            x0, np.zeros(4), [0.0], P.vector()
        )
    ).ravel()
    ctrl._prepare(Measurement(0.0, x0[0], 0.0, pressures))
    return ctrl._data, ctrl._cold_guess(ctrl._data.x_init)


def test_stagewise_layout_with_sqpmethod_takes_the_same_steps():
    """The stage-wise layout is a permutation for sqpmethod too: one real-time iteration with
    qrqp takes the same step in either layout (to 1e-8), and sqpmethod iterated with hpipm
    (Riccati over the layout's `stage_structure`) reaches qrqp's optimum of the block layout."""
    ctrl = nmpc(PAPER, objective="position", jit=False)
    data, guess = _off_reference_data(ctrl)
    block, stages = _sqp(ctrl, "qrqp", False, 1), _sqp(ctrl, "qrqp", True, 1)
    st = stages.stage_structure()
    assert st["N"] == ctrl.dc.N and len(st["ng"]) == len(st["nu"]) == ctrl.dc.N + 1
    assert sum(st["nx"]) + sum(st["nu"]) == stages.n_var
    a, b = block.solve(data, guess), stages.solve(data, guess)
    np.testing.assert_allclose(b.primal, a.primal, atol=1e-8)
    converged = ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small")
    a = _sqp(ctrl, "qrqp", False, 100).solve(data, guess)
    b = _sqp(ctrl, "hpipm", True, 100).solve(data, guess)
    assert a.status in converged and b.status in converged, (a.status, b.status)
    assert b.objective == pytest.approx(a.objective, rel=1e-4)
    np.testing.assert_allclose(b.inputs[:, 0], a.inputs[:, 0], atol=1e-4 * P.hpa_volume)
    np.testing.assert_allclose(b.states[0], a.states[0], atol=1e-5)


def assert_keeps_limits_and_tracks_like(candidate, reference, rel: float) -> None:
    """Both closed loops keep the gas volumes and the cables' floor and never fall back, and
    the candidate tracks θ and K_joint like the reference within `rel` RMS."""
    for res in (candidate, reference):
        mon = limit_report(res.table, Limits(), P)
        assert mon["gas_volume_min"]["worst_excursion"] < 1e-4 * P.hpa_volume
        assert mon["gas_volume_max"]["worst_excursion"] < 1e-4 * P.hpa_volume
        assert mon["tension_min"]["worst_excursion"] < 0.05
        assert res.failures == 0

    def rms(res, key):
        t = res.table
        return np.sqrt(np.mean((t[key] - t[f"{key}_ref"]) ** 2))

    for key in ("theta", "K_joint"):
        assert rms(candidate, key) == pytest.approx(rms(reference, key), rel=rel)


@pytest.mark.skipif(not ca.has_conic("hpipm"), reason="hpipm is not available")
def test_hpipm_real_time_iteration_keeps_the_limits_and_tracks_like_qrqp():
    """`qpsol: hpipm` (the stage-wise layout, Riccati QP) in closed loop on the stress
    scenario through its first moment step (2 s): every limit kept as with qrqp, no fallback,
    and θ, K_joint tracked like qrqp's within 5 % RMS."""
    duration = 2.5
    runs = {
        q: closed_loop(nmpc(STRESS, solver="sqp_rti", qpsol=q, jit=False), STRESS, duration)
        for q in ("qrqp", "hpipm")
    }
    assert_keeps_limits_and_tracks_like(runs["hpipm"], runs["qrqp"], rel=0.05)


def test_momentum_observer_recovers_the_external_moment():
    """Only encoder and gauges: after a 0.5 N m step the estimate settles on it with the
    observer's first-order rate K_o = 50 1/s (within 2 % after 0.1 s = 5 time constants)."""
    from bmvsa_ocp.control.observer import MomentObserver, estimate_state

    model = JointModel()
    dt = 1e-3
    x = equilibrium_state(P, HALF_PI, 80.0)
    observer = MomentObserver(P, dt, gain=50.0)
    pressures = model.output_function(("P11", "P12", "P21", "P22"))
    estimates = []
    for k in range(200):
        tau = 0.5 if k * dt >= 0.02 else 0.0
        meas = Measurement(
            k * dt, x[0], x[1], np.array(pressures(x, np.zeros(4), [tau], P.vector())).ravel()
        )
        np.testing.assert_allclose(estimate_state(P, meas)[2:], x[2:], rtol=1e-9, atol=1e-15)
        estimates.append(observer.update(meas))
        for _ in range(10):  # RK4 is not needed here: 0.1 ms explicit Euler substeps
            x = x + 1e-4 * np.array(model.ode(x, np.zeros(4), [tau], P.vector())).ravel()
    assert estimates[19] == pytest.approx(0.0, abs=1e-6)
    assert estimates[20 + 100] == pytest.approx(0.5, rel=0.02)
    assert estimates[20 + 14] == pytest.approx(0.5 * (1 - np.exp(-50 * 0.014)), rel=0.1)


def test_oil_volume_observer_filters_gauge_noise_without_lagging_the_flows(rng):
    """Commanded flows move the estimate at once (no lag: the prediction is exact when the
    gauges agree with it); white gauge noise is filtered as by a first-order filter: the
    variance ratio is a / (2 − a), a = L dt."""
    from bmvsa_ocp.control.observer import OilVolumeObserver

    dt, gain = 5e-3, 20.0
    obs = OilVolumeObserver(dt, gain)
    truth = np.full(4, 5e-5)
    flows = np.array([1e-5, -1e-5, 2e-5, 0.0])
    obs.update(truth, np.zeros(4))
    for _ in range(50):  # exact gauges, oil moved by the commanded flows: no lag at all
        truth = truth + dt * flows
        est = obs.update(truth, flows)
    np.testing.assert_allclose(est, truth, rtol=0, atol=1e-15)
    sigma, n = 1e-7, 20000
    noisy = truth + sigma * rng.standard_normal((n, 4))
    out = np.array([obs.update(m, np.zeros(4)) for m in noisy])[1000:]
    a = gain * dt
    assert np.var(out - truth) / sigma**2 == pytest.approx(a / (2 - a), rel=0.1)
    with pytest.raises(ValueError):
        OilVolumeObserver(dt, 1e3)


def test_reference_governor_and_tightening_shape_what_the_nmpc_is_given():
    """Over the horizon the NMPC is given the reference governed into the design's feasible
    set (`control.governor`: above the reachable 276.8 N m/rad the stress reference is cut)
    and rate-limited from the governor's last value; the gas rows are tightened by the fixed
    `gas_volume_margin` (the measured back-off is zero before any step) and the cables'
    floor is raised by the reserve a moment step to ±0.5 N m from τ̂ = 0 needs, doubled for
    the swing: 2 · 0.5 / (2 r)."""
    from bmvsa_ocp.control.governor import REFERENCE_FLOW_SHARE

    ctrl = nmpc(STRESS, solver="ipopt", jit=False, gas_volume_margin=0.02)
    feasible = ctrl.feasible
    nodes = ctrl.sample_time * np.arange(ctrl.dc.N + 1)
    ctrl._governor_state = None
    governed = ctrl._reference(1.0)(nodes)
    _, _, reference = signals(STRESS)
    wanted = reference(1.0 + nodes)
    lo, hi = feasible.bounds_at(governed[0])
    assert np.all(governed[1] <= hi * (1 + 1e-12)) and np.all(governed[1] >= lo * (1 - 1e-12))
    assert wanted[1].max() > hi.max()  # the stress reference asks for more than the design holds
    np.testing.assert_allclose(governed[0], wanted[0])  # θ inside the set and slow: untouched
    rate = ctrl.rates.stiffness_rate_max(governed[1][:-1], np.diff(governed[0]) / ctrl.sample_time)
    assert np.all(np.abs(np.diff(governed[1])) <= rate * ctrl.sample_time * (1 + 1e-9))
    assert 0 < REFERENCE_FLOW_SHARE < 1
    x0 = equilibrium_state(P, HALF_PI, 200.0)
    pressures = np.array(
        JointModel().output_function(("P11", "P12", "P21", "P22"))(
            x0, np.zeros(4), [0.0], P.vector()
        )
    ).ravel()
    ctrl._prepare(Measurement(0.0, x0[0], 0.0, pressures))
    names = ctrl.dc.structure.path_names
    lim = Limits().resolved(P)
    for i, row in enumerate(names):
        if row.startswith("v"):  # rows are gas volumes / v0
            assert ctrl._data.path_lb[i] == pytest.approx(lim.gas_volume_min / P.hpa_volume + 0.02)
            assert ctrl._data.path_ub[i] == pytest.approx(lim.gas_volume_max / P.hpa_volume - 0.02)
        if row.startswith("T"):
            reserve = 2 * 0.5 / (2 * P.pulley_radius)
            assert ctrl._data.path_lb[i] == pytest.approx(lim.tension_min + reserve, rel=1e-3)
    ungoverned = nmpc(STRESS, solver="ipopt", jit=False, governor=False)
    np.testing.assert_allclose(ungoverned._reference(1.0)(nodes), wanted)


def _failing_from(ctrl, first_failure: int, mode: str = "status"):
    """ctrl.dc.solve that works for `first_failure` calls, then fails (by status or raising)."""
    real_solve = ctrl.dc.solve
    calls = {"n": 0}

    def solve(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] <= first_failure:
            return real_solve(*args, **kwargs)
        if mode == "raise":
            raise RuntimeError("forced solver error")
        sol = real_solve(*args, **kwargs)
        sol.success, sol.status = False, "forced_failure"
        return sol

    return solve


@pytest.mark.parametrize("mode", ["status", "raise"])
def test_consecutive_failures_end_in_a_declared_safe_hold(monkeypatch, mode):
    """Every step fails after the 20th: the shifted plan is applied for `fallback_steps`
    samples, then the valves close (the oil held) and the log says so; a solver that raises
    is a failed step like any other (the Python step, whose solve is forced to fail)."""
    ctrl = nmpc(PAPER, solver="sqp_rti", fallback_steps=5, compiled_step=False)
    monkeypatch.setattr(ctrl.dc, "solve", _failing_from(ctrl, 20, mode))
    t = closed_loop(ctrl, PAPER, 0.3).table
    failed = np.flatnonzero(t["nmpc_fallback"] > 0)
    assert failed[0] == 20 and np.all(np.diff(failed) == 1)  # from the 21st step on
    hold = t["nmpc_safe_hold"] > 0
    assert not hold[: failed[0] + 5].any()  # the first five failures use the plan
    assert hold[failed[0] + 5 :].all()
    q = np.vstack([t[c] for c in ("q11", "q12", "q21", "q22")])
    assert np.all(q[:, hold] == 0.0)  # valves closed: the oil held
    assert np.all(np.diff(t["va11"][hold]) == 0.0)
    assert np.all(np.isfinite(t["theta"]))


def test_a_failed_first_solve_holds_the_oil_until_a_plan_exists(monkeypatch):
    """The first (converged) solve fails in `reset` and at the next samples: no plan exists,
    so the valves stay closed and the hold is logged; once the solver works again the NMPC
    plans and leaves the hold."""
    ctrl = nmpc(PAPER)
    real_solve = ctrl._init.solve
    calls = {"n": 0}

    def init_solve(*args, **kwargs):
        calls["n"] += 1
        sol = real_solve(*args, **kwargs)
        if calls["n"] <= 3:  # reset and the next two samples
            sol.success, sol.status = False, "forced_failure"
        return sol

    monkeypatch.setattr(ctrl._init, "solve", init_solve)
    t = closed_loop(ctrl, PAPER, 0.1).table
    assert np.all(t["nmpc_safe_hold"][:2] == 1.0)
    assert np.all(t["q11"][:2] == 0.0)
    assert t["nmpc_safe_hold"][2] == 0.0 and t["nmpc_fallback"][2] == 0.0
    assert np.all(t["nmpc_safe_hold"][2:] == 0.0)


@pytest.mark.parametrize("tau_hat", [-0.5, 0.0, 0.3])
def test_co_contraction_target_leaves_one_swing_above_both_floors(tau_hat):
    """At the target mean force, the joint at rest under τ̂ (built by the model's own
    equilibrium solver, independent of the target's closed form) has both cables at or above
    their floors, and the slacker one exactly one swing of the load, 2 τ_b/(2 r), above."""
    from bmvsa_ocp.control.governor import STEP_PEAK

    ctrl = nmpc(PAPER, solver="ipopt", jit=False)
    floors = np.array([3.0, 7.0])
    target = ctrl._co_contraction_target(floors, tau_hat)
    x = equilibrium_state(P, HALF_PI, 60.0, mean_force=target, tau_ext=tau_hat)
    tensions = np.array(
        JointModel().output_function(("T1", "T2"))(x, np.zeros(4), [tau_hat], P.vector())
    ).ravel()
    headroom = STEP_PEAK * 0.5 / (2 * P.pulley_radius)
    assert np.min(tensions - floors) == pytest.approx(headroom, abs=1e-6)


@pytest.mark.skipif(not ca.has_conic("qpoases"), reason="qpOASES is not available")
@pytest.mark.parametrize(
    ("slacks", "qpsol"), [("row", "qpoases"), ("point", "qpoases"), ("row", "daqp+qpoases")]
)
def test_condensed_real_time_iteration_tracks_like_the_default(slacks, qpsol):
    """`solver: rti_condensed` (ocp/condensed.py: one Gauss-Newton SQP step of the same NLP,
    condensed onto the flows, a dense QP) in closed loop on the paper scenario (1 s): no
    fallback, every limit kept, and θ, K_joint tracked like the default (sqpmethod + qrqp,
    exact Hessian) within 10 % RMS — the issue's bar. A wrong condensed Hessian, gradient or
    expansion moves the plan off the NLP's and fails it (measured: every variant within 1 %;
    the Gauss-Newton terms of the gradient dropped: θ RMS 6×, the Hessian's state terms ×0.1:
    45×)."""
    duration = 1.0
    runs = {
        "default": closed_loop(nmpc(PAPER, jit=False), PAPER, duration),
        slacks: closed_loop(
            nmpc(
                PAPER,
                solver="rti_condensed",
                qpsol=qpsol,
                condensed_slacks=slacks,
                jit=False,
            ),
            PAPER,
            duration,
        ),
    }
    assert_keeps_limits_and_tracks_like(runs[slacks], runs["default"], rel=0.10)


def test_condensed_iteration_refuses_a_transcription_it_does_not_condense():
    """The condensed iteration takes the NMPC's layout only (soft rows at the boundaries, no
    hard path rows): limits at every collocation point are refused with the reason."""
    with pytest.raises(ValueError, match="boundaries only"):
        nmpc(PAPER, solver="rti_condensed", qpsol="qpoases", path_points="all", jit=False)


def test_stage_residuals_square_to_the_stage_cost(rng):
    """The condensed iteration's Gauss-Newton Hessian assumes stage_cost = ‖stage_residuals‖²
    (ocp/problems.py): checked at random points, weights and references of the NMPC's
    structure."""
    ctrl = nmpc(PAPER, solver="ipopt", jit=False)
    s = ctrl.dc.structure
    m = ctrl.model
    for _ in range(5):
        x = np.asarray(m.state_scale) * (1 + 0.1 * rng.standard_normal(m.nx))
        u = np.asarray(m.input_scale) * rng.standard_normal(m.nu)
        d, r = rng.standard_normal(m.nd), np.array([1.5, 60.0])
        w = np.abs(rng.standard_normal(len(s.weight_names)))
        p = ctrl._data.params
        cost = float(s.stage_cost(x, u, d, r, p, w))
        res = np.array(s.stage_residuals(x, u, d, r, p, w)).ravel()
        assert cost == pytest.approx(float(res @ res), rel=1e-10)
