"""Condensed real-time iteration: one SQP step of `DirectCollocation`'s NLP as a dense QP.

The NLP is the transcription's own (`DirectCollocation.nlp`: W, P, f, g), not a second one.
At the current primal w it is linearised once (Jacobian of g, gradient of f, and the
Gauss-Newton Hessian 2 J_Rᵀ J_R of the least-squares running cost, `DirectCollocation.
residuals`; the constraints' curvature is dropped, so that no convexification is needed).
The equality rows — the initial state, the collocation defects and the continuity — define
the states X and the collocation states XC from the flows U, interval after interval: the
defects of interval k are solved for dXC_k (an nx·d square block), the continuity gives
dX_{k+1}, so that dw_dep = M dU + m with M block lower triangular (condensing). What is left
is a dense QP in the N·nu flows and the slacks of the soft path rows, solved by a dense
active-set solver (DAQP, or qpOASES) through CasADi's `conic`; its solution is expanded back
(the full step, as the default real-time iteration takes it: no line search).

Slacks (`slacks`): "point" keeps the NLP's one slack per soft row and point (its L1 exact
penalty, 240 QP variables at N = 20, 8 soft rows, 4 flows); "row" shares one slack per soft
row over the horizon (an L∞ penalty, 88 variables), weighed N times the per-point weight:
the L1 penalty is exact when its weight exceeds every point's multiplier |λ_k|, the L∞ one
when it exceeds Σ_k |λ_k| ≤ N max_k |λ_k|, so weight N ρ keeps exactness wherever the L1
penalty had it. The expanded per-point slacks are the least ones the linearised rows need.

The step is three calls: linearise and condense (one JIT-compiled Function of w, p and the
bounds), the dense QP (the solver keeps its memory between steps: qpOASES hot-starts from the
last active set), expand (JIT-compiled).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from bmvsa_ocp.ocp import jit
from bmvsa_ocp.ocp.collocation import DirectCollocation

#: dense QP solvers the condensed iteration takes (CasADi conic plugins)
#: ("daqp+qpoases": DAQP, and qpOASES for the QPs DAQP does not solve)
CONDENSED_QPSOLS = ("daqp", "qpoases", "daqp+qpoases")
SLACK_MODES = ("point", "row")


def check_layout(dc: DirectCollocation, what: str) -> None:
    """Raise ValueError (naming `what`) for a transcription a Gauss-Newton condensing cannot
    take: one needs a least-squares cost, a fixed horizon, and no rows but the initial state,
    the defects, the continuity and the soft path rows at the boundaries."""
    if dc.residuals is None:
        raise ValueError(f"{what} needs a least-squares cost (stage_residuals)")
    names = [b.name for b in dc.constraint_layout()]
    if (
        names != ["initial", "defect", "continuity", "path", "soft_lower", "soft_upper"]
        or dc.n_hard
        or dc.n_int
        or dc.free_initial
        or dc.stagewise
        or dc.structure.free_time
    ):
        raise ValueError(
            f"{what} takes a fixed-horizon transcription with soft path rows at the "
            f"boundaries only and no other rows (this one has {names})"
        )


def _with_cse(function: ca.Function) -> ca.Function:
    """The SX Function `function` rebuilt with CasADi's common-subexpression elimination."""
    args = function.sx_in()
    return ca.Function(
        function.name(),
        args,
        function(*args) if function.n_out() > 1 else [function(*args)],
        function.name_in(),
        function.name_out(),
        {"cse": True},
    )


class NlpBlocks:
    """The blocks of `dc`'s NLP that a condensing reads, interval by interval: index helpers
    (`X(k)`, `C(k)`, `U(k)`, `S(k)`: the primal entries of node k's state, interval k's
    collocation states, flows and slacks; `rows(block, k, n)`: the rows of block's k-th
    group of n), the linearisation (constraint values and Jacobian, gradient of f, Jacobian of
    the least-squares residuals) and the per-interval gathering of Jacobian blocks."""

    def __init__(self, dc: DirectCollocation) -> None:
        self.dc = dc
        nx, nu, ns = dc.nx, dc.nu, dc.n_soft
        self.nc = nc = nx * dc.scheme.degree
        o = dc._offsets
        self.X = lambda k: list(range(o["X"][0] + k * nx, o["X"][0] + (k + 1) * nx))
        self.C = lambda k: list(range(o["XC"][0] + k * nc, o["XC"][0] + (k + 1) * nc))
        self.U = lambda k: list(range(o["U"][0] + k * nu, o["U"][0] + (k + 1) * nu))
        self.S = lambda k: list(range(o["SL"][0] + k * ns, o["SL"][0] + (k + 1) * ns))
        W, P, f, g, R = dc.nlp["x"], dc.nlp["p"], dc.nlp["f"], dc.nlp["g"], dc.residuals
        self.nres = R.numel() // dc.N
        # the rows the condensings read: all but the soft rows' upper copies (the last block,
        # `check_layout`; their Jacobian is the lower copies', only their bounds are read)
        g = g[: dc.block_slice("soft_upper").start]
        expanded = ca.Function(
            "rti_linearise",
            [W, P],
            [g, ca.jacobian(g, W), ca.gradient(f, W), ca.jacobian(R, W)],
        ).expand()
        #: with common subexpressions merged (measured: 42 000 → 27 000 SX instructions, the
        #: same values bit for bit; its C is the largest function of the compiled step)
        self._lin = _with_cse(expanded)
        rd = lambda k: self.rows("defect", k, nc)  # noqa: E731
        rc = lambda k: self.rows("continuity", k, nx)  # noqa: E731
        self.residual_rows = lambda k: list(range(k * self.nres, (k + 1) * self.nres))
        rr = self.residual_rows
        #: (matrix, rows, columns) of the per-interval condensing: the defects in X_k, XC_k,
        #: U_k, the continuity in X_k, XC_k, the residuals in XC_k, U_k ("J" or "JR")
        self.interval_pairs = [
            ("J", rd, self.X),
            ("J", rd, self.C),
            ("J", rd, self.U),
            ("J", rc, self.X),
            ("J", rc, self.C),
            ("JR", rr, self.C),
            ("JR", rr, self.U),
        ]

    def rows(self, block: str, k: int, n: int) -> list[int]:
        """The constraint rows of `block`'s k-th group of `n` rows."""
        start = self.dc.block_slice(block).start
        return list(range(start + k * n, start + (k + 1) * n))

    def soft_rows(self, k: int) -> list[int]:
        """The soft rows (their lower copies, G + s ≥ lb) at node k + 1: interval k's."""
        return self.rows("soft_lower", k, self.dc.n_soft)

    def linearise(self, w, p) -> tuple:
        """(g, ∂g/∂w, ∇f, ∂R/∂w) at (w, p), g without the soft_upper rows."""
        return self._lin(w, p)

    def gather(self, J, JR, pairs) -> tuple[list[ca.Sparsity], list]:
        """The blocks of every interval side by side, per (matrix, rows, columns) of `pairs`,
        with their sparsity (the same in every interval, so that a mapped per-interval
        function's scalar code skips the zeros; densified where intervals differ)."""
        patterns, stacked = [], []
        for which, row, col in pairs:
            M = J if which == "J" else JR
            parts = [M[row(k), col(k)] for k in range(self.dc.N)]
            sp = parts[0].sparsity()
            if any(q.sparsity() != sp for q in parts):
                sp = ca.Sparsity.dense(*sp.shape)
                parts = [ca.densify(q) for q in parts]
            patterns.append(sp)
            stacked.append(ca.horzcat(*parts))
        return patterns, stacked


class CondensedRti:
    """One condensed SQP real-time iteration on `dc`'s NLP (module docstring).

    `qp_options`: per QP solver's name, its conic options. `slack_regularisation` is the QP
    Hessian's entry on every slack (the NLP's is zero: the slacks enter linearly); a dense
    active-set solver needs a positive definite Hessian."""

    def __init__(
        self,
        dc: DirectCollocation,
        qpsol: str = "daqp",
        slacks: str = "row",
        jit_compile: bool = True,
        qp_options: dict | None = None,
        slack_regularisation: float = 1e-6,
    ) -> None:
        if qpsol not in CONDENSED_QPSOLS:
            raise ValueError(f"condensed QP solver: one of {CONDENSED_QPSOLS}, not {qpsol!r}")
        if slacks not in SLACK_MODES:
            raise ValueError(f"slacks must be one of {SLACK_MODES}, got {slacks!r}")
        check_layout(dc, "the condensed iteration")
        self.dc, self.qpsol, self.slacks = dc, qpsol, slacks
        self.eps = slack_regularisation
        self._build(jit_compile, qp_options or {})
        self._lam = None  # the last QP's multipliers (x, a): its warm start

    # ------------------------------------------------------------------ build
    def _build(self, jit_compile: bool, qp_options: dict) -> None:
        dc = self.dc
        N, nx, nu, d, ns = dc.N, dc.nx, dc.nu, dc.scheme.degree, dc.n_soft
        nc = nx * d
        nb = NlpBlocks(dc)
        X, U, S, rows = nb.X, nb.U, nb.S, nb.rows
        o = dc._offsets
        nU = N * nu

        def pad(M: ca.MX) -> ca.MX:  # columns of the first flows, padded to all nU flows
            return ca.horzcat(M, ca.MX(M.size1(), nU - M.size2())) if M.size2() < nU else M

        w = ca.MX.sym("w", dc.n_var)
        p = ca.MX.sym("p", dc.n_par)
        lbx, ubx = ca.MX.sym("lbx", dc.n_var), ca.MX.sym("ubx", dc.n_var)
        lbg, ubg = ca.MX.sym("lbg", dc._n_g), ca.MX.sym("ubg", dc._n_g)
        gv, J, gf, JR = nb.linearise(w, p)
        nres = nb.nres
        patterns, stacked = nb.gather(J, JR, nb.interval_pairs)
        stage = self._stage_function(nx, nu, nc, nres, patterns).map(N)
        Dx_, Dc_, Du_, Ex_, Ec_, Jc_, Ju_ = stacked
        per_interval = stage(
            Dx_,
            Dc_,
            Du_,
            ca.reshape(gv[dc.block_slice("defect")], nc, N),
            Ex_,
            Ec_,
            ca.reshape(gv[dc.block_slice("continuity")], nx, N),
            Jc_,
            Ju_,
            ca.reshape(gf[o["XC"][0] : o["XC"][1]], nc, N),
            ca.reshape(gf[o["U"][0] : o["U"][1]], nu, N),
        )
        Phi, Gam, phi, Pc, Qc, rcol, Q, Sm, Rm, Ge, Fe = (
            ca.horzsplit(M, M.size2() // N) for M in per_interval
        )
        # x(0): J_init dX_0 = −g_init (no flow dependence)
        r0 = rows("initial", 0, dc.n_init)
        sx = [-ca.solve(ca.densify(J[r0, X(0)]), gv[r0])]
        Sx = [ca.MX(nx, 0)]
        Arows, brows = [], []
        for k in range(N):  # forward: dX_{k+1} = Φ_k dX_k + Γ_k dU_k + φ_k
            Sx.append(ca.horzcat(Phi[k] @ Sx[k], Gam[k]))
            sx.append(Phi[k] @ sx[k] + phi[k])
            # the soft rows at X_{k+1} (with U_k): G(w) + dG = A_k dU + b_k + the slack
            rs = nb.soft_rows(k)
            Gu = ca.horzcat(ca.MX(ns, k * nu), ca.densify(J[rs, U(k)]))
            Arows.append(pad(J[rs, X(k + 1)] @ Sx[k + 1] + Gu))
            brows.append(gv[rs] - w[S(k)] + J[rs, X(k + 1)] @ sx[k + 1])
        # backward: the condensed Gauss-Newton Hessian 2 LᵀL, block row by block row, from
        # the cost-to-go W_k = Q_k + Φ_kᵀ W_{k+1} Φ_k, and the gradient by the adjoint μ
        W_ = ca.MX(nx, nx)
        mu = gf[X(N)]
        lower, diag, grad = [None] * N, [None] * N, [None] * N
        for i in reversed(range(N)):
            diag[i] = 2 * (Rm[i] + Gam[i].T @ W_ @ Gam[i])
            K = 2 * (Sm[i] + Gam[i].T @ W_ @ Phi[i])
            lower[i] = ca.horzcat(K @ Sx[i], ca.MX(nu, nU - i * nu))
            grad[i] = Fe[i] + 2 * (Sm[i] @ sx[i]) + Gam[i].T @ mu
            mu = gf[X(i)] + Ge[i] + 2 * (Q[i] @ sx[i]) + Phi[i].T @ mu
            W_ = Q[i] + Phi[i].T @ W_ @ Phi[i]
        Ls = ca.vertcat(*lower)
        Huu = Ls + Ls.T + ca.diagcat(*diag)
        g_u = ca.vertcat(*grad)
        A, b = ca.vertcat(*Arows), ca.vertcat(*brows)  # (N ns) × nU, G_lin = A dU + b
        lb_s = lbg[dc.block_slice("soft_lower")]
        ub_s = ubg[dc.block_slice("soft_upper")]
        rho = gf[o["SL"][0] : o["SL"][1]]  # the slacks' penalty per point (exact)
        nS = N * ns if self.slacks == "point" else ns
        E = (
            ca.DM.eye(N * ns)
            if self.slacks == "point"
            else ca.DM(np.tile(np.eye(ns), (N, 1)))  # row r of every point shares slack r
        )
        rho_q = rho if self.slacks == "point" else E.T @ rho
        Hq = ca.blockcat([[Huu, ca.MX(nU, nS)], [ca.MX(nS, nU), self.eps * ca.MX.eye(nS)]])
        Aq = ca.vertcat(ca.horzcat(A, E), ca.horzcat(A, -E))
        inf = ca.DM.inf(N * ns)
        lba = ca.vertcat(lb_s - b, -inf)
        uba = ca.vertcat(inf, ub_s - b)
        wu = w[o["U"][0] : o["U"][1]]
        lbq = ca.vertcat(lbx[o["U"][0] : o["U"][1]] - wu, ca.DM.zeros(nS))
        ubq = ca.vertcat(ubx[o["U"][0] : o["U"][1]] - wu, ca.DM.inf(nS))
        gq = ca.vertcat(g_u, rho_q)
        # what the expansion needs: the per-interval affine maps, A and b
        maps = [ca.horzcat(*M) for M in (Phi, Gam, phi, Pc, Qc, rcol)]
        opts = jit.jit_options({}) if jit_compile and jit.compiler_available() else {}
        qp_data = [ca.densify(Hq), gq, ca.densify(Aq), lba, uba, lbq, ubq]
        condense = ca.Function(
            "rti_condense", [w, p, lbx, ubx, lbg, ubg], [*qp_data, sx[0], *maps, A, b], opts
        )
        # expansion: the new primal from the QP's solution, forward through the affine maps
        # (the slacks: the least the linearised rows need)
        xq = ca.MX.sym("xq", nU + nS)
        sym = [ca.MX.sym(f"m{i}", M.sparsity()) for i, M in enumerate(maps)]
        x0s, As, bs = ca.MX.sym("x0", nx), ca.MX.sym("A", A.shape), ca.MX.sym("b", b.shape)
        Phis, Gams, phis, Pcs, Qcs, rcs = (ca.horzsplit(M, M.size2() // N) for M in sym)
        du = xq[:nU]
        xs, xcs = [x0s], []
        for k in range(N):
            uk = du[k * nu : (k + 1) * nu]
            xcs.append(Pcs[k] @ xs[k] + Qcs[k] @ uk + rcs[k])
            xs.append(Phis[k] @ xs[k] + Gams[k] @ uk + phis[k])
        G_lin = As @ du + bs
        w_new = ca.vertcat(
            w[o["X"][0] : o["X"][1]] + ca.vertcat(*xs),
            w[o["XC"][0] : o["XC"][1]] + ca.vertcat(*xcs),
            wu + du,
            ca.fmax(0, ca.fmax(lb_s - G_lin, G_lin - ub_s)),
        )
        expand = ca.Function("rti_expand", [w, lbg, ubg, xq, x0s, *sym, As, bs], [w_new], opts)
        nq = nU + nS
        self.qps = []
        for name in self.qpsol.split("+"):
            qp_opts = {"error_on_fail": False, "print_time": False}
            if name == "qpoases":
                qp_opts.update(printLevel="none", sparse=False, schur=False)
            qp_opts.update(qp_options.get(name, {}))
            shape = {"h": ca.Sparsity.dense(nq, nq), "a": ca.Sparsity.dense(2 * N * ns, nq)}
            self.qps.append(ca.conic(f"rti_qp_{name}", name, shape, qp_opts))
        self.qp = self.qps[0]
        # the three are called from Python, not composed into one Function: called inside a
        # Function, the QP solver gets a fresh memory at every call (measured: +0.9 ms a step,
        # qpOASES without its hot start, and no stats); called directly, qpOASES hot-starts
        # from the last QP's active set and reports its iterations
        self._condense, self._expand = condense, expand
        self.n_qp, self.n_rows = nq, 2 * N * ns
        self.n_flows = nU

    @staticmethod
    def _stage_function(
        nx: int, nu: int, nc: int, nres: int, patterns: list[ca.Sparsity]
    ) -> ca.Function:
        """Interval k's collocation states eliminated (SX, mapped over the intervals): from
        the blocks of the defects (Dx, Dc, Du, value d), of the continuity (Ex, Ec, value c),
        of the residuals' Jacobian (in XC and U) and of the gradient of f (in XC and U),

        dXC_k = Pc dX_k + Qc dU_k + rc,   dX_{k+1} = Φ dX_k + Γ dU_k + φ,

        and the interval's Gauss-Newton terms in (dX_k, dU_k): residual change G dX + F dU +
        e, as Q = GᵀG, S = FᵀG, R = FᵀF, and the linear terms Pcᵀ∇_XC f + 2 Gᵀe and ∇_U f +
        Qcᵀ∇_XC f + 2 Fᵀe. `patterns`: the sparsity of Dx, Dc, Du, Ex, Ec, JRc, JRu."""
        names = ("Dx", "Dc", "Du", "Ex", "Ec", "JRc", "JRu")
        Dx, Dc, Du, Ex, Ec, Jc, Ju = (
            ca.SX.sym(n, sp) for n, sp in zip(names, patterns, strict=True)
        )
        dd, cc = ca.SX.sym("d", nc), ca.SX.sym("c", nx)
        fc, fu = ca.SX.sym("fc", nc), ca.SX.sym("fu", nu)
        sol = -ca.solve(Dc, ca.horzcat(Dx, Du, dd))
        Pc, Qc, rc = sol[:, :nx], sol[:, nx : nx + nu], sol[:, -1]
        Phi, Gam, phi = -(Ex + Ec @ Pc), -(Ec @ Qc), -(cc + Ec @ rc)
        G, F, e = Jc @ Pc, Jc @ Qc + Ju, Jc @ rc
        return ca.Function(
            "interval_condensing",
            [Dx, Dc, Du, dd, Ex, Ec, cc, Jc, Ju, fc, fu],
            [
                *(ca.densify(M) for M in (Phi, Gam, phi, Pc, Qc, rc)),
                G.T @ G,
                F.T @ G,
                F.T @ F,
                Pc.T @ fc + 2 * G.T @ e,
                fu + Qc.T @ fc + 2 * F.T @ e,
            ],
        )

    # ------------------------------------------------------------------ solve
    def step(
        self, w: ca.DM, p, lbx: ca.DM, ubx: ca.DM, lbg: ca.DM, ubg: ca.DM, warm: bool = True
    ) -> tuple[ca.DM, dict]:
        """One real-time iteration from `w` (the shifted plan) under these bounds: the new
        primal and {success, iter_count, solver} of the dense QP (the solver's status; solver:
        which of `qpsol`'s solved it). `warm`: the
        last QP's multipliers as its start."""
        out = self._condense(w, p, lbx, ubx, lbg, ubg)
        qp_data, maps = out[:7], out[7:]
        args = dict(zip(("h", "g", "a", "lba", "uba", "lbx", "ubx"), qp_data, strict=True))
        if warm and self._lam is not None:
            args["lam_x0"], args["lam_a0"] = self._lam
        sol, stats, ok, solver = None, {}, False, -1
        for tried, qp in enumerate(self.qps):  # the next solver only for a QP the last failed
            try:
                sol = qp(**args)
            except RuntimeError:  # qpOASES raises on its failures whatever error_on_fail says
                continue
            stats = qp.stats()
            ok = bool(stats.get("success", False))
            solver = tried
            if ok:
                break
        if sol is None:
            self._lam = None
            return w, {"success": False, "iter_count": -1, "solver": -1}
        w_new = self._expand(w, lbg, ubg, sol["x"], *maps)
        self._lam = (sol["lam_x"], sol["lam_a"]) if ok else None
        iters = int(stats.get("iter_count", -1))
        return w_new, {"success": ok, "iter_count": iters, "solver": solver}
