"""The named layout of the constraint vector g (`DirectCollocation.constraint_layout`): its
blocks tile the solver's g, its equality flags match the bounds, the stage-wise order it
generates is the fatrop order, the dual shift moves each interval-indexed block by one
interval, and the g the solver sees is, block by block, what the transcription says."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from bmvsa_ocp.models.base import OdeModel
from bmvsa_ocp.ocp import CollocationScheme, DirectCollocation, OcpData, OcpStructure
from bmvsa_ocp.ocp.collocation import DesignSpace

ORDER = (
    "initial",
    "defect",
    "continuity",
    "path",
    "soft_lower",
    "soft_upper",
    "terminal",
    "duration_chain",
)
X_SCALE, U_SCALE = np.array([1.0, 2.0]), np.array([3.0])
PATH_SCALE, TERMINAL_SCALE, INITIAL_SCALE = np.array([1.0, 2.0, 0.5]), np.array([1.0, 2.0]), 3.0


def path_rows(x, u):
    """The double integrator's three path rows (rows 0 and 2 soft when asked)."""
    return ca.vertcat(x[0], x[1] * u, u + x[0])


def structure(soft=False, terminal=False, free_time=False, free_initial=False) -> OcpStructure:
    """A double integrator with every kind of constraint block on request: soft path rows,
    terminal rows, a free horizon, and a free initial state with a design variable."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    d, p, r, w = ca.SX.sym("d", 0), ca.SX.sym("p", 0), ca.SX.sym("r", 0), ca.SX.sym("w", 0)
    model = OdeModel(
        "di",
        ("s", "v"),
        ("a",),
        (),
        (),
        ("s",),
        ca.Function("f", [x, u, d, p], [ca.vertcat(x[1], u)]),
        ca.Function("y", [x, u, d, p], [x[0]]),
        X_SCALE,
        U_SCALE,
    )
    args = [x, u, d, r, p]
    z = ca.SX.sym("z", 1)
    design = DesignSpace(
        ("z",),
        np.array([2.0]),
        ca.Function("pm", [z, p], [ca.SX(0, 1)]),
        ca.Function("c", [z, p], [z**2]),
    )
    return OcpStructure(
        model=model,
        reference_names=(),
        weight_names=(),
        stage_cost=ca.Function("L", [*args, w], [u**2]),
        path=ca.Function("g", args, [path_rows(x, u)]),
        path_names=("s", "vu", "us"),
        path_scale=PATH_SCALE,
        soft_rows=(0, 2) if soft else (),
        terminal=ca.Function("t", args, [x]) if terminal else None,
        terminal_names=("s", "v") if terminal else (),
        terminal_scale=TERMINAL_SCALE if terminal else np.ones(0),
        free_time=free_time,
        design=design if free_initial else None,
        initial=ca.Function("i", args, [x[0] + x[1] ** 2]) if free_initial else None,
        initial_names=("i",) if free_initial else (),
        initial_scale=np.array([INITIAL_SCALE]) if free_initial else np.ones(0),
    )


def data(dc: DirectCollocation, rng: np.random.Generator) -> OcpData:
    """Bounds with lb < ub on every row that is not an equality by construction."""
    lb = rng.normal(size=dc.ng) - 1.0
    no_signal = lambda t: np.zeros((0, len(t)))  # noqa: E731
    return OcpData(
        x_init=rng.normal(size=dc.nx),
        params=np.zeros(0),
        weights=np.zeros(0),
        duration=0.8,
        disturbance=no_signal,
        reference=no_signal,
        path_lb=lb,
        path_ub=lb + 1.0,
        input_lb=[-1.0],
        input_ub=[1.0],
        terminal_lb=np.full(dc.nT, -1.0) if dc.nT else None,
        terminal_ub=np.full(dc.nT, 1.0) if dc.nT else None,
        duration_bounds=(0.1, 5.0) if dc.structure.free_time else None,
        initial_lb=np.array([-1.0]) if dc.free_initial else None,
        initial_ub=np.array([1.0]) if dc.free_initial else None,
        design_lb=np.array([0.1]) if dc.nz else None,
        design_ub=np.array([2.0]) if dc.nz else None,
    )


CASES = {
    "plain-radau1": (dict(), "radau", 1, "all"),
    "soft-radau3": (dict(soft=True), "radau", 3, "all"),
    "soft-radau2-boundaries": (dict(soft=True), "radau", 2, "boundaries"),
    "soft-terminal-free-time-legendre2": (
        dict(soft=True, terminal=True, free_time=True),
        "legendre",
        2,
        "all",
    ),
    "free-initial-soft-terminal-radau3": (
        dict(soft=True, terminal=True, free_initial=True),
        "radau",
        3,
        "all",
    ),
    "free-initial-legendre1": (dict(free_initial=True), "legendre", 1, "all"),
}


def build(case: str, intervals: int = 3, solver: str = "ipopt") -> DirectCollocation:
    kwargs, points, degree, path_points = CASES[case]
    scheme = CollocationScheme(points, degree)
    return DirectCollocation(structure(**kwargs), intervals, scheme, solver, None, path_points)


@pytest.fixture(scope="module", params=sorted(CASES))
def dc(request) -> DirectCollocation:
    return build(request.param)


# ------------------------------------------------------------------------------- the layout
def test_blocks_tile_the_solver_g_in_the_documented_order(dc):
    layout = dc.constraint_layout()
    names = [b.name for b in layout]
    assert names == [n for n in ORDER if n in names]
    assert names[:4] == list(ORDER[:4])
    assert ("soft_lower" in names) == bool(dc.structure.soft_rows)
    assert ("terminal" in names) == (dc.structure.terminal is not None)
    assert ("duration_chain" in names) == dc.structure.free_time
    assert sum(b.size for b in layout) == dc.solver.size1_out("g")
    start = 0
    for block in layout:
        assert dc.block_slice(block.name) == slice(start, start + block.size)
        start += block.size
    path = dc.block_slice("path")
    assert path.stop - path.start == dc.n_hard * dc.n_points
    with pytest.raises(KeyError, match="no constraint block"):
        dc.block_slice("nonexistent")


def test_equality_rows_are_those_with_equal_bounds(dc, rng):
    b = dc.bounds(data(dc, rng))
    eq = dc._equality_rows()
    assert eq.shape == b["lbg"].shape
    assert_array_equal(eq, b["lbg"] == b["ubg"])


def test_bounds_block_by_block(dc, rng):
    dat = data(dc, rng)
    b = dc.bounds(dat)
    plb, pub = dat.path_lb / PATH_SCALE, dat.path_ub / PATH_SCALE
    hard, soft = list(dc.hard_rows), list(dc.structure.soft_rows)
    inf = np.full(dc.n_soft * dc.n_points, np.inf)
    expected = {
        "path": (np.tile(plb[hard], dc.n_points), np.tile(pub[hard], dc.n_points)),
        "soft_lower": (np.tile(plb[soft], dc.n_points), inf),  # G + s ≥ lb
        "soft_upper": (-inf, np.tile(pub[soft], dc.n_points)),  # G − s ≤ ub
    }
    if dc.nT:
        expected["terminal"] = (dat.terminal_lb / TERMINAL_SCALE, dat.terminal_ub / TERMINAL_SCALE)
    if dc.free_initial:
        expected["initial"] = (dat.initial_lb / INITIAL_SCALE, dat.initial_ub / INITIAL_SCALE)
    for block in dc.constraint_layout():
        sl = dc.block_slice(block.name)
        lb, ub = expected.get(block.name, (np.zeros(block.size), np.zeros(block.size)))
        assert block.equality == (block.name not in expected)
        assert_array_equal(b["lbg"][sl], lb)
        assert_array_equal(b["ubg"][sl], ub)


# -------------------------------------------------------------------------- the stage order
def fatrop_order(N, nx, d, n_int, n_hard, n_soft) -> np.ndarray:
    """The stage-wise row order written out by hand (as `_stage_constraint_order` was before
    the layout): per interval k, k's continuity gap, in stage 0 the initial rows, k's defects,
    the hard path rows of each of k's point columns, then each soft block's rows of them."""
    defect = nx
    cont = defect + nx * d * N
    path = cont + nx * N
    n_points = N * (1 + n_int)
    soft = (path + n_hard * n_points, path + (n_hard + n_soft) * n_points)
    order = []
    for k in range(N):
        order += list(cont + k * nx + np.arange(nx))
        if k == 0:
            order += list(range(nx))
        order += list(defect + k * nx * d + np.arange(nx * d))
        cols = [g * N + k for g in range(1 + n_int)]
        for c in cols:
            order += list(path + c * n_hard + np.arange(n_hard))
        for start in soft if n_soft else ():
            for c in cols:
                order += list(start + c * n_soft + np.arange(n_soft))
    return np.array(order)


@pytest.mark.parametrize("case", ["plain-radau1", "soft-radau3", "soft-radau2-boundaries"])
def test_stage_order_is_the_fatrop_order_and_a_permutation(case):
    dc = build(case, intervals=4)
    order = dc._stage_constraint_order()
    assert_array_equal(np.sort(order), np.arange(dc.solver.size1_out("g")))
    expected = fatrop_order(4, dc.nx, dc.scheme.degree, dc.n_int, dc.n_hard, dc.n_soft)
    assert_array_equal(order, expected)
    # every stage opens with its continuity gap, stage 0 then holds the initial rows
    gap = dc.block_slice("continuity")
    assert_array_equal(order[: dc.nx], np.arange(gap.start, gap.start + dc.nx))
    assert_array_equal(order[dc.nx : 2 * dc.nx], np.arange(dc.nx))


@pytest.mark.skipif(not ca.has_nlpsol("fatrop"), reason="fatrop is not available")
def test_fatrop_solver_uses_the_layout_stage_order():
    dc = build("soft-radau2-boundaries", intervals=4, solver="fatrop")
    assert_array_equal(dc._gperm, dc._stage_constraint_order())
    assert_array_equal(dc._gperm, fatrop_order(4, dc.nx, 2, dc.n_int, dc.n_hard, dc.n_soft))


@pytest.mark.parametrize(
    "case", ["soft-terminal-free-time-legendre2", "free-initial-soft-terminal-radau3"]
)
def test_blocks_without_a_stage_are_refused_by_the_stage_order(case):
    with pytest.raises(ValueError, match="no place in the stage order"):
        build(case)._stage_constraint_order()


# ------------------------------------------------------------------------------ the shift
def test_dual_shift_moves_each_interval_block_one_interval(dc):
    N = dc.N
    idx = np.arange(dc.solver.size1_out("g"), dtype=float)
    shifted = dc.shift_dual(idx).astype(int)
    for block in dc.constraint_layout():
        sl = dc.block_slice(block.name)
        got, orig = shifted[sl], idx[sl].astype(int)
        if not block.shifts:
            assert block.name in ("initial", "terminal", "duration_chain")
            assert_array_equal(got, orig)
            continue
        n_int_cols = block.rows * block.groups * N
        cols = got[:n_int_cols].reshape(block.groups, N, block.rows)
        ref = orig[:n_int_cols].reshape(block.groups, N, block.rows)
        assert_array_equal(cols[:, :-1], ref[:, 1:])  # column k takes column k + 1's
        assert_array_equal(cols[:, -1], ref[:, -1])  # the last interval keeps its own
        assert_array_equal(got[n_int_cols:], orig[n_int_cols:])  # X_0's column stays
        on_points = block.name in ("path", "soft_lower", "soft_upper")
        assert block.extra == (1 if on_points and dc.free_initial else 0)


# ------------------------------------------------------------------- g, block by block
def blocks_by_hand(dc: DirectCollocation, V: np.ndarray, data: OcpData) -> dict:
    """Each block of g at the block-layout primal V, from the transcription's definition in
    NumPy (the double integrator ẋ = (v, a)), independently of `_build`."""
    N, d, nx = dc.N, dc.scheme.degree, dc.nx
    C, D, _ = dc.scheme.coefficients()
    s = dc.structure
    X = dc._slice(V, "X").reshape(N + 1, nx).T * X_SCALE[:, None]
    XC = dc._slice(V, "XC").reshape(N, d, nx).transpose(2, 0, 1) * X_SCALE[:, None, None]
    U = dc._slice(V, "U").reshape(N, 1).T * U_SCALE[:, None]
    SL = dc._slice(V, "SL").reshape(dc.n_points, dc.n_soft).T
    T = dc._slice(V, "T") if s.free_time else np.full(N, data.duration)
    h = T / N
    if s.initial is not None:
        initial = np.array([X[0, 0] + X[1, 0] ** 2]) / INITIAL_SCALE
    else:
        initial = (X[:, 0] - data.x_init) / X_SCALE
    defect, continuity = [], []
    for k in range(N):
        pts = [X[:, k]] + [XC[:, k, j] for j in range(d)]
        for j in range(1, d + 1):
            xp = sum(C[r, j] * pts[r] for r in range(d + 1))
            f = np.array([pts[j][1], U[0, k]])
            defect.append((h[k] * f - xp) / X_SCALE)
        continuity.append((X[:, k + 1] - sum(D[r] * pts[r] for r in range(d + 1))) / X_SCALE)
    g = lambda x, u: np.array(ca.evalf(path_rows(ca.DM(x), ca.DM(u)))).ravel()  # noqa: E731
    columns = [g(X[:, k + 1], U[:, k]) for k in range(N)]  # boundaries X_1..X_N
    columns += [g(XC[:, k, j - 1], U[:, k]) for j in dc.path_interior for k in range(N)]
    if dc.free_initial:
        columns.append(g(X[:, 0], U[:, 0]))
    G = np.array(columns).T / PATH_SCALE[:, None]  # ng × n_points
    soft = list(s.soft_rows)
    parts = {
        "initial": initial,
        "defect": np.concatenate(defect),
        "continuity": np.concatenate(continuity),
        "path": G[list(dc.hard_rows)].T.ravel(),
        "soft_lower": (G[soft] + SL).T.ravel(),
        "soft_upper": (G[soft] - SL).T.ravel(),
        "terminal": X[:, N] / TERMINAL_SCALE,
        "duration_chain": T[:-1] - T[1:],
    }
    return {b.name: parts[b.name] for b in dc.constraint_layout()}


def test_solver_g_is_the_blocks_evaluated_one_by_one(dc, rng):
    dat = data(dc, rng)
    V = rng.normal(size=dc.n_var)
    if dc.structure.free_time:
        V[slice(*dc._offsets["T"])] = rng.uniform(0.5, 1.5, size=dc.N)  # unequal copies of T
    g = np.array(dc.solver.get_function("nlp_g")(V, dc.parameters(dat))).ravel()
    expected = blocks_by_hand(dc, V, dat)
    for block in dc.constraint_layout():
        assert_allclose(g[dc.block_slice(block.name)], expected[block.name], atol=1e-12)


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_path_bounds_updater_equals_rebuilding_the_bounds(solver):
    """Re-bounding only the path rows (the NMPC's tightening at every sample) gives the same
    lbx, ubx, lbg, ubg as `solver_bounds` with those path bounds, in the block and the
    stage-wise (fatrop) order."""
    rng = np.random.default_rng(3)
    dc = build("soft-radau2-boundaries", solver=solver)
    base = data(dc, rng)
    update = dc.path_bounds_updater(base)
    for _ in range(3):
        lb = rng.normal(size=dc.ng) - 1.0
        ub = lb + rng.uniform(0.5, 2.0, size=dc.ng)
        base.path_lb, base.path_ub = lb, ub
        rebuilt, updated = dc.solver_bounds(base), update(lb, ub)
        for name in ("lbx", "ubx", "lbg", "ubg"):
            assert_array_equal(np.array(getattr(updated, name)), np.array(getattr(rebuilt, name)))
