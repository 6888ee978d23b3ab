"""Mesh refinement: where the re-simulation disagrees, split the intervals that make the error
and solve again, warm-started, until the solution verifies (`transcription.refine`).

One round, from a solution whose whole-trajectory re-simulation error ratio ρ (the largest
error over its tolerance, `verify.resimulation_ratio`; verified: ρ ≤ 1) exceeds the target
`tolerance` (a factor on the re-simulation tolerances, ≤ 1):

1. The error of every interval alone, over the tolerances: e_k, the larger of two. The
   table's (`verify.interval_errors`): interval k integrated from row k under its flow, its
   end compared with row k+1. And the one along the true trajectory (`truth_errors`): the
   collocation equations of interval k solved from the re-simulated state at t_k, against
   RK4 from there — where a coarse interval follows a fine one, the table has already lost
   the oscillation the coarse mesh damps (the joint rings on), and only this one sees it
   (without it, a loaded move on 30 Radau-2 intervals moved its error one step further in
   every round and stayed ~20 times its tolerance). A whole-trajectory re-simulation
   accumulates these (ρ ≈ 0.7 Σ e_k measured); κ = ρ / Σ e_k of this round calibrates it.
2. Splitting interval k into n_k equal parts divides its error by about n_k^(q−1) (the local
   error of one part falls as h^q, and n_k parts add up): the counts that minimise Σ n_k with
   κ Σ e_k n_k^(1−q) ≤ `SAFETY` · tolerance are n_k ∝ e_k^(1/q) (`split_counts`), at most
   `MAX_SPLIT` per interval and round, and only as many intervals as
   `transcription.max_variables` allows; then graded (neighbours within a factor
   `GRADING`) and rounded up to a multiple of `build_quantum` (meshes of about the same size
   share a build). Intervals whose error is small keep their length; none is merged. One
   round multiplies the intervals by at most `MAX_GROWTH`.
3. The order q: d + 1 in the first round (Radau degree d is of order 2d − 1, but while the
   mesh does not resolve the joint's fast mode — ω ≈ 250 rad/s against intervals of 10 ms —
   the error falls more slowly: measured 2 to 3.5 on the move), then the one measured on the
   intervals just split (`measured_order`), between 1.5 and the scheme's local order.
4. The refined problem is solved on a transcription built for the new N with a variable mesh
   (`DirectCollocation(mesh="variable")`, shared by every mesh of that N), warm-started from
   the previous solution's collocation polynomials evaluated on the new grid
   (`interpolate`); if that start fails, from the forward guess on the new grid.
5. The new solution is evaluated like any other (table, limits, re-simulation, status).

Rounds stop when ρ ≤ tolerance, after `max_rounds`, at the size guard, or when a solve fails
or a limit is exceeded (that is then the case's status: a failed refinement is reported
failed, never exported as valid). The record (`RefinementRecord.as_dict`, metadata.json's
`refinement`) has every round's intervals, where it refined (times), its errors and solve.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from bmvsa_ocp.verify import interval_errors, resimulate, resimulation_ratio, state_tolerances

if TYPE_CHECKING:  # pragma: no cover
    from bmvsa_ocp.ocp.collocation import CollocationScheme, CollocationSolution
    from bmvsa_ocp.ocp.result import OcpResult

#: The refined mesh aims at `SAFETY` times the target: the error model is an estimate.
SAFETY = 0.5
#: Most parts one interval is split into in one round.
MAX_SPLIT = 16
#: Longest ratio of neighbouring intervals' lengths a refined mesh keeps (`graded`).
GRADING = 2.0
#: Most intervals one round may multiply the mesh by: each round's build and solve stay a
#: bounded step (implicit Euler, degree 1, on a loaded move asked for 40 → 512 → 6144 →
#: 73728 intervals, ten minutes; further rounds are cheaper than one overshoot).
MAX_GROWTH = 8
#: IPOPT options of a refined mesh's solver, started from the previous solution interpolated:
#: a small barrier parameter and no push away from the bounds, so that the start (near the
#: optimum, with active limits) is kept (with the defaults, μ = 0.1 pushed a loaded move's
#: start from T = 1.52 s to 13.8 s and IPOPT did not come back in 1000 iterations; with these
#: it converged in 4; measured warm starts took 4 to 70 iterations, so at most 300 before the
#: fallback). The forward-guess fallback uses a solver with the file's options.
WARM_START_IPOPT = {"mu_init": 1e-5, "bound_push": 1e-8, "bound_frac": 1e-8, "max_iter": 300}
#: Statuses whose table may be refined: the re-simulation is what is wrong (`unverified`), or
#: it is within the verdict's tolerance but not within `refine.tolerance` (valid statuses).
REFINABLE = ("unverified", "optimal", "target_missed")


class RefineSettings(BaseModel):
    """`transcription.refine`: mesh refinement when the re-simulation disagrees."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    max_rounds: int = Field(
        3,
        ge=0,
        le=10,
        description="refinement rounds at most (re-solves on a finer mesh); 0: off, a "
        "solution that does not re-simulate stays `unverified`",
    )
    tolerance: float = Field(
        1.0,
        gt=0,
        description="refine until every re-simulation error is within this factor of its "
        "tolerance (1: until it verifies; 0.5: with a margin of two); at most 1",
    )

    @field_validator("tolerance")
    @classmethod
    def _verifies(cls, v: float) -> float:
        if v > 1:
            raise ValueError(
                "expected a factor in (0, 1] on the re-simulation tolerances: above 1 a "
                "refined solution could still fail the re-simulation check"
            )
        return v


# --------------------------------------------------------------------------- the mesh
def local_order(scheme: CollocationScheme) -> float:
    """The scheme's asymptotic order of the error of one interval's end value in h: 2d for
    Radau (order 2d − 1), 2d + 1 for Legendre (order 2d)."""
    d = scheme.degree
    return float(2 * d if scheme.points == "radau" else 2 * d + 1)


def first_order(scheme: CollocationScheme) -> float:
    """The order assumed in the first round: d + 1 (module docstring, point 3)."""
    return float(min(scheme.degree + 1, local_order(scheme)))


def split_counts(
    errors: np.ndarray,
    order: float,
    target: float,
    cap: int = MAX_SPLIT,
    max_total: int | None = None,
) -> tuple[np.ndarray, bool]:
    """Parts n_k ≥ 1 to split each interval into: the fewest in total with
    Σ e_k n_k^(1−q) ≤ `target` (n_k ∝ e_k^(1/q), rounded up), each at most `cap`, the total at
    most `max_total`. Returns the counts and whether `max_total` limited them."""
    e = np.maximum(np.asarray(errors, dtype=float), 0.0)
    ones = np.ones(e.size, dtype=int)
    if e.size == 0 or e.max() <= 0:
        return ones, False
    q = float(order)

    def counts(c: float) -> np.ndarray:
        return np.clip(np.ceil((e / c) ** (1.0 / q) - 1e-9), 1, cap).astype(int)

    def predicted(c: float) -> float:
        return float(np.sum(e * counts(c) ** (1.0 - q)))

    # c from e_max (nothing split) down to where the worst interval reaches the cap; below
    # that only intervals with small errors would be split further
    lo, hi = np.log(e.max() / cap**q), np.log(e.max())
    if predicted(np.exp(lo)) > target:
        c = np.exp(lo)  # this round cannot reach the target: as far as the cap allows
    else:
        for _ in range(60):  # the largest c (fewest intervals) that meets the target
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if predicted(np.exp(mid)) <= target else (lo, mid)
        c = np.exp(lo)
    n = counts(c)
    if max_total is not None and n.sum() > max_total:
        lo, hi = np.log(c), np.log(e.max()) + 1.0
        for _ in range(60):  # the smallest c (most intervals) within max_total
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if counts(np.exp(mid)).sum() > max_total else (lo, mid)
        return counts(np.exp(hi)), True
    return n, False


def graded(fractions: np.ndarray, counts: np.ndarray, ratio: float = GRADING) -> np.ndarray:
    """`counts` raised until no part is more than `ratio` times as long as a part of a
    neighbouring interval: the mesh coarsens gradually away from where it was refined."""
    f, n = np.asarray(fractions, dtype=float), np.array(counts, dtype=int)
    for _ in range(4 * n.size):  # sweeps; each raises counts only, so it ends
        length = f / n
        need = n.copy()
        for a, b in ((slice(None, -1), slice(1, None)), (slice(1, None), slice(None, -1))):
            limit = ratio * length[b]  # interval a against its neighbour b
            need[a] = np.maximum(need[a], np.ceil(f[a] / limit - 1e-9).astype(int))
        too_long = need > n
        if not np.any(too_long):
            return n
        n = need
    return n


def build_quantum(intervals: int) -> int:
    """The step of the interval counts a refined mesh is rounded up to: a power of two near
    N/16 (N = 1037 becomes 1152), so that cases of a batch whose meshes come out about the
    same size share one built transcription (a build of ~1000 intervals takes seconds, more
    than its solve) for at most 1/8 more intervals."""
    return int(2 ** max(0, int(np.floor(np.log2(max(intervals, 1) / 8)))))


def rounded(
    fractions: np.ndarray,
    counts: np.ndarray,
    errors: np.ndarray,
    order: float,
    max_total: int | None = None,
) -> np.ndarray:
    """`counts`, graded (`graded`), with parts added where the predicted error per part
    e_k n_k^(−q) is largest until the total is a multiple of `build_quantum` (or
    `max_total`)."""
    n = graded(fractions, counts)
    e = np.maximum(np.asarray(errors, dtype=float), 0.0)
    for _ in range(8):
        quantum = build_quantum(int(n.sum()))
        target = int(np.ceil(n.sum() / quantum) * quantum)
        if max_total is not None:
            target = min(target, max_total)
        if n.sum() >= target:
            return n
        for _ in range(target - int(n.sum())):
            n[int(np.argmax(e * n ** (-float(order))))] += 1
        n = graded(fractions, n)
    return n


@dataclass(frozen=True)
class Subdivision:
    """A mesh split: the new fractions of T, and for every new interval its parent on the old
    mesh and where in the parent it lies (s0, s1 on the parent's unit interval)."""

    fractions: np.ndarray
    parent: np.ndarray
    s0: np.ndarray
    s1: np.ndarray


def subdivide(fractions: np.ndarray, counts: np.ndarray) -> Subdivision:
    """Each old interval k split into counts[k] equal parts."""
    f, n = np.asarray(fractions, dtype=float), np.asarray(counts, dtype=int)
    parent = np.repeat(np.arange(f.size), n)
    first = np.repeat(np.cumsum(n) - n, n)
    j = np.arange(parent.size) - first  # index of the part within its parent
    s0, s1 = j / n[parent], (j + 1) / n[parent]
    new = f[parent] / n[parent]
    return Subdivision(new / new.sum(), parent, s0, s1)


def interpolate(sol: CollocationSolution, dc, sub: Subdivision) -> np.ndarray:
    """A primal start on the refined transcription `dc`: the previous solution's collocation
    polynomials (through its boundary and collocation states) evaluated at the new boundaries
    and collocation points, its inputs held on the parts of each interval, its horizon and
    design (slacks 0)."""
    old = sol._dc.scheme
    X, XC, U = sol.states, sol.colloc_states, sol.inputs
    pts = np.concatenate([X[:, :-1, None], XC], axis=2)  # nx × N × (d+1): [X_k, XC_k1..d]
    tau = dc.scheme.tau[1:]
    width = (sub.s1 - sub.s0)[:, None]
    where = np.concatenate([sub.s0[:, None], sub.s0[:, None] + width * tau[None, :]], axis=1)
    M, d = where.shape[0], tau.size
    basis = old.basis(where.ravel()).reshape(M, d + 1, old.degree + 1)  # new pt × old basis
    vals = np.einsum("xmr,mjr->xmj", pts[:, sub.parent, :], basis)  # nx × M × (1 + d)
    states_b = np.concatenate([vals[:, :, 0], X[:, -1:]], axis=1)
    states_c = vals[:, :, 1:]
    inputs = U[:, sub.parent]
    design = sol.design if dc.nz else None
    return dc.pack_guess(states_b, states_c, inputs, sol.duration, design)


def measured_order(
    errors: np.ndarray, counts: np.ndarray, new_errors: np.ndarray, bounds: tuple[float, float]
) -> float | None:
    """q from a round: on every split interval, e_k / Σ (its parts' errors) = n_k^(q−1); the
    median over the intervals whose error was well resolved, clipped to `bounds`; None if no
    interval tells."""
    n = np.asarray(counts, dtype=int)
    parent = np.repeat(np.arange(n.size), n)
    children = np.bincount(parent, weights=np.asarray(new_errors, dtype=float), minlength=n.size)
    e = np.asarray(errors, dtype=float)
    use = (n > 1) & (children > 0) & (e > 1e-3 * max(e.max(), 1e-300))
    if not np.any(use):
        return None
    q = 1.0 + np.log(e[use] / children[use]) / np.log(n[use])
    return float(np.clip(np.median(q), *bounds))


# -------------------------------------------------------------------------- the loop
@dataclass
class RefinementRecord:
    """What mesh refinement did for one case (metadata.json's `refinement`)."""

    max_rounds: int
    tolerance: float
    rounds: list[dict] = field(default_factory=list)
    outcome: str = "not_needed"
    note: str = ""

    def as_dict(self) -> dict:
        """The record as metadata.json writes it (docs/outputs.md#mesh-refinement)."""
        last = self.rounds[-1] if self.rounds else {}
        return {
            "max_rounds": self.max_rounds,
            "tolerance": self.tolerance,
            "rounds": len(self.rounds) - 1,
            "outcome": self.outcome,
            "note": self.note,
            "intervals": [r["intervals"] for r in self.rounds],
            "final": {
                "intervals": last.get("intervals"),
                "status": last.get("status"),
                "resim_error_ratio": last.get("resim_error_ratio"),
                "resim_errors": last.get("resim_errors"),
                "verified": last.get("status") in REFINABLE  # solved, limits held
                and last.get("resim_error_ratio", np.inf) <= 1.0,
            },
            "solve_time_total": float(sum(r["solve_time"] for r in self.rounds)),
            "history": self.rounds,
        }


def _round_entry(index: int, result: OcpResult, ratio: float, local: np.ndarray) -> dict:
    sol = result.solution
    return {
        "round": index,
        "intervals": int(len(result.table["t"]) - 1),
        "status": result.status,
        "resim_error_ratio": float(ratio),
        "resim_errors": dict(result.resim_errors),
        "interval_error_max": float(local.max()) if local.size else None,
        "interval_error_sum": float(local.sum()) if local.size else None,
        "worst_interval_time": float(result.table["t"][int(np.argmax(local))])
        if local.size
        else None,
        "solve_time": float(sol.wall_time),
        "iterations": int(sol.iterations),
        "solver_status": sol.status,
    }


def refined_spans(times: np.ndarray, counts: np.ndarray) -> list[dict]:
    """The runs of neighbouring split intervals: from, to [s], intervals before and after."""
    spans, k, n = [], 0, np.asarray(counts, dtype=int)
    while k < n.size:
        if n[k] == 1:
            k += 1
            continue
        j = k
        while j + 1 < n.size and n[j + 1] > 1:
            j += 1
        spans.append(
            {
                "from": float(times[k]),
                "to": float(times[j + 1]),
                "intervals_before": int(j + 1 - k),
                "intervals_after": int(n[k : j + 1].sum()),
            }
        )
        k = j + 1
    return spans


def _ratio(result: OcpResult) -> float:
    return resimulation_ratio(result.resim_errors, result.ocp.params, result.tolerances)


def _collocation_step(dc) -> ca.Function:
    """(x_k, XC guess, u_k, h_k, D at the collocation samples, p) -> the end of interval k as
    the collocation equations give it from x_k (Newton on the defects), mapped over N."""
    if getattr(dc, "_refine_step", None) is None:
        nx, nu, nd, npar, d = dc.nx, dc.nu, dc.nd, dc.np, dc.scheme.degree
        stage = dc._stage_function()
        x0, xc = ca.SX.sym("x0", nx), ca.SX.sym("xc", nx * d)
        u, h = ca.SX.sym("u", nu), ca.SX.sym("h")
        D, p = ca.SX.sym("D", nd * d), ca.SX.sym("p", npar)
        Xc, Dm = ca.reshape(xc, nx, d), ca.reshape(D, nd, d)
        zr, zw = ca.DM.zeros(dc.nr, d), ca.DM.zeros(dc.nw)
        defect = stage(x0, Xc, u, h, Dm, zr, p, zw)[0]
        G = ca.Function("defects", [xc, ca.vertcat(x0, u, h, D, p)], [defect])
        newton = ca.rootfinder(
            "collocate", "newton", G, {"error_on_fail": False, "abstol": 1e-12, "max_iter": 50}
        )
        xs = ca.MX.sym("xs", nx * d)
        x0m, um, hm = ca.MX.sym("x0", nx), ca.MX.sym("u", nu), ca.MX.sym("h")
        Dmx, pm = ca.MX.sym("D", nd * d), ca.MX.sym("p", npar)
        sol = newton(xs, ca.vertcat(x0m, um, hm, Dmx, pm))
        end = stage(x0m, ca.reshape(sol, nx, d), um, hm, ca.reshape(Dmx, nd, d), zr, pm, zw)[1]
        step = ca.Function("collocation_step", [x0m, xs, um, hm, Dmx, pm], [end])
        dc._refine_step = step.map(dc.N)
    return dc._refine_step


def truth_errors(result: OcpResult, dc, data) -> np.ndarray:
    """The error each interval's collocation makes along the true trajectory: from the whole-
    trajectory re-simulation's state at t_k (not the table's), the collocation equations
    solved over the interval under its flow (`_collocation_step`) against RK4 from the same
    state, over the tolerances (the largest over the states). Where a coarse interval follows
    a fine one, the table has already lost what the mesh cannot carry (Radau damps a fast
    mode it does not resolve, the joint does not), so the table's own interval errors
    (`verify.interval_errors`) stay small there; these do not."""
    ocp, sol = result.ocp, result.solution
    model, table, params = ocp.model, result.table, ocp.params
    R = resimulate(model, table, params, ocp.kind.tau_ext)
    X = np.vstack([table[c] for c in model.state_names])
    truth = dict(table)
    truth.update({c: R[i] for i, c in enumerate(model.state_names)})
    rk4 = resimulate(model, truth, params, ocp.kind.tau_ext, per_interval=True)[:, 1:]
    N, d = dc.N, dc.scheme.degree
    _tb, ts = dc.sample_times(sol.duration, data.interval_fractions)
    D = np.atleast_2d(np.asarray(ocp.kind.tau_ext(ts.ravel()), dtype=float)).reshape(dc.nd, N, d)
    D = D.transpose(0, 2, 1).reshape(dc.nd * d, N, order="F")  # rows: point-major per interval
    xc = sol.colloc_states + (R - X)[:, :-1, None]  # the table's shape, moved to the truth
    guess = xc.transpose(0, 2, 1).reshape(dc.nx * d, N, order="F")
    P = np.repeat(params.vector()[:, None], N, axis=1)
    h = np.diff(table["t"])[None, :]
    end = np.array(_collocation_step(dc)(R[:, :-1], guess, sol.inputs, h, D, P))
    err = np.abs(end - rk4) / state_tolerances(model, params, result.tolerances)[:, None]
    err[~np.isfinite(err)] = 1e6
    return err.max(axis=0)


def _local_errors(result: OcpResult, dc=None, data=None) -> np.ndarray:
    """e_k: the table's interval errors and, given the transcription and data that solved
    it, those along the true trajectory (`truth_errors`), the larger of the two."""
    ocp = result.ocp
    own = interval_errors(ocp.model, result.table, ocp.params, ocp.kind.tau_ext, result.tolerances)
    if dc is None:
        return own
    return np.maximum(own, np.minimum(truth_errors(result, dc, data), 1e6))


def refine(solver, case, first: OcpResult) -> OcpResult:
    """`first` refined as `case.ocp.transcription.refine` says (module docstring), with its
    record in `result.refinement`. `solver` builds transcriptions (`solver.transcription(case,
    intervals)`) and evaluates solutions (`solver.evaluate(case, sol, data, warm)`): the
    runner's `Solver`."""
    ocp = case.ocp
    t = ocp.transcription
    settings = t.refine
    record = RefinementRecord(settings.max_rounds, settings.tolerance)
    result = first
    ratio = _ratio(result)
    result.refinement = record
    phased = len(getattr(ocp, "phase_intervals", lambda: ())()) > 1
    if (
        phased
        or result.status not in REFINABLE
        or ratio <= settings.tolerance
        or not settings.max_rounds
    ):
        record.rounds.append(_round_entry(0, result, ratio, np.zeros(0)))
        if phased and result.status in REFINABLE and ratio > settings.tolerance:
            record.outcome = "off"
            record.note = "phases are not refined (give each phase more `intervals`)"
        elif result.status not in REFINABLE:
            record.note = f"not applicable to status {result.status}"
        elif ratio <= settings.tolerance:
            record.note = "the first solution re-simulates within the tolerance"
        else:
            record.outcome, record.note = "off", "transcription.refine.max_rounds is 0"
        return result
    _key, dc = solver.transcription(case)
    local = _local_errors(result, dc, result.data)
    record.rounds.append(_round_entry(0, result, ratio, local))
    model = ocp.model
    per_interval = t.variable_count(1, model.nx, model.nu) - t.variable_count(0, model.nx, model.nu)
    max_total = (t.max_variables - t.variable_count(0, model.nx, model.nu)) // per_interval
    fractions = np.diff(result.table["t"]) / result.solution.duration
    q, bounds = first_order(t.scheme), (1.5, local_order(t.scheme))
    for index in range(1, settings.max_rounds + 1):
        kappa = ratio / local.sum() if local.sum() > 0 else 1.0
        cap = min(max_total, MAX_GROWTH * local.size)  # this round's most intervals
        counts, limited = split_counts(
            local, q, SAFETY * settings.tolerance / kappa, MAX_SPLIT, cap
        )
        smooth = rounded(fractions, counts, local, q, cap)
        if smooth.sum() <= cap:  # else the ungraded mesh, within the bound
            counts = smooth
        else:
            limited = True
        limited = limited and cap == max_total  # the size guard, not the growth bound
        if counts.sum() <= counts.size:
            record.outcome = "size_limit" if limited else "no_split"
            record.note = (
                f"no interval can be split within transcription.max_variables = {t.max_variables:,}"
                if limited
                else "no interval to split"
            )
            break
        sub = subdivide(fractions, counts)
        n_new = int(sub.parent.size)
        _key, dc = solver.transcription(case, n_new, WARM_START_IPOPT)
        data = replace(ocp.data(), interval_fractions=sub.fractions)
        sol = dc.solve(data, interpolate(result.solution, dc, sub))
        warm, first_try = True, sol
        if not sol.success:  # the interpolated start failed: the forward guess on this mesh
            _key, dc = solver.transcription(case, n_new)
            cold, _data = ocp.solve(dc, None, data)  # (co-design: in its two stages)
            cold.wall_time += sol.wall_time
            sol, warm = cold, False
        new = solver.evaluate(case, sol, data, warm)
        new_ratio = _ratio(new)
        new_local = _local_errors(new, dc, data) if new.status in REFINABLE else np.zeros(0)
        entry = _round_entry(index, new, new_ratio, new_local)
        entry["order_assumed"] = q
        entry["predicted_ratio"] = float(kappa * np.sum(local * counts ** (1.0 - q)))
        entry["refined"] = refined_spans(result.table["t"], counts)
        entry["limited_by_max_variables"] = limited
        entry["warm_started"] = warm
        if not warm:
            entry["warm_start_failed"] = {
                "solver_status": first_try.status,
                "iterations": first_try.iterations,
                "solve_time": first_try.wall_time,
            }
        record.rounds.append(entry)
        new.refinement = record
        if new.status not in REFINABLE:  # solver_failed or limits_violated: that is the case's
            record.outcome = new.status
            record.note = (
                f"round {index} ({sub.parent.size} intervals) ended {new.status}; round "
                f"{index - 1} had {result.status} with a re-simulation error ratio {ratio:.3g}"
            )
            new.reason = f"{new.reason} (mesh refinement: {record.note})"
            return new
        measured = measured_order(local, counts, new_local, bounds)
        q = measured if measured is not None else q
        result, ratio, local, fractions = new, new_ratio, new_local, sub.fractions
        if ratio <= settings.tolerance:
            record.outcome = "verified"
            break
        if limited:
            record.outcome = "size_limit"
            record.note = f"the mesh reached transcription.max_variables = {t.max_variables:,}"
            break
    else:
        record.outcome = "max_rounds"
        record.note = (
            f"transcription.refine.max_rounds = {settings.max_rounds} reached, the error falling "
            f"as h^{q:.2g} per interval: more rounds, or a higher transcription.degree"
        )
    if result.status == "unverified":
        n = record.rounds[-1]["intervals"]
        result.reason = (
            f"{result.reason} (after {len(record.rounds) - 1} rounds of mesh refinement, "
            f"{record.rounds[0]['intervals']} → {n} intervals: {record.outcome}"
            f"{'; ' + record.note if record.note else ''})"
        )
    return result
