"""Real-time iteration on a stage-wise QP solved by a Riccati interior point (issue 12).

One SQP step of `DirectCollocation`'s NLP (the transcription's own W, P, f, g), like
`ocp/condensed.py`'s, but condensed only *within* each interval: the defects of interval k are
solved for its collocation states dXC_k, the continuity gives dX_{k+1} = A_k dX_k + B_k dU_k
+ b_k, and what is left is an optimal-control QP in the node states and the flows — stage
size (nx, nu) = (6, 4) — with the Gauss-Newton Hessian of the least-squares running cost
(2 J_Rᵀ J_R: positive semidefinite, no convexification, no multipliers needed) and the soft
path rows as stage rows with one slack each (the NLP's exact L1 penalty):

    min  Σ_k ½ x_kᵀQ_k x_k + u_kᵀS_k x_k + ½ u_kᵀR_k u_k + q_kᵀx_k + r_kᵀu_k + ρ_kᵀs_k + q_Nᵀx_N
    s.t. x_0 given, x_{k+1} = A_k x_k + B_k u_k + b_k, lbu_k ≤ u_k ≤ ubu_k,
         lg_k − s_k ≤ C_k x_k + D_k u_k ≤ ug_k + s_k, s_k ≥ 0.

A soft row sits at node k+1 with flow U_k; through the dynamics it is a row of stage k
(C_k = J_x A_k, D_k = J_x B_k + J_u). The QP is solved by `codegen/c/ocpqp.c` (a Riccati
recursion per interior-point iteration, Mehrotra's predictor-corrector; no active-set
combinatorics, so its time is nearly the same at every sample), called as a CasADi
`external` inside the same graph: one Function of (w, p, bounds) → the new primal, which
CasADi generates as C with everything around it (`codegen/step.py`, `codegen/compiled.py`).
The expansion takes the QP's states and flows, the collocation states from the per-interval
maps, and the least slacks the linearised rows need.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np

from bmvsa_ocp.codegen import ocpqp
from bmvsa_ocp.ocp import jit
from bmvsa_ocp.ocp.collocation import DirectCollocation
from bmvsa_ocp.ocp.condensed import CondensedRti, NlpBlocks, check_layout

log = logging.getLogger(__name__)

#: the QP's inputs and outputs (codegen/c/ocpqp_casadi.c), in order
QP_INPUTS, QP_OUTPUTS = ocpqp.INPUTS, ocpqp.OUTPUTS
#: the least width of a flow's box in the QP (scaled flows, of order 1)
FIXED_FLOW_WIDTH = 1e-8


def check_transcription(dc: DirectCollocation) -> None:
    """Raise ValueError for a transcription this iteration does not take: what the condensed
    one refuses (`condensed.check_layout`), and a primal of other blocks than X, XC, U, SL."""
    check_layout(dc, "the Riccati iteration")
    keys = [k for k, (a, b) in sorted(dc._offsets.items(), key=lambda kv: kv[1][0]) if b > a]
    if keys != ["X", "XC", "U", "SL"]:
        raise ValueError(f"the Riccati iteration takes the primal X, XC, U, SL, not {keys}")


def _interval_function(
    nx: int, nu: int, nc: int, ns: int, nres: int, patterns: list[ca.Sparsity]
) -> ca.Function:
    """Interval k's stage of the QP (SX, mapped over the intervals): the condensing of
    `CondensedRti._stage_function` (dynamics, the collocation states' map, the Gauss-Newton
    terms) and the soft rows at node k+1 as rows of stage k (C = J_x A, D = J_x B + J_u,
    c = J_x b + value). `patterns`: the sparsity of Dx, Dc, Du, Ex, Ec, JRc, JRu, J_x, J_u."""
    inner = CondensedRti._stage_function(nx, nu, nc, nres, patterns[:7])
    names = ("Dx", "Dc", "Du", "Ex", "Ec", "JRc", "JRu", "Jsx", "Jsu")
    Dx, Dc, Du, Ex, Ec, Jc, Ju, Jsx, Jsu = (
        ca.SX.sym(n, sp) for n, sp in zip(names, patterns, strict=True)
    )
    dd, cc = ca.SX.sym("d", nc), ca.SX.sym("c", nx)
    fc, fu, fx = ca.SX.sym("fc", nc), ca.SX.sym("fu", nu), ca.SX.sym("fx", nx)
    value = ca.SX.sym("g", ns)
    Phi, Gam, phi, Pc, Qc, rc, Q, S, R, Ge, Fe = inner(Dx, Dc, Du, dd, Ex, Ec, cc, Jc, Ju, fc, fu)
    return ca.Function(
        "interval_stage",
        [Dx, Dc, Du, dd, Ex, Ec, cc, Jc, Ju, fc, fu, fx, Jsx, Jsu, value],
        [
            Phi,
            Gam,
            phi,
            Pc,
            Qc,
            rc,
            2 * Q,
            2 * S,
            2 * R,
            fx + Ge,
            Fe,
            ca.densify(Jsx @ Phi),
            ca.densify(Jsx @ Gam + Jsu),
            ca.densify(Jsx @ phi + value),
        ],
    )


def _expansion_function(nx: int, nu: int, nc: int, ns: int) -> ca.Function:
    """Interval k's collocation states and slacks from the QP's dx_k, du_k (mapped): dXC =
    Pc dx + Qc du + rc; the least slack the linearised rows need, max(0, lb − G, G − ub)."""
    Pc, Qc, rc = ca.SX.sym("Pc", nc, nx), ca.SX.sym("Qc", nc, nu), ca.SX.sym("rc", nc)
    C, D, c = ca.SX.sym("C", ns, nx), ca.SX.sym("D", ns, nu), ca.SX.sym("c", ns)
    dx, du = ca.SX.sym("dx", nx), ca.SX.sym("du", nu)
    lb, ub = ca.SX.sym("lb", ns), ca.SX.sym("ub", ns)
    G = C @ dx + D @ du + c
    return ca.Function(
        "interval_expand",
        [Pc, Qc, rc, C, D, c, dx, du, lb, ub],
        [Pc @ dx + Qc @ du + rc, ca.fmax(0, ca.fmax(lb - G, G - ub))],
    )


#: the Jacobian blocks of the stage QP's linearisation, by name (`IntervalLinearisation`)
BLOCK_NAMES = ("Dx", "Dc", "Du", "Ex", "Ec", "JRc", "JRu", "Jsx", "Jsu")


def gathered_linearisation(nb: NlpBlocks, w, p) -> tuple[list[ca.Sparsity], dict]:
    """What `IntervalLinearisation` gives, gathered from the whole NLP's linearisation
    (`NlpBlocks.linearise`): the nine blocks' sparsity and the blocks and values by name."""
    dc = nb.dc
    N, nx, nu, ns = dc.N, dc.nx, dc.nu, dc.n_soft
    o = dc._offsets
    gv, J, gf, JR = nb.linearise(w, p)
    rs = nb.soft_rows
    pairs = [*nb.interval_pairs, ("J", rs, lambda k: nb.X(k + 1)), ("J", rs, nb.U)]
    patterns, stacked = nb.gather(J, JR, pairs)
    cols = lambda key, n: ca.reshape(gf[o[key][0] : o[key][1]], n, -1)  # noqa: E731
    sl = slice(*o["SL"])
    r0 = nb.rows("initial", 0, dc.n_init)
    lin = dict(zip(BLOCK_NAMES, stacked, strict=True))
    lin.update(
        defect=ca.reshape(gv[dc.block_slice("defect")], nb.nc, N),
        continuity=ca.reshape(gv[dc.block_slice("continuity")], nx, N),
        soft=ca.reshape(gv[dc.block_slice("soft_lower")] - w[sl], ns, N),
        fc=cols("XC", nb.nc),
        fu=cols("U", nu),
        fx=cols("X", nx)[:, :N],
        g0=gv[r0],
        J0=J[r0, nb.X(0)],
        qN=gf[nb.X(N)],
        rho=gf[sl],
    )
    return patterns, lin


def _depends_on(expr: ca.SX, symbols: ca.SX) -> np.ndarray:
    """The entries of `symbols` that `expr` depends on (its Jacobian's columns with an entry)."""
    return np.unique(ca.jacobian(expr, symbols).sparsity().get_col())


class IntervalLinearisation:
    """The linearisation the iteration reads, as one SX Function of one interval's variables
    (X_k, XC_k, U_k, X_{k+1}, SL_k) and of the parameters its rows depend on, mapped over the
    intervals: the defects', continuity's and soft rows' values and Jacobian blocks, the
    residuals' Jacobian blocks and the cost's gradient 2 J_Rᵀ R (f = ‖R‖² + the slacks'
    linear penalty), plus the few rows of no interval (the initial state's, the slacks'
    weights, X_N's gradient) in a second small Function. The same numbers as the whole NLP's
    expanded linearisation (`NlpBlocks.linearise`, checked at build on a random point), with
    machine code of one interval instead of twenty (measured: 397 of the compiled step's
    610 KB of code were the whole one, out of the cache at every step of a closed loop).
    `build` returns None for an NLP whose intervals are not alike in this sense."""

    def __init__(self, nb: NlpBlocks, function: ca.Function, variables, params, aux) -> None:
        self.nb, self.function, self.aux = nb, function, aux
        self._variables, self._params = variables, params  # (entries × N) index tables

    @classmethod
    def build(cls, nb: NlpBlocks) -> IntervalLinearisation | None:
        """The linearisation of `nb`'s NLP by intervals: interval 0's rows (defects,
        continuity, soft rows at node 1, residuals) as a Function of its variables and of the
        parameters they depend on; None if some interval's rows read variables outside its
        own, or another number of parameters, or if the mapped Function does not give the
        whole linearisation's numbers (`_agrees`)."""
        dc = nb.dc
        N = dc.N
        W, P = ca.SX.sym("W", dc.n_var), ca.SX.sym("P", dc.n_par)
        mx = ca.Function("nlp_rows", [dc.nlp["x"], dc.nlp["p"]], [dc.nlp["g"], dc.residuals])
        g, R = mx.expand()(W, P)

        def rows(k: int) -> list[int]:  # interval k's rows: defects, continuity, soft rows
            return nb.rows("defect", k, nb.nc) + nb.rows("continuity", k, dc.nx) + nb.soft_rows(k)

        columns = lambda k: nb.X(k) + nb.C(k) + nb.U(k) + nb.X(k + 1) + nb.S(k)  # noqa: E731
        deps = []
        for k in range(N):
            expr = ca.vertcat(g[rows(k)], R[nb.residual_rows(k)])
            if not set(_depends_on(expr, W)) <= set(columns(k)):
                return None
            deps.append(_depends_on(expr, P))
        if len({d.size for d in deps}) != 1:
            return None
        variables = np.array([columns(k) for k in range(N)]).T
        params = np.array(deps).T
        wl, pl = ca.SX.sym("w", variables.shape[0]), ca.SX.sym("p", params.shape[0])
        local = ca.vertcat(W[variables[:, 0].tolist()], P[params[:, 0].tolist()])
        expr0 = ca.vertcat(g[rows(0)], R[nb.residual_rows(0)])
        gl, Rl = ca.vertsplit(
            ca.substitute(expr0, local, ca.vertcat(wl, pl)), [0, len(rows(0)), expr0.numel()]
        )
        function = cls._linearisation_function(nb, gl, Rl, wl, pl)
        aux = cls._aux_function(nb)
        lin = cls(nb, function, variables, params, aux)
        return lin if lin._agrees() else None

    @staticmethod
    def _linearisation_function(nb: NlpBlocks, gl, Rl, wl, pl) -> ca.Function:
        """Interval 0's linearisation from its rows `gl` (defects, continuity, soft rows) and
        residuals `Rl` as expressions of its variables `wl` and parameters `pl`."""
        dc = nb.dc
        nx, nc, nu, ns = dc.nx, nb.nc, dc.nu, dc.n_soft
        cx, cc, cu = slice(0, nx), slice(nx, nx + nc), slice(nx + nc, nx + nc + nu)
        c1 = slice(nx + nc + nu, 2 * nx + nc + nu)
        r_d, r_c, r_s = slice(0, nc), slice(nc, nc + nx), slice(nc + nx, nc + nx + ns)
        J, JR = ca.jacobian(gl, wl), ca.jacobian(Rl, wl)
        sl = wl[2 * nx + nc + nu :]
        outputs = {
            "Dx": J[r_d, cx],
            "Dc": J[r_d, cc],
            "Du": J[r_d, cu],
            "Ex": J[r_c, cx],
            "Ec": J[r_c, cc],
            "JRc": JR[:, cc],
            "JRu": JR[:, cu],
            "Jsx": J[r_s, c1],
            "Jsu": J[r_s, cu],
            "defect": gl[r_d],
            "continuity": gl[r_c],
            "soft": gl[r_s] - sl,  # the soft rows' G (the NLP's row is G + s)
            "fc": 2 * JR[:, cc].T @ Rl,
            "fu": 2 * JR[:, cu].T @ Rl,
            "fx": 2 * JR[:, cx].T @ Rl,
        }
        return ca.Function(
            "interval_linearise",
            [wl, pl],
            list(outputs.values()),
            ["w", "p"],
            list(outputs),
            {"cse": True},
        )

    @staticmethod
    def _aux_function(nb: NlpBlocks) -> ca.Function:
        """The rows of no interval: the initial state's value and Jacobian in X_0, the cost's
        gradient in X_N and in the slacks (their weights)."""
        dc = nb.dc
        W, P, g, f = dc.nlp["x"], dc.nlp["p"], dc.nlp["g"], dc.nlp["f"]
        r0, o = nb.rows("initial", 0, dc.n_init), dc._offsets
        gf = ca.gradient(f, W)
        outs = [
            g[r0],
            ca.jacobian(g[r0], W)[:, nb.X(0)],
            gf[nb.X(dc.N)],
            gf[o["SL"][0] : o["SL"][1]],
        ]
        return ca.Function("boundary_linearise", [W, P], outs).expand()

    def __call__(self, w, p) -> dict:
        """The stacked blocks (each interval's side by side, as `NlpBlocks.gather`) and values
        at (w, p), MX: the names of `_linearisation_function`'s outputs, and `g0`, `J0`, `qN`,
        `rho`."""
        N = self.nb.dc.N
        wl = ca.reshape(w[self._variables.ravel(order="F").tolist()], -1, N)
        pl = ca.reshape(p[self._params.ravel(order="F").tolist()], -1, N)
        out = dict(zip(self.function.name_out(), self.function.map(N)(wl, pl), strict=True))
        out.update(zip(("g0", "J0", "qN", "rho"), self.aux(w, p), strict=True))
        return out

    def _agrees(self) -> bool:
        """Every block and value equals the whole linearisation's (`gathered_linearisation`)
        on a random point, to 1e-9 of their scale (NaN where it has NaN)."""
        dc = self.nb.dc
        w, p = ca.MX.sym("w", dc.n_var), ca.MX.sym("p", dc.n_par)
        mine, (_, ref) = self(w, p), gathered_linearisation(self.nb, w, p)
        both = [ca.vertcat(*[ca.vec(ca.densify(d[k])) for k in ref]) for d in (ref, mine)]
        rng = np.random.default_rng(0)
        point = (rng.uniform(0.5, 1.5, dc.n_var), rng.uniform(0.5, 1.5, dc.n_par))
        a, b = (np.array(v).ravel() for v in ca.Function("check", [w, p], both)(*point))
        ok = np.isfinite(a) & np.isfinite(b)
        if ok.sum() < 0.9 * a.size or np.any(np.isnan(a) != np.isnan(b)):
            return False
        scale = max(np.abs(a[ok]).max(), 1e-12)
        return bool(np.abs(a[ok] - b[ok]).max() <= 1e-9 * scale)


class RiccatiRti:
    """One real-time iteration of `dc`'s NLP on the stage-wise QP (module docstring), the QP
    solved by `qp` (a Function of `QP_INPUTS` → `QP_OUTPUTS`; default `riccati_qp`, the
    compiled solver of `codegen.ocpqp`; `reference_qp` for tests)."""

    def __init__(self, dc: DirectCollocation, qp: ca.Function | None = None) -> None:
        check_transcription(dc)
        qp = qp if qp is not None else riccati_qp(dc)
        if qp.name_in() != list(QP_INPUTS) or qp.name_out() != list(QP_OUTPUTS):
            raise ValueError(f"QP Function {qp.name()}: inputs {QP_INPUTS}, outputs {QP_OUTPUTS}")
        self.dc, self.qp = dc, qp
        self.dims = (dc.N, dc.nx, dc.nu, dc.n_soft)
        w = ca.MX.sym("w", dc.n_var)
        p = ca.MX.sym("p", dc.n_par)
        lbx, ubx = ca.MX.sym("lbx", dc.n_var), ca.MX.sym("ubx", dc.n_var)
        lbg, ubg = ca.MX.sym("lbg", dc._n_g), ca.MX.sym("ubg", dc._n_g)
        self._blocks = NlpBlocks(dc)
        self._interval_lin = IntervalLinearisation.build(self._blocks)
        if self._interval_lin is None:
            log.info("%s: intervals not alike: the whole NLP's linearisation", dc)
        lam_x, lam_g = ca.MX.sym("lam_x", dc.n_var), ca.MX.sym("lam_g", dc._n_g)
        outputs = self.graph(w, p, lbx, ubx, lbg, ubg, lam_x, lam_g)
        self.function = ca.Function(
            "rti_riccati",
            [w, p, lbx, ubx, lbg, ubg, lam_x, lam_g],
            list(outputs),
            ["w", "p", "lbx", "ubx", "lbg", "ubg", "lam_x", "lam_g"],
            ["w_new", "stats", "lam_x_new", "lam_g_new"],
        )

    def _linearised(self, w, p) -> tuple[list[ca.Sparsity], dict]:
        """The blocks and values of the linearisation at (w, p) that the stage QP is made of,
        by name (`IntervalLinearisation`'s), and the sparsity of the nine Jacobian blocks:
        from the per-interval Function when there is one, else gathered from the whole
        NLP's (`NlpBlocks.linearise`)."""
        if self._interval_lin is not None:
            lin = self._interval_lin(w, p)
            f = self._interval_lin.function
            return [f.sparsity_out(n) for n in BLOCK_NAMES], lin
        return gathered_linearisation(self._blocks, w, p)

    def graph(self, w, p, lbx, ubx, lbg, ubg, lam_x, lam_g) -> tuple:
        """The new primal, the QP's stats [status, iterations, residual] and the new bound and
        constraint multipliers from the plan `w` with its multipliers `lam_x`, `lam_g` (the
        shifted plan's: the QP's warm start, `qp_multipliers`) under these bounds, as MX
        expressions (to be part of a larger graph). The multipliers of the flows' bounds, the
        slacks' and the soft rows are the QP's (zero after a QP that failed: the next one
        starts cold); the others are passed on."""
        dc, nb = self.dc, self._blocks
        N, nx, nu, ns = self.dims
        nc, o = nb.nc, dc._offsets
        patterns, lin = self._linearised(w, p)
        soft = dc.block_slice("soft_lower")
        stage = _interval_function(nx, nu, nc, ns, nb.nres, patterns).map(N)
        A, B, b, Pc, Qc, rc, Q, S, R, q, r, C, D, c = stage(
            *(lin[k] for k in ("Dx", "Dc", "Du", "defect", "Ex", "Ec", "continuity")),
            *(lin[k] for k in ("JRc", "JRu", "fc", "fu", "fx", "Jsx", "Jsu", "soft")),
        )
        lb_s = ca.reshape(lbg[soft], ns, N)
        ub_s = ca.reshape(ubg[dc.block_slice("soft_upper")], ns, N)
        x0 = -ca.solve(ca.densify(lin["J0"]), lin["g0"])
        wu = w[o["U"][0] : o["U"][1]]
        data = {
            "A": A,
            "B": B,
            "b": b,
            "Q": ca.horzcat(Q, ca.MX(nx, nx)),
            "S": S,
            "R": R,
            "q": ca.horzcat(q, lin["qN"]),
            "r": r,
            "C": C,
            "D": D,
            "lg": lb_s - c,
            "ug": ub_s - c,
            "rho": lin["rho"],
            # a flow fixed by its bounds (a stuck valve, `control.diagnosis`) keeps a box of
            # FIXED_FLOW_WIDTH: an interior point has no interior in a zero-width one
            # (measured: the iteration cap at every sample of a stuck q11 on the top design)
            "lbu": ca.fmin(
                lbx[o["U"][0] : o["U"][1]], ubx[o["U"][0] : o["U"][1]] - FIXED_FLOW_WIDTH
            )
            - wu,
            "ubu": ubx[o["U"][0] : o["U"][1]] - wu,
            "x0": x0,
            "lam0": self.qp_multipliers(lam_x, lam_g),
        }
        du, dx, _, stats, lam = self.qp(*[ca.vec(ca.densify(data[n])) for n in QP_INPUTS])
        dX = ca.reshape(dx, nx, N + 1)
        dU = ca.reshape(du, nu, N)
        expand = _expansion_function(nx, nu, nc, ns).map(N)
        dXC, slacks = expand(Pc, Qc, rc, C, D, c, dX[:, :N], dU, lb_s, ub_s)
        w_new = ca.vertcat(
            w[o["X"][0] : o["X"][1]] + dx,
            w[o["XC"][0] : o["XC"][1]] + ca.vec(dXC),
            wu + du,
            ca.vec(slacks),
        )
        return (w_new, stats, *self.nlp_multipliers(lam, lam_x, lam_g))

    def _multiplier_slices(self) -> tuple[slice, slice, slice, slice]:
        """Where the QP's multipliers sit in the NLP's: the flows' and the slacks' in lam_x,
        the soft rows' lower and upper copies in lam_g."""
        o, dc = self.dc._offsets, self.dc
        return (
            slice(*o["U"]),
            slice(*o["SL"]),
            dc.block_slice("soft_lower"),
            dc.block_slice("soft_upper"),
        )

    def qp_multipliers(self, lam_x, lam_g):
        """The QP's multiplier guess (`ocpqp.INPUTS`' lam0: per stage u ≥ lbu, u ≤ ubu, the
        soft rows' lower sides, upper sides, s ≥ 0) from the NLP's signed multipliers (CasADi:
        negative at a lower bound, positive at an upper one): the soft_lower rows are the
        soft rows' lower sides (G + s ≥ lb), soft_upper their upper sides (G − s ≤ ub)."""
        N, _, nu, ns = self.dims
        su, ss, sl, sh = self._multiplier_slices()
        flows = ca.reshape(lam_x[su], nu, N)
        stage = ca.vertcat(
            ca.fmax(-flows, 0),
            ca.fmax(flows, 0),
            ca.fmax(-ca.reshape(lam_g[sl], ns, N), 0),
            ca.fmax(ca.reshape(lam_g[sh], ns, N), 0),
            ca.fmax(-ca.reshape(lam_x[ss], ns, N), 0),
        )
        return ca.vec(stage)

    def nlp_multipliers(self, lam, lam_x, lam_g) -> tuple:
        """`lam_x`, `lam_g` with the entries of the QP's multipliers `lam` (the inverse of
        `qp_multipliers`)."""
        N, _, nu, ns = self.dims
        su, ss, sl, sh = self._multiplier_slices()
        stage = ca.reshape(lam, ocpqp.multiplier_rows(nu, ns), N)
        edges = [0, nu, 2 * nu, 2 * nu + ns, 2 * nu + 2 * ns, 2 * nu + 3 * ns]
        lo, hi, soft_lo, soft_hi, slack = ca.vertsplit(stage, edges)
        lam_x_new, lam_g_new = ca.MX(lam_x), ca.MX(lam_g)
        lam_x_new[su] = ca.vec(hi - lo)
        lam_x_new[ss] = -ca.vec(slack)
        lam_g_new[sl] = -ca.vec(soft_lo)
        lam_g_new[sh] = ca.vec(soft_hi)
        return lam_x_new, lam_g_new

    def step(self, w, p, lbx, ubx, lbg, ubg, lam_x=0, lam_g=0) -> tuple[ca.DM, dict, tuple]:
        """One real-time iteration from `w` (the shifted plan) with its multipliers (the QP's
        warm start; zeros: a cold start): the new primal, {success, iter_count, status} of
        the QP (status 0: converged) and the new multipliers (lam_x, lam_g)."""
        try:
            w_new, stats, lx, lg = self.function(w, p, lbx, ubx, lbg, ubg, lam_x, lam_g)
        except RuntimeError:  # a QP Function that raises on failure (`reference_qp`)
            return w, {"success": False, "iter_count": -1, "status": -1}, (lam_x, lam_g)
        status = int(stats[0])
        info = {"success": status == 0, "iter_count": int(stats[1]), "status": status}
        return w_new, info, (lx, lg)


def reference_qp(N: int, nx: int, nu: int, ns: int, qpsol: str = "qrqp") -> ca.Function:
    """The stage-wise QP of the module docstring as a CasADi Function of `QP_INPUTS` →
    `QP_OUTPUTS`, solved by a CasADi conic (`qpsol`) on its sparse form: the reference the
    compiled solver is tested against. Its stats are zeros: a solve the conic fails raises
    (in a compiled graph: a non-zero return code). It takes no multiplier guess (lam0 is not
    read) and gives none (lam is zero: the next QP of a chain starts cold)."""
    d = {n: ca.MX.sym(n, size) for n, size in ocpqp.input_sizes(N, nx, nu, ns).items()}

    def blk(name, k, rows, cols):
        return ca.reshape(d[name][k * rows * cols : (k + 1) * rows * cols], rows, cols)

    def vec(name, k, n):
        return d[name][k * n : (k + 1) * n]

    X = [ca.MX.sym(f"x{k}", nx) for k in range(N + 1)]
    U = [ca.MX.sym(f"u{k}", nu) for k in range(N)]
    Sl = [ca.MX.sym(f"s{k}", ns) for k in range(N)]
    cost, g, lbg, ubg = 0, [X[0] - d["x0"]], [ca.MX(nx, 1)], [ca.MX(nx, 1)]
    for k in range(N):
        x, u, s = X[k], U[k], Sl[k]
        cost += 0.5 * ca.bilin(blk("Q", k, nx, nx), x) + ca.dot(u, blk("S", k, nu, nx) @ x)
        cost += 0.5 * ca.bilin(blk("R", k, nu, nu), u) + ca.dot(vec("q", k, nx), x)
        cost += ca.dot(vec("r", k, nu), u) + ca.dot(vec("rho", k, ns), s)
        g.append(X[k + 1] - blk("A", k, nx, nx) @ x - blk("B", k, nx, nu) @ u - vec("b", k, nx))
        lbg.append(ca.MX(nx, 1))
        ubg.append(ca.MX(nx, 1))
        row = blk("C", k, ns, nx) @ x + blk("D", k, ns, nu) @ u
        g += [row + s, row - s]
        lbg += [vec("lg", k, ns), -ca.DM.inf(ns)]
        ubg += [ca.DM.inf(ns), vec("ug", k, ns)]
    cost += 0.5 * ca.bilin(blk("Q", N, nx, nx), X[N]) + ca.dot(vec("q", N, nx), X[N])
    z = ca.vertcat(*X, *U, *Sl)
    gg = ca.vertcat(*g)
    H, grad = ca.hessian(cost, z)
    Jg = ca.jacobian(gg, z)
    zero = ca.MX(z.numel(), 1)
    grad0 = ca.substitute(grad, z, zero)
    g0 = ca.substitute(gg, z, zero)
    lbz = ca.vertcat(-ca.DM.inf(nx * (N + 1)), d["lbu"], ca.DM.zeros(ns * N))
    ubz = ca.vertcat(ca.DM.inf(nx * (N + 1)), d["ubu"], ca.DM.inf(ns * N))
    opts = {"error_on_fail": True}  # a failed solve raises (no status output of its own)
    if qpsol == "qrqp":
        opts.update(print_iter=False, print_header=False, max_iter=2000)
    conic = ca.conic("reference_qp", qpsol, {"h": H.sparsity(), "a": Jg.sparsity()}, opts)
    sol = conic(
        h=H,
        g=grad0,
        a=Jg,
        lba=ca.vertcat(*lbg) - g0,
        uba=ca.vertcat(*ubg) - g0,
        lbx=lbz,
        ubx=ubz,
    )
    zs = sol["x"]
    nX, nU = nx * (N + 1), nu * N
    stats = ca.vertcat(0.0, 0.0, 0.0)
    return ca.Function(
        "reference_ocpqp",
        [d[n] for n in QP_INPUTS],
        [zs[nX : nX + nU], zs[:nX], zs[nX + nU :], stats, ca.MX(d["lam0"].numel(), 1)],
        list(QP_INPUTS),
        list(QP_OUTPUTS),
    )


def unused_bounds(dc: DirectCollocation, lbx: np.ndarray, ubx: np.ndarray) -> list[str]:
    """The primal blocks other than the flows and slacks that have finite bounds (which the
    Riccati iteration would ignore): an empty list is what it takes."""
    o = dc._offsets
    return [
        key
        for key in ("X", "XC")
        if np.isfinite(lbx[o[key][0] : o[key][1]]).any()
        or np.isfinite(ubx[o[key][0] : o[key][1]]).any()
    ]


def riccati_qp(dc: DirectCollocation) -> ca.Function:
    """The stage QP's solver for `dc`: the compiled Riccati interior point
    (`codegen.ocpqp.build_external`, cached per machine); without gcc, with a warning, the
    same QP by CasADi's qrqp on its sparse form (`reference_qp`: the same plan to the
    solvers' tolerance, slower)."""
    if not jit.compiler_available():
        log.warning("no C compiler (gcc): the stage QP is solved by qrqp (slower)")
        return reference_qp(dc.N, dc.nx, dc.nu, dc.n_soft)
    return ocpqp.build_external(dc.N, dc.nx, dc.nu, dc.n_soft)
