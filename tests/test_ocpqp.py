"""The C interior-point solver for OCP-structured QPs (`bmvsa_ocp.codegen.ocpqp`): compiled as
a CasADi external and checked against closed-form solutions and qpOASES on seeded random QPs
of the NMPC's sizes (N = 20, nx = 6, nu = 4, ng = 8) and small ones."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from functools import partial

import casadi as ca
import numpy as np
import pytest

from bmvsa_ocp.codegen import ocpqp

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")

REAL = (20, 6, 4, 8)
SMALL = (4, 3, 2, 2)


@pytest.fixture(scope="module")
def real():
    return ocpqp.build_external(*REAL)


@pytest.fixture(scope="module")
def small():
    return ocpqp.build_external(*SMALL, name="bmvsa_ocpqp_small")


def scale_of(ref: dict) -> float:
    return float(np.abs(np.concatenate([[1.0], ref["u"], ref["x"], ref["s"]])).max())


def assert_matches(data: dict, sol: dict, ref: dict, rtol: float = 1e-6):
    """Same solution (relative to its scale) and objective as the reference."""
    assert sol["stats"][0] == 0, sol["stats"]
    sc = scale_of(ref)
    for key in ("u", "x", "s"):
        np.testing.assert_allclose(sol[key], ref[key], rtol=0, atol=rtol * sc, err_msg=key)
    obj = ocpqp.objective(data, sol["u"], sol["x"], sol["s"])
    assert obj == pytest.approx(ref["objective"], rel=1e-8, abs=1e-8)


def kkt_solve(data: dict) -> dict:
    """The minimiser without inequalities (slacks at 0): one linear KKT solve of the sparse
    form restricted to x, u."""
    sf = ocpqp.sparse_form(data)
    sx, su, _ = sf["slices"]
    n = su.stop
    H, g = sf["H"][:n, :n], sf["g"][:n]
    eq = np.isclose(sf["lba"], sf["uba"])
    A, b = sf["A"][eq][:, :n], sf["lba"][eq]
    K = np.block([[H, A.T], [A, np.zeros((len(b), len(b)))]])
    z = np.linalg.solve(K, np.concatenate([-g, b]))[:n]
    N, _, _, ng = ocpqp.sizes_of(data)
    return {"u": z[su], "x": np.concatenate([data["x0"], z[sx]]), "s": np.zeros(ng * N)}


@pytest.mark.parametrize(("sizes", "seed"), [(REAL, 0), (REAL, 1), (SMALL, 2)])
def test_unconstrained_is_the_linear_kkt_solution(real, small, sizes, seed):
    f = real if sizes == REAL else small
    data = ocpqp.random_qp(*sizes, seed=seed, u_bound=None, g_bound=None)
    sol = ocpqp.call(f, data)
    ref = kkt_solve(data)
    assert sol["stats"][0] == 0
    sc = scale_of(ref)
    for key in ("u", "x", "s"):
        np.testing.assert_allclose(sol[key], ref[key], rtol=0, atol=1e-8 * sc)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_active_bounds_and_soft_rows_match_qpoases(real, seed):
    data = ocpqp.random_qp(*REAL, seed=seed)
    sol = ocpqp.call(real, data)
    ref = ocpqp.reference_solve(data)
    # the case is what it claims: inputs at their bounds, slacks in use
    assert np.sum(np.abs(ref["u"]) > 0.5 - 1e-7) >= 5
    assert np.sum(ref["s"] > 1e-6) >= 10
    assert_matches(data, sol, ref)
    assert 5 <= sol["stats"][1] <= 25


def test_small_constrained_matches_the_reference(small):
    for seed in range(3):
        data = ocpqp.random_qp(*SMALL, seed=seed, u_bound=0.3, g_bound=0.2)
        assert_matches(data, ocpqp.call(small, data), ocpqp.reference_solve(data))


@pytest.mark.parametrize("sizes", [(1, 2, 1, 1), (3, 2, 1, 0)])
def test_edge_sizes(sizes):
    """One stage; no soft rows (zero-length inputs)."""
    f = ocpqp.build_external(*sizes, name="bmvsa_ocpqp_{}_{}_{}_{}".format(*sizes))
    data = ocpqp.random_qp(*sizes, seed=0, u_bound=0.3, g_bound=0.2)
    assert_matches(data, ocpqp.call(f, data), ocpqp.reference_solve(data))


def test_one_sided_and_absent_bounds(small):
    data = ocpqp.random_qp(*SMALL, seed=7, u_bound=0.3, g_bound=0.2)
    data["lg"][::2] = -np.inf  # upper side only
    data["ug"][1::3] = 1e20  # lower side only (|bound| >= 1e19 is absent)
    data["lbu"][::3] = np.nan  # non-finite: absent
    data["ubu"][1::2] = np.inf
    sol = ocpqp.call(small, data)
    clean = {k: np.where(np.isfinite(v), v, np.inf) for k, v in data.items()}
    assert_matches(data, sol, ocpqp.reference_solve(clean))


@pytest.mark.parametrize("seed", [0, 1])
def test_badly_scaled_input_weight(real, seed):
    data = ocpqp.random_qp(*REAL, seed=seed, r_scale=1e-7)
    sol = ocpqp.call(real, data)
    assert_matches(data, sol, ocpqp.reference_solve(data))


@pytest.mark.parametrize("factor", [1e-2, 1e2])
def test_cost_scaling_changes_neither_solution_nor_convergence(real, factor):
    """The cost (Q, S, R, q, r, rho) times a factor: the same minimiser, converged in a
    similar number of iterations (the start and the tolerance follow the cost's scale)."""
    data = ocpqp.random_qp(*REAL, seed=8)
    base = ocpqp.call(real, data)
    keys = ("Q", "S", "R", "q", "r", "rho")
    scaled = ocpqp.call(real, {k: v * factor if k in keys else v for k, v in data.items()})
    assert scaled["stats"][0] == 0
    assert scaled["stats"][1] <= base["stats"][1] + 5
    sc = max(1.0, np.abs(base["u"]).max())
    np.testing.assert_allclose(scaled["u"], base["u"], rtol=0, atol=1e-6 * sc)


def test_real_like_scales(real):
    """Scales of the NMPC's QPs: a cost of ~1e-2, flows' weight R ~ 1e-7 (relative), rho = 50
    (the penalty dominates): converges, to the reference's objective, well inside the cap
    (25 iterations; 50, the cap, with the start t = max(Gz + c, 1), lam = 1)."""
    data = ocpqp.random_qp(*REAL, seed=9, r_scale=1e-5)
    for k in ("Q", "S", "R", "q", "r"):
        data[k] = 1e-2 * data[k]
    data["rho"] = np.full_like(data["rho"], 50.0)
    sol = ocpqp.call(real, data)
    ref = ocpqp.reference_solve(data, solver="qpoases")
    assert sol["stats"][0] == 0
    assert sol["stats"][1] <= 30
    obj = ocpqp.objective(data, sol["u"], sol["x"], sol["s"])
    assert obj <= ref["objective"] + 1e-9 * max(1.0, abs(ref["objective"]))


@pytest.mark.parametrize("seed", [0, 1])
def test_only_the_slacks_make_it_feasible(real, seed):
    data = ocpqp.random_qp(*REAL, seed=seed)
    data["lg"][:] = 1.0  # lg > ug: every soft row needs s >= 1
    data["ug"][:] = -1.0
    sol = ocpqp.call(real, data)
    ref = ocpqp.reference_solve(data)
    assert np.all(sol["s"] >= 1.0 - 1e-8)
    assert_matches(data, sol, ref)


def test_inside_a_code_generated_graph(real, tmp_path):
    """The external in an MX graph, generated by CasADi's CodeGenerator, compiled with the
    solver's sources into one library: the same result as the direct call."""
    sizes = ocpqp.input_sizes(*REAL)
    ins = [ca.MX.sym(k, sizes[k]) for k in ocpqp.INPUTS]
    gain = ca.MX.sym("gain")
    u, *others = real(*ins)
    graph = ca.Function(
        "qp_graph", [*ins, gain], [gain * u, *others], [*ocpqp.INPUTS, "gain"], ocpqp.OUTPUTS
    )
    gen = ca.CodeGenerator("qp_graph.c")
    gen.add(graph)
    gen.generate(str(tmp_path) + "/")
    lib = tmp_path / "libqp_graph.so"
    # at the solver's own flags: the same machine code as the external's, the same numbers
    cmd = ["gcc", *ocpqp.compile_flags(), "-fPIC", "-shared", "-std=c99"]
    cmd += [str(tmp_path / "qp_graph.c")]
    cmd += [str(ocpqp.SOURCES[2]), str(ocpqp.SOURCES[1]), "-lm", "-o", str(lib)]
    subprocess.run(cmd, check=True, capture_output=True)
    compiled = ca.external("qp_graph", str(lib))
    data = ocpqp.random_qp(*REAL, seed=5)
    direct = ocpqp.call(real, data)
    res = compiled(*[data[k] for k in ocpqp.INPUTS], 2.0)
    np.testing.assert_array_equal(np.asarray(res[0]).ravel(), 2.0 * direct["u"])
    for i, key in enumerate(ocpqp.OUTPUTS[1:], start=1):
        np.testing.assert_array_equal(np.asarray(res[i]).ravel(), direct[key])


def test_status_reports_the_iteration_cap():
    capped = ocpqp.build_external(*SMALL, name="bmvsa_ocpqp_capped", max_iter=1)
    data = ocpqp.random_qp(*SMALL, seed=2, u_bound=0.3, g_bound=0.2)
    sol = ocpqp.call(capped, data)
    assert sol["stats"][0] == 1
    assert sol["stats"][1] == 1
    assert sol["stats"][2] > 1e-9
    assert np.all(np.isfinite(sol["u"]))


def test_status_reports_a_numerical_failure(small):
    data = ocpqp.random_qp(*SMALL, seed=2)
    data["A"][0] = np.nan
    assert ocpqp.call(small, data)["stats"][0] == 2


def test_status_reports_a_failed_factorisation(small):
    """A non-convex QP (R = -10 I, nothing bounded): the reduced Hessian is indefinite even
    with the fallback regularisation."""
    data = ocpqp.random_qp(*SMALL, seed=1, u_bound=None, g_bound=None)
    data["R"] = np.tile((-10.0 * np.eye(SMALL[2])).ravel(), SMALL[0])
    assert ocpqp.call(small, data)["stats"][0] == 2


def test_singular_input_weight_converges(small):
    """R = 0, S = 0 (PSD, singular): the small regularisation suffices."""
    data = ocpqp.random_qp(*SMALL, seed=1, u_bound=0.3, g_bound=0.2)
    data["R"][:] = 0.0
    data["S"][:] = 0.0
    assert_matches(data, ocpqp.call(small, data), ocpqp.reference_solve(data), rtol=1e-5)


def test_iteration_count_is_reported_and_converged_status(small):
    data = ocpqp.random_qp(*SMALL, seed=3, u_bound=0.3, g_bound=0.2)
    stats = ocpqp.call(small, data)["stats"]
    assert stats[0] == 0
    assert 1 <= stats[1] <= 25
    assert stats[2] <= 1e-9


def test_library_is_cached_by_content(small):
    """A second build is the cached file (not rebuilt); other flags give another file."""
    first = ocpqp.build_library(*SMALL, name="bmvsa_ocpqp_small")
    mtime = first.stat().st_mtime_ns
    assert ocpqp.build_library(*SMALL, name="bmvsa_ocpqp_small") == first
    assert first.stat().st_mtime_ns == mtime
    capped = ocpqp.build_library(*SMALL, name="bmvsa_ocpqp_capped", max_iter=1)
    assert capped != first
    assert capped.parent == first.parent == ocpqp.cache_directory() / "ocpqp"
    assert all(p.exists() for p in ocpqp.SOURCES)


def test_quadratic_slack_weight_option():
    """eps > 0 (compile-time option): the slacks' cost is rho's + eps s^2 / 2."""
    eps = 1e-2
    f = ocpqp.build_external(*SMALL, name="bmvsa_ocpqp_eps", eps=eps)
    data = ocpqp.random_qp(*SMALL, seed=4, u_bound=0.3, g_bound=0.2)
    sol = ocpqp.call(f, data)
    ref = ocpqp.reference_solve(data, eps=eps)
    assert sol["stats"][0] == 0
    sc = scale_of(ref)
    for key in ("u", "x", "s"):
        np.testing.assert_allclose(sol[key], ref[key], rtol=0, atol=1e-6 * sc, err_msg=key)
    assert ocpqp.objective(data, sol["u"], sol["x"], sol["s"], eps) == pytest.approx(
        ref["objective"], rel=1e-8
    )


def test_plain_c_api_with_null_inputs(small):
    """The run-time-size API of ocpqp.h (ctypes): a NULL input means zeros, as in CasADi;
    same result as the fixed-size external."""
    so = ctypes.CDLL(str(ocpqp.build_library(*SMALL, name="bmvsa_ocpqp_small")))

    class Dims(ctypes.Structure):
        _fields_ = [(n, ctypes.c_int) for n in ("N", "nx", "nu", "ng")]

    N, nx, nu, ng = SMALL
    dims = Dims(*SMALL)
    so.bmvsa_ocpqp_work_size.restype = ctypes.c_size_t
    work = np.zeros(so.bmvsa_ocpqp_work_size(ctypes.byref(dims)))
    data = ocpqp.random_qp(*SMALL, seed=6, u_bound=0.3, g_bound=0.2)
    data["S"] = np.zeros_like(data["S"])
    arrays = [np.ascontiguousarray(data[k], dtype=float) for k in ocpqp.INPUTS]
    ptr = ctypes.POINTER(ctypes.c_double)
    args = [a.ctypes.data_as(ptr) for a in arrays]
    args[ocpqp.INPUTS.index("S")] = ptr()  # NULL
    m = ocpqp.multiplier_rows(nu, ng)
    outs = [np.zeros(nu * N), np.zeros(nx * (N + 1)), np.zeros(ng * N), np.zeros(3)]
    outs.append(np.zeros(m * N))
    status = so.bmvsa_ocpqp_solve(
        ctypes.byref(dims),
        (ptr * len(ocpqp.INPUTS))(*args),
        (ptr * len(ocpqp.OUTPUTS))(*[o.ctypes.data_as(ptr) for o in outs]),
        work.ctypes.data_as(ptr),
    )
    direct = ocpqp.call(small, data)
    assert status == 0
    np.testing.assert_allclose(outs[0], direct["u"], atol=1e-9)
    np.testing.assert_allclose(outs[1], direct["x"], atol=1e-9)
    assert outs[3][0] == 0


def _recentred(data: dict, sol: dict) -> dict:
    """The QP of `data` in the step from its solution `sol` (z = z* + δ: its solution δ = 0
    with the same slacks and multipliers), as the NMPC's QPs are: steps from the shifted
    last plan."""
    N, nx, nu, ng = ocpqp.sizes_of(data)
    out = {k: np.array(v, dtype=float) for k, v in data.items()}
    x, u = sol["x"].reshape(N + 1, nx), sol["u"].reshape(N, nu)
    for k in range(N):
        blk = partial(ocpqp._blocks, data, k=k)
        g = blk(key="C", rows=ng, cols=nx) @ x[k] + blk(key="D", rows=ng, cols=nu) @ u[k]
        out["r"][k * nu : (k + 1) * nu] += (
            blk(key="R", rows=nu, cols=nu) @ u[k] + blk(key="S", rows=nu, cols=nx) @ x[k]
        )
        if k > 0:
            grad = blk(key="Q", rows=nx, cols=nx) @ x[k] + blk(key="S", rows=nu, cols=nx).T @ u[k]
            out["q"][k * nx : (k + 1) * nx] += grad
        dyn = (
            blk(key="A", rows=nx, cols=nx) @ x[k] + blk(key="B", rows=nx, cols=nu) @ u[k] - x[k + 1]
        )
        out["b"][k * nx : (k + 1) * nx] += dyn
        for key, v in (("lbu", u[k]), ("ubu", u[k])):
            out[key][k * nu : (k + 1) * nu] -= v
        for key in ("lg", "ug"):
            out[key][k * ng : (k + 1) * ng] -= g
    out["q"][N * nx :] += ocpqp._blocks(data, "Q", N, nx, nx) @ x[N]
    out["x0"] = np.zeros(nx)
    return out


def test_warm_start_from_a_nearby_solution_is_the_same_solution(real):
    """A QP in the step from a neighbouring QP's solution (as the NMPC's: the last sample's
    plan shifted), warm-started with that solution's multipliers (lam0, as the NMPC passes
    them): the reference's solution, to the solver's accuracy; the multipliers it returns
    are non-negative and not all zero. (Fewer iterations are not asserted here: the floors
    are set for the NMPC's QPs, where tests/test_riccati_rti.py measures them; on this
    random QP, of other scales, the defaults take 24 iterations warm and 20 cold.)"""
    data = ocpqp.random_qp(*REAL, seed=8, u_bound=0.3, g_bound=0.2)
    first = ocpqp.call(real, data)
    assert first["stats"][0] == 0
    nearby = _recentred(data, first)
    nearby["x0"] = 1e-3 * np.random.default_rng(3).standard_normal(REAL[1])
    cold = ocpqp.call(real, nearby)
    warm = ocpqp.call(real, {**nearby, "lam0": first["lam"]})
    assert cold["stats"][0] == 0 and warm["stats"][0] == 0
    assert_matches(nearby, warm, ocpqp.reference_solve(nearby))
    assert np.all(warm["lam"] >= 0.0)
    assert warm["lam"].max() > 0.0


def test_zero_multiplier_guess_is_the_cold_start(real):
    """lam0 = 0 (and lam0 left out) give the cold start bit for bit; a QP that fails returns
    no multipliers (lam = 0), so the next one starts cold."""
    data = ocpqp.random_qp(*REAL, seed=9, u_bound=0.3, g_bound=0.2)
    without = ocpqp.call(real, {k: v for k, v in data.items() if k != "lam0"})
    zeros = ocpqp.call(real, data)
    for key in ocpqp.OUTPUTS:
        np.testing.assert_array_equal(without[key], zeros[key])
    broken = {**data, "A": np.full_like(data["A"], np.nan), "lam0": zeros["lam"]}
    failed = ocpqp.call(real, broken)
    assert failed["stats"][0] == 2
    assert not failed["lam"].any()


def test_a_warm_start_that_does_not_converge_is_redone_cold():
    """A multiplier guess far off (1e8 on every row) under an iteration cap the cold start
    meets: the solve falls back to the cold start and returns its result bit for bit."""
    data = ocpqp.random_qp(*SMALL, seed=4, u_bound=0.3, g_bound=0.2)
    free = ocpqp.build_external(*SMALL, name="bmvsa_ocpqp_small")
    cold = ocpqp.call(free, data)
    assert cold["stats"][0] == 0
    cap = int(cold["stats"][1])
    capped = ocpqp.build_external(*SMALL, name="bmvsa_ocpqp_cap_cold", max_iter=cap)
    far = {**data, "lam0": np.full_like(data["lam0"], 1e8)}
    redone = ocpqp.call(capped, far)
    for key in ocpqp.OUTPUTS:
        np.testing.assert_array_equal(redone[key], cold[key], err_msg=key)
