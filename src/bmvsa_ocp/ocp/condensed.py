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

The whole step — linearise, condense, QP, expand — is one CasADi Function of (w, p, bounds):
the linearisation and the condensing are JIT-compiled, the QP solver is called inside it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from bmvsa_ocp.ocp import jit
from bmvsa_ocp.ocp.collocation import DirectCollocation

#: dense QP solvers the condensed iteration takes (CasADi conic plugins)
CONDENSED_QPSOLS = ("daqp", "qpoases")
SLACK_MODES = ("point", "row")


class CondensedRti:
    """One condensed SQP real-time iteration on `dc`'s NLP (module docstring).

    `slack_regularisation` is the QP Hessian's entry on every slack (the NLP's is zero: the
    slacks enter linearly); a dense active-set solver needs a positive definite Hessian."""

    def __init__(
        self,
        dc: DirectCollocation,
        qpsol: str = "daqp",
        slacks: str = "point",
        jit_compile: bool = True,
        qp_options: dict | None = None,
        slack_regularisation: float = 1e-6,
    ) -> None:
        if qpsol not in CONDENSED_QPSOLS:
            raise ValueError(f"condensed QP solver: one of {CONDENSED_QPSOLS}, not {qpsol!r}")
        if slacks not in SLACK_MODES:
            raise ValueError(f"slacks must be one of {SLACK_MODES}, got {slacks!r}")
        if dc.residuals is None:
            raise ValueError("the condensed iteration needs a least-squares cost (stage_residuals)")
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
                "the condensed iteration takes a fixed-horizon transcription with soft path rows "
                f"at the boundaries only and no other rows (this one has {names})"
            )
        self.dc, self.qpsol, self.slacks = dc, qpsol, slacks
        self.eps = slack_regularisation
        #: a QP solution violating its rows or bounds by more than this (scaled) is a failure
        self.feasibility_tol = 1e-6
        self._build(jit_compile, qp_options or {})
        self._lam = None  # the last QP's multipliers (x, a): its warm start

    # ------------------------------------------------------------------ build
    def _build(self, jit_compile: bool, qp_options: dict) -> None:
        dc = self.dc
        N, nx, nu, d, ns = dc.N, dc.nx, dc.nu, dc.scheme.degree, dc.n_soft
        nc = nx * d
        W, P, f, g, R = dc.nlp["x"], dc.nlp["p"], dc.nlp["f"], dc.nlp["g"], dc.residuals
        lin = ca.Function(
            "rti_linearise",
            [W, P],
            [g, ca.jacobian(g, W), ca.gradient(f, W), ca.jacobian(R, W)],
        ).expand()
        o = dc._offsets
        X = lambda k: list(range(o["X"][0] + k * nx, o["X"][0] + (k + 1) * nx))  # noqa: E731
        C = lambda k: list(range(o["XC"][0] + k * nc, o["XC"][0] + (k + 1) * nc))  # noqa: E731
        U = lambda k: list(range(o["U"][0] + k * nu, o["U"][0] + (k + 1) * nu))  # noqa: E731
        S = lambda k: list(range(o["SL"][0] + k * ns, o["SL"][0] + (k + 1) * ns))  # noqa: E731

        def rows(block: str, k: int, n: int) -> list[int]:
            start = dc.block_slice(block).start
            return list(range(start + k * n, start + (k + 1) * n))

        nres = R.numel() // N  # residual rows per interval
        # the defects' block in the collocation states, inverted (nx·d square: small, dense;
        # scalar code rather than a linear-solver node, which the compiled code calls slowly)
        Ds = ca.SX.sym("D", nc, nc)
        inverse = ca.Function("collocation_inverse", [Ds], [ca.solve(Ds, ca.SX.eye(nc))])
        w = ca.MX.sym("w", dc.n_var)
        p = ca.MX.sym("p", dc.n_par)
        lbx, ubx = ca.MX.sym("lbx", dc.n_var), ca.MX.sym("ubx", dc.n_var)
        lbg, ubg = ca.MX.sym("lbg", dc._n_g), ca.MX.sym("ubg", dc._n_g)
        gv, J, gf, JR = lin(w, p)
        nU = N * nu

        def pad(M: ca.MX) -> ca.MX:  # columns of the first flows, padded to all nU flows
            return ca.horzcat(M, ca.MX(M.size1(), nU - M.size2())) if M.size2() < nU else M

        # x(0): J_init dX_0 = −g_init (no flow dependence)
        r0 = rows("initial", 0, dc.n_init)
        sx = -ca.solve(J[r0, X(0)], gv[r0])
        Sx = ca.MX(nx, 0)
        Sx_all, sx_all, Sc_all, sc_all = [Sx], [sx], [], []
        Lrows, lrows, grad_u = [], [], gf[o["U"][0] : o["U"][1]]
        Arows, brows = [], []
        for k in range(N):
            rd, rc = rows("defect", k, nc), rows("continuity", k, nx)
            Sxe = ca.horzcat(Sx, ca.MX(nx, nu))  # dX_k does not depend on U_k
            # defects: Dx dX_k + Dc dXC_k + Du dU_k = −defect_k
            Du_e = ca.horzcat(ca.MX(nc, k * nu), ca.densify(J[rd, U(k)]))
            rhs = ca.horzcat(J[rd, X(k)] @ Sxe + Du_e, J[rd, X(k)] @ sx + gv[rd])
            sol = -inverse(ca.densify(J[rd, C(k)])) @ rhs
            Sc, sc = sol[:, : (k + 1) * nu], sol[:, -1]
            # the running cost's residuals of interval k (at its collocation points) and the
            # gradient of f along the condensed directions
            rr = list(range(k * nres, (k + 1) * nres))
            Ur = ca.horzcat(ca.MX(nres, k * nu), ca.densify(JR[rr, U(k)]))
            Lrows.append(pad(JR[rr, C(k)] @ Sc + Ur))
            lrows.append(JR[rr, C(k)] @ sc)
            grad_u = grad_u + pad(Sc).T @ gf[C(k)]
            # continuity: dX_{k+1} = −(c_k + Ex dX_k + Ec dXC_k)
            Sx = -(J[rc, X(k)] @ Sxe + J[rc, C(k)] @ Sc)
            sx = -(gv[rc] + J[rc, X(k)] @ sx + J[rc, C(k)] @ sc)
            grad_u = grad_u + pad(Sx).T @ gf[X(k + 1)]
            # the soft rows at X_{k+1} (with U_k): G(w) + dG = G + A_k dU + b_k
            rs = rows("soft_lower", k, ns)
            Gu = ca.horzcat(ca.MX(ns, k * nu), ca.densify(J[rs, U(k)]))
            Arows.append(pad(J[rs, X(k + 1)] @ Sx + Gu))
            brows.append(gv[rs] - w[S(k)] + J[rs, X(k + 1)] @ sx)
            Sc_all.append(Sc)
            sc_all.append(sc)
            Sx_all.append(Sx)
            sx_all.append(sx)
        L, l0 = ca.vertcat(*Lrows), ca.vertcat(*lrows)
        Huu = 2 * (L.T @ L)
        g_u = grad_u + 2 * L.T @ l0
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
        rho_q = rho if self.slacks == "point" else ca.DM(np.tile(np.eye(ns), (N, 1))).T @ rho
        Hq = ca.blockcat([[Huu, ca.MX(nU, nS)], [ca.MX(nS, nU), self.eps * ca.MX.eye(nS)]])
        Aq = ca.vertcat(ca.horzcat(A, E), ca.horzcat(A, -E))
        inf = ca.DM.inf(N * ns)
        lba = ca.vertcat(lb_s - b, -inf)
        uba = ca.vertcat(inf, ub_s - b)
        wu = w[o["U"][0] : o["U"][1]]
        lbq = ca.vertcat(lbx[o["U"][0] : o["U"][1]] - wu, ca.DM.zeros(nS))
        ubq = ca.vertcat(ubx[o["U"][0] : o["U"][1]] - wu, ca.DM.inf(nS))
        gq = ca.vertcat(g_u, rho_q)
        # the affine map of the dependent variables: [dX; dXC] = Zd dU + zd
        Zd = ca.vertcat(*[pad(M) for M in Sx_all], *[pad(M) for M in Sc_all])
        zd = ca.vertcat(*sx_all, *sc_all)
        opts = jit.jit_options({}) if jit_compile and jit.compiler_available() else {}
        condense = ca.Function(
            "rti_condense",
            [w, p, lbx, ubx, lbg, ubg],
            [ca.densify(Hq), gq, ca.densify(Aq), lba, uba, lbq, ubq, ca.densify(Zd), zd, b],
            opts,
        )
        # expansion: the new primal from dU (the slacks: the least the linearised rows need)
        du, Zs, zs = ca.MX.sym("du", nU), ca.MX.sym("Z", Zd.shape), ca.MX.sym("z", zd.shape)
        As, bs = ca.MX.sym("A", A.shape), ca.MX.sym("b", b.shape)
        G_lin = As @ du + bs
        ndX = o["X"][1] - o["X"][0]
        dXC = Zs @ du + zs
        w_new = ca.vertcat(
            w[o["X"][0] : o["X"][1]] + dXC[:ndX],
            w[o["XC"][0] : o["XC"][1]] + dXC[ndX:],
            wu + du,
            ca.fmax(0, ca.fmax(lb_s - G_lin, G_lin - ub_s)),
        )
        expand = ca.Function("rti_expand", [w, lbg, ubg, du, Zs, zs, As, bs], [w_new], opts)
        nq = nU + nS
        qp_opts = {"error_on_fail": False, "print_time": False}
        if self.qpsol == "qpoases":
            qp_opts.update(printLevel="none", sparse=False, schur=False)
        qp_opts.update(qp_options)
        self.qp = ca.conic(
            "rti_qp",
            self.qpsol,
            {"h": ca.Sparsity.dense(nq, nq), "a": ca.Sparsity.dense(2 * N * ns, nq)},
            qp_opts,
        )
        # one Function: condense (compiled), the QP, expand (compiled); the matrices stay in
        # its work vectors, no Python between the three
        lam_x0, lam_a0 = ca.MX.sym("lam_x0", nq), ca.MX.sym("lam_a0", 2 * N * ns)
        Hn, gn, An, lban, uban, lbqn, ubqn, Zn, zn, bn = condense(w, p, lbx, ubx, lbg, ubg)
        sol = self.qp(
            h=Hn, g=gn, a=An, lba=lban, uba=uban, lbx=lbqn, ubx=ubqn, lam_x0=lam_x0, lam_a0=lam_a0
        )
        An_u = An[: N * ns, :nU]
        w_next = expand(w, lbg, ubg, sol["x"][:nU], Zn, zn, An_u, bn)
        # the QP solver's status is not available from inside a Function: its solution is
        # checked instead (the largest violation of its rows and bounds, scaled units)
        ax = An @ sol["x"]
        violation = ca.mmax(
            ca.vertcat(lban - ax, ax - uban, lbqn - sol["x"], sol["x"] - ubqn, ca.DM(0))
        )
        self._step = ca.Function(
            "rti_step",
            [w, p, lbx, ubx, lbg, ubg, lam_x0, lam_a0],
            [w_next, sol["lam_x"], sol["lam_a"], violation],
        )
        self._condense, self._expand = condense, expand
        self._parts = {"in": [w, p], "Zd": Zd, "Huu": Huu, "A": A, "g_u": g_u, "L": L}
        self.n_qp, self.n_rows = nq, 2 * N * ns
        self.n_flows = nU

    # ------------------------------------------------------------------ solve
    def step(
        self, w: ca.DM, p, lbx: ca.DM, ubx: ca.DM, lbg: ca.DM, ubg: ca.DM, warm: bool = True
    ) -> tuple[ca.DM, dict]:
        """One real-time iteration from `w` (the shifted plan) under these bounds: the new
        primal and {success, qp_violation} of the dense QP's solution. `warm`: the last QP's
        multipliers as its start."""
        if warm and self._lam is not None:
            lam_x, lam_a = self._lam
        else:
            lam_x, lam_a = ca.DM.zeros(self.n_qp), ca.DM.zeros(self.n_rows)
        w_new, lam_x, lam_a, violation = self._step(w, p, lbx, ubx, lbg, ubg, lam_x, lam_a)
        violation = float(violation)
        ok = np.isfinite(violation) and violation < self.feasibility_tol
        self._lam = (lam_x, lam_a) if ok else None
        return w_new, {"success": bool(ok), "qp_violation": violation}
