"""The real-time iteration on the stage-wise QP (`solver: rti_riccati`, ocp/riccati_rti.py)."""

from __future__ import annotations

from unittest import mock

import casadi as ca
import numpy as np
import pytest

from bmvsa_ocp.ocp import jit, riccati_rti
from bmvsa_ocp.ocp.condensed import CondensedRti
from test_nmpc import PAPER, assert_keeps_limits_and_tracks_like, closed_loop, nmpc

NEEDS_CC = pytest.mark.skipif(not jit.compiler_available(), reason="needs gcc")


def _reference(dc):
    return riccati_rti.reference_qp(dc.N, dc.nx, dc.nu, dc.n_soft)


@pytest.fixture(scope="module")
def reference_controller():
    """An `rti_riccati` NMPC whose stage QP is solved by CasADi's qrqp on its sparse form,
    after 0.1 s of the paper scenario in closed loop (its plan and bounds)."""
    with mock.patch.object(riccati_rti, "riccati_qp", _reference):
        c = nmpc(PAPER, solver="rti_riccati", jit=False, compiled_step=False)
    run = closed_loop(c, PAPER, 0.1)
    assert run.failures == 0
    return c


@pytest.mark.skipif(not ca.has_conic("qpoases"), reason="qpOASES is not available")
def test_stage_qp_step_is_the_condensed_step(reference_controller):
    """The stage-wise QP (interval-wise elimination, soft rows as stage rows, one slack per
    row and point) is the condensed iteration's QP with per-point slacks (ocp/condensed.py,
    all flows at once): one step from the shifted plan gives the same new primal, block by
    block, to the QP solvers' accuracy (a wrong sign of a stage block, a row of the wrong
    node or a dropped gradient term moves the flows by ~1e-2 and more)."""
    c = reference_controller
    start = c.dc.shift(c._start)
    b, p = c._bounds, c.dc.parameters(c._data)
    args = (start.x0, p, b.lbx, b.ubx, b.lbg, b.ubg)
    w_stage, stats, _ = c._rti.step(*args)  # the cold start (no multipliers)
    cond = CondensedRti(c.dc, "qpoases", "point", jit_compile=False, slack_regularisation=0.0)
    w_cond, cond_stats = cond.step(*args, warm=False)
    assert stats["success"] and cond_stats["success"]
    w0 = np.array(start.x0).ravel()
    d_stage, d_cond = np.array(w_stage).ravel() - w0, np.array(w_cond).ravel() - w0
    for key, (a, z) in c.dc._offsets.items():
        if z > a:
            scale = max(np.abs(d_cond[a:z]).max(), 1e-3)
            assert np.abs(d_stage[a:z] - d_cond[a:z]).max() <= 1e-7 * scale, key
    assert np.abs(d_cond).max() > 1e-3  # the step moved the plan


@NEEDS_CC
def test_warm_started_qps_take_fewer_iterations_in_closed_loop():
    """The closed loop with the QP warm-started from the shifted plan's multipliers (the
    default) and without (`warm_duals: false`, every QP from the cold start): the warm
    loop's QPs take fewer interior-point iterations on average and track as well."""
    runs, iterations = {}, {}
    for warm in (True, False):
        c = nmpc(PAPER, solver="rti_riccati", compiled_step=False, warm_duals=warm)
        counts, step = [], c._rti.step

        def counted(*args, step=step, counts=counts):
            out = step(*args)
            counts.append(out[1]["iter_count"])
            return out

        c._rti.step = counted
        run = closed_loop(c, PAPER, 0.3)
        assert run.failures == 0
        runs[warm], iterations[warm] = run, float(np.mean(counts))
    assert iterations[True] < 0.8 * iterations[False], iterations
    errors = {w: np.abs(r.table["theta"] - r.table["theta_ref"]).max() for w, r in runs.items()}
    assert errors[True] <= 1.05 * errors[False] + 1e-6, errors


def test_qp_multipliers_are_the_nlp_multipliers(reference_controller):
    """The QP's multipliers (per stage: flow lower, flow upper, soft lower, soft upper, slack
    sign) and the NLP's signed ones map onto each other: lam -> (lam_x, lam_g) -> lam is the
    identity for multipliers of which at most one side of a pair is positive, and the entries
    of other blocks pass unchanged."""
    from bmvsa_ocp.codegen import ocpqp

    rti = reference_controller._rti
    N, _, nu, ns = rti.dims
    rng = np.random.default_rng(4)
    stage = rng.random((ocpqp.multiplier_rows(nu, ns), N))
    for lo, hi, n in ((0, nu, nu), (2 * nu, 2 * nu + ns, ns)):  # one side of each pair
        side = rng.random((n, N)) < 0.5
        stage[lo : lo + n][side] = 0.0
        stage[hi : hi + n][~side] = 0.0
    lam = stage.ravel(order="F")
    lx0 = rng.standard_normal(rti.dc.n_var)
    lg0 = rng.standard_normal(rti.dc._n_g)
    lam_sym = ca.MX.sym("lam", lam.size)
    lx_sym, lg_sym = ca.MX.sym("lx", lx0.size), ca.MX.sym("lg", lg0.size)
    lx, lg = rti.nlp_multipliers(lam_sym, lx_sym, lg_sym)
    back = ca.Function("back", [lam_sym, lx_sym, lg_sym], [rti.qp_multipliers(lx, lg), lx, lg])
    lam_back, lx1, lg1 = (np.array(v).ravel() for v in back(lam, lx0, lg0))
    np.testing.assert_array_equal(lam_back, lam)
    o = rti.dc._offsets
    for key in ("X", "XC"):
        np.testing.assert_array_equal(lx1[slice(*o[key])], lx0[slice(*o[key])])
    for block in ("initial", "defect", "continuity"):
        sl = rti.dc.block_slice(block)
        np.testing.assert_array_equal(lg1[sl], lg0[sl])


def test_riccati_iteration_refuses_a_transcription_it_does_not_take():
    """Limits at every collocation point (rows the stage QP has no place for) are refused with
    the reason, as are more SQP iterations than one and a QP solver of sqp_rti's."""
    with pytest.raises(ValueError, match="boundaries only"):
        nmpc(PAPER, solver="rti_riccati", path_points="all", jit=False)
    with pytest.raises(ValueError, match="sqp_iterations"):
        nmpc(PAPER, solver="rti_riccati", sqp_iterations=2, jit=False)
    with pytest.raises(ValueError, match="qpsol 'hpipm' is sqp_rti's"):
        nmpc(PAPER, qpsol="hpipm", jit=False)


@NEEDS_CC
def test_riccati_iteration_tracks_like_the_default_in_closed_loop():
    """`solver: rti_riccati` with its compiled step, 1 s of the paper scenario: no fallback,
    every limit kept, θ and K_joint tracked like the default (sqpmethod + qrqp, exact
    Hessian) within 10 % RMS (the issue's bar; measured: within 0.2 %), and its steady samples
    ran compiled."""
    runs = {}
    for name, settings in (("default", {}), ("riccati", {"solver": "rti_riccati"})):
        c = nmpc(PAPER, **settings)
        runs[name] = closed_loop(c, PAPER, 1.0)
        if name == "riccati":
            assert c.compiled_steps == len(runs[name].table["t"]) - 1  # all but t = 0
    assert_keeps_limits_and_tracks_like(runs["riccati"], runs["default"], rel=0.10)


def test_without_a_compiler_the_stage_qp_is_solved_by_qrqp(monkeypatch, caplog):
    """No gcc: the stage QP falls back to CasADi's qrqp on its sparse form, with a warning."""
    monkeypatch.setattr(jit, "compiler_available", lambda: False)
    with caplog.at_level("WARNING"):
        c = nmpc(PAPER, solver="rti_riccati", jit=False)
    assert c._rti.qp.name() == "reference_ocpqp"
    assert "no C compiler" in caplog.text


@pytest.mark.parametrize("mode", ["status", "raise"])
def test_a_failed_stage_qp_falls_back_to_the_plan(monkeypatch, mode):
    """The stage QP fails (its status, or the solver raises) at every 10th Python step: the
    controller applies the shifted plan, logs the fallback and plans again at the next
    sample; the loop goes on with the joint tracked."""
    ctrl = nmpc(PAPER, compiled_step=False)
    real = ctrl._rti.step
    calls = {"n": 0}

    def flaky(*args):
        calls["n"] += 1
        if calls["n"] % 10 == 0:
            if mode == "raise":
                raise RuntimeError("forced QP error")
            w, stats, duals = real(*args)
            return w * np.nan, {**stats, "success": False, "status": 1}, duals
        return real(*args)

    monkeypatch.setattr(ctrl._rti, "step", flaky)
    res = closed_loop(ctrl, PAPER, 0.3)
    t = res.table
    failed = np.flatnonzero(t["nmpc_fallback"] > 0)
    assert res.failures == len(failed) == 6 and np.all(np.diff(failed) == 10)
    assert not np.any(t["nmpc_safe_hold"] > 0)
    assert np.sqrt(np.mean((t["theta"] - t["theta_ref"]) ** 2)) < 0.01


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_the_linearisation_is_one_interval_mapped(degree):
    """The stage QP's blocks come from one interval's linearisation mapped over the horizon
    (`IntervalLinearisation`), not the whole NLP's: it is found for every Radau degree, and
    agrees with the whole NLP's at a random point (what `build` checks; a block read from the
    wrong rows or columns breaks it)."""
    c = nmpc(PAPER, solver="rti_riccati", degree=degree, jit=False, compiled_step=False)
    lin = c._rti._interval_lin
    assert lin is not None and lin._agrees()
    assert lin.function.n_instructions() * c.dc.N < 1.5 * c._rti._blocks._lin.n_instructions()
    lin._params = lin._params[::-1]  # the parameters of another order: no longer the same
    assert not lin._agrees()
