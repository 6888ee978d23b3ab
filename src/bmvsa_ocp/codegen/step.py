"""The NMPC's numeric step as one CasADi Function, from which the C code is generated.

`step_function(controller)` moves into a single graph what `NmpcController.step` does on
every sample of a steady loop (a sample after the previous one, the previous step
successful): the reference governor, the state and moment estimate (`estimator: observer`:
the momentum observer, the state from the encoder and the gauges and the oil-volume
observer; `estimator: ekf`: one sample of the controller's extended Kalman filter, the very
Function its Python `update` calls), the bound tightening by the measured one-step
prediction error, the cables' reserve and the co-contraction target, the parameter vector
of the OCP, the shift of the previous primal-dual solution, the one SQP iteration
(sqpmethod + qrqp, the same NLP of `DirectCollocation`, not JIT-compiled: CasADi generates
its derivatives as C), the first interval's flows clipped to the valves' range, and the
memory the next sample needs.

    bmvsa_nmpc_step(t, meas[6], ref[2 (N+1)], mem[n_mem]) -> (q[nu], mem_next[n_mem], tau_hat)

* t: the sample's time [s] (the reference governor's clock);
* meas: θ [rad], θ̇ [rad/s], P11, P12, P21, P22 [Pa] (what `Measurement` holds; the EKF does
  not read θ̇, and leaves a gauge that reads NaN out of its correction);
* ref: the requested references [θ_ref; K_ref] at the horizon's nodes t + i dt, i = 0..N,
  column after column (θ_0, K_0, θ_1, K_1 …), as the scenario's reference signals give them;
  the reference governor (`control.governor`: the feasible set's table and the rate limiter,
  `governor_function`) is in the step;
* mem: the controller's memory (`MemoryLayout`): the warm start (primal, bound and
  constraint multipliers in the solver's order), the estimator's state (the observers', or
  the EKF's estimate and covariance), the last command, the tightening's back-off, the last
  plan's one-step prediction and the governor's state.

Not in the step (they stay in Python, `NmpcController`): the first plan (solved to
convergence by IPOPT before the loop; its memory is the C code's initial memory), the
fallbacks and the safe hold after a failed step, samples that are not one dt after the
previous one, and non-ideal model components (refused: `step_function` raises).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from bmvsa_ocp.control.governor import REFERENCE_FLOW_SHARE, STEP_PEAK, THETA_POINTS
from bmvsa_ocp.control.nmpc import NmpcController, _solver_setup
from bmvsa_ocp.ocp.collocation import CollocationScheme, DirectCollocation
from bmvsa_ocp.params import PARAMETER_NAMES

#: the step Function's name (the generated C symbol `bmvsa_nmpc_step`)
STEP_NAME = "bmvsa_nmpc_step"
#: measurement entries, in order
MEASUREMENT_NAMES = ("theta", "omega", "P11", "P12", "P21", "P22")
#: where the design's numbers go: constants of the graph (`baked`, the C code's) or entries
#: of one input vector `constants` (`input`: one compiled Function per structure)
CONSTANTS_MODES = ("baked", "input")
#: the step's outputs: the C code reads the first three; the compiled step of
#: `NmpcController` also the signals it reports and whether the step is usable
STEP_OUTPUTS = ("q", "mem_next", "tau_hat", "finite", "slack_max", "reserve", "iterations")


class StepConstants:
    """The numbers of a step graph that belong to the design, not to its structure
    (parameters, limits, weights, gains, the governor's table …), by name: in mode `baked`
    each is a constant of the graph (a float, or a DM column), in mode `input` a slice of one
    symbolic vector `symbol` (of type `sym`, MX or SX), whose value is `vector()`. The graph is
    written once against `self[name]`; the mode decides what it is."""

    def __init__(self, values: dict[str, np.ndarray], mode: str = "baked", sym=ca.MX) -> None:
        if mode not in CONSTANTS_MODES:
            raise ValueError(f"constants must be one of {CONSTANTS_MODES}, got {mode!r}")
        self.values = {
            k: np.atleast_1d(np.asarray(v, dtype=float)).ravel() for k, v in values.items()
        }
        self.mode = mode
        self._slices, start = {}, 0
        for name, v in self.values.items():
            self._slices[name] = slice(start, start + v.size)
            start += v.size
        self.size = start
        self.symbol = sym.sym("constants", self.size) if mode == "input" else None

    def __getitem__(self, name: str):
        """The number(s) `name`: a float or a DM column (baked), a symbolic slice (input)."""
        if self.symbol is None:
            v = self.values[name]
            return float(v[0]) if v.size == 1 else ca.DM(v)
        sl = self._slices[name]
        return self.symbol[sl.start] if sl.stop - sl.start == 1 else self.symbol[sl]

    def vector(self) -> np.ndarray:
        """The numbers as the `constants` input (every entry, in order)."""
        if not self.values:
            return np.zeros(0)
        return np.concatenate(list(self.values.values()))

    def inputs(self) -> list:
        """The extra inputs of a Function written against these numbers ([] when baked)."""
        return [] if self.symbol is None else [self.symbol]


@dataclass(frozen=True)
class MemoryLayout:
    """Where each part of the controller's memory sits in the flat memory vector."""

    sizes: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        """Length of the memory vector."""
        return sum(n for _, n in self.sizes)

    def slices(self) -> dict[str, slice]:
        """name -> its slice of the memory vector."""
        out, start = {}, 0
        for name, n in self.sizes:
            out[name] = slice(start, start + n)
            start += n
        return out

    def split(self, mem) -> dict:
        """The parts of `mem` (a NumPy array or a CasADi column) by name."""
        return {name: mem[s] for name, s in self.slices().items()}


def _estimator_memory(c: NmpcController) -> tuple[tuple[str, int], ...]:
    """The estimator's part of the memory: the observers' states, or the EKF's."""
    if c.ekf is not None:
        nz = c.ekf.nz
        return (
            ("ekf_z", nz),  # the EKF's estimate [θ, θ̇, oil, τ_ext] ...
            ("ekf_P", nz * nz),  # ... and its covariance, column after column
        )
    return (
        ("momentum0", 1),  # the momentum observer: J θ̇ at its first sample ...
        ("integral", 1),  # ... and its integral
        ("oil", 4),  # the oil-volume observer's estimate [m³]
    )


def memory_layout(c: NmpcController) -> MemoryLayout:
    """The memory vector of controller `c`'s step."""
    dc = c.dc
    return MemoryLayout(
        (
            ("x", dc.n_var),  # the last solution, primal (solver order, scaled)
            ("lam_x", dc.n_var),  # ... its bound multipliers
            ("lam_g", dc._n_g),  # ... its constraint multipliers
            *_estimator_memory(c),
            ("last_q", dc.nu),  # the command applied over the sample that ended
            ("backoff", dc.ng),  # the tightening's decaying peak error (path units)
            ("pred_x", dc.nx),  # the state the last plan predicted for this sample ...
            ("pred_u", dc.nu),  # ... with its input ...
            ("pred_d", dc.nd),  # ... and moment
            ("governor", 3),  # the governor's last sample: t, θ, K governed
        )
    )


def check_supported(c: NmpcController, exported: bool = True) -> None:
    """Raise ValueError for a controller whose step the generated code does not cover.
    In process (`exported` false) a diagnosing controller is covered: its diagnosis screens
    the measurement in Python before the compiled step, which runs while no fault is
    accommodated in the model (`NmpcController.step`); generated C on its own has no
    diagnosis."""
    s = c.s
    problems = []
    if not c.components.ideal:
        problems.append("non-ideal model components (the state estimate uses predicted states)")
    if not (s.solver == "rti_riccati" or (s.solver == "sqp_rti" and s.qpsol == "qrqp")):
        problems.append(f"solver {s.solver}/{s.qpsol} (only rti_riccati, or sqp_rti with qrqp)")
    if s.disturbance != "estimate":
        problems.append("a previewed disturbance (only the momentum observer's estimate)")
    if c.ekf is None and c.oil_observer is None:
        problems.append("no oil-volume observer (oil_observer_gain: null)")
    if s.tightening_memory is None:
        problems.append("no tightening (tightening_memory: null)")
    if not s.warm_duals:
        problems.append("warm_duals: false")
    if c.dc.stagewise:
        problems.append("the stage-wise layout")
    if s.fault_diagnosis and exported:
        problems.append("fault diagnosis (its screening of the measurement is Python's)")
    if c.dc.variable_mesh and s.solver != "rti_riccati":
        problems.append("a horizon of growing intervals with sqp_rti (rti_riccati takes it)")
    if problems:
        raise ValueError(f"{c.name}: no C step for " + "; ".join(problems))


def _interpolation(c: NmpcController) -> tuple[np.ndarray, int]:
    """The linear map from the references at the N+1 nodes to the samples the OCP reads
    (boundaries, then collocation samples: `DirectCollocation._sampled`), as `np.interp` of
    `NmpcController._reference` computes them, and the number of boundary samples."""
    dc = c.dc
    flat = dc._grids(c._data.duration, c._data.interval_fractions)[3]
    nodes = c._node_offsets  # dt k on a uniform horizon, the growing intervals' ends otherwise
    eye = np.eye(dc.N + 1)
    M = np.column_stack([np.interp(flat, nodes, eye[i]) for i in range(dc.N + 1)])
    return M, dc.N + 1  # (samples × nodes)


def _interp(x, xp, fp, slopes):
    """`np.interp(x, xp, fp)` for the column x in [xp[0], xp[-1]], symbolic (MX), with numpy's
    arithmetic: the interval j is the first with x < xp[j+1] (`casadi.low`, which returns the
    last one when there is none), the value slope (fp[j+1] − fp[j]) / (xp[j+1] − xp[j]) times
    (x − xp[j]), plus fp[j], with `slopes` as numpy computes them. A table padded at its end
    with copies of its last point (slope 0) gives fp's last value at xp's largest point, as
    numpy does. One lookup and three products per entry: the generated C is a loop, not a
    chain of comparisons over the whole table (measured: 28 000 lines of C for the governor
    that way, and its code out of the cache at every step)."""
    j = ca.low(xp, x)
    return slopes.get_nz(False, j) * (x - xp.get_nz(False, j)) + fp.get_nz(False, j)


def _padded(values: np.ndarray, size: int, fill: float) -> np.ndarray:
    """`values` continued to `size` entries with `fill`."""
    return np.concatenate([values, np.full(size - values.size, fill)])


def governor_numbers(c: NmpcController) -> dict[str, np.ndarray]:
    """The governor's numbers (its design's, not its structure's): the feasible set's table
    of K_lo(θ), K_hi(θ) and their slopes, padded to `THETA_POINTS` + 1 rows so that every
    design has the same graph (and every table one padded row: `_interp` at the largest
    angle), its angle range, and the rate limits' constants. Empty without a governor."""
    if c.feasible is None:
        return {}
    f, rates = c.feasible, c.rates
    grid, k_min, k_max = f._feasible_grid
    n, last = THETA_POINTS + 1, grid.size - 1
    out = {"theta_range": np.array(f.theta_range), "grid": _padded(grid, n, grid[-1])}
    for name, fp in (("k_min", k_min), ("k_max", k_max)):
        slopes = (fp[1:] - fp[:-1]) / (grid[1:] - grid[:-1])  # as np.interp
        out[name] = _padded(fp, n, fp[last])
        out[f"{name}_slope"] = _padded(slopes, n - 1, 0.0)
    out["rates"] = np.array(
        [
            rates.theta_rate_max(),
            rates.full_theta_rate(),
            rates.pulley_radius,
            rates.piston_area,
            rates.gas_constant,
            rates.flow_max,
        ]
    )
    return out


def governor_function(c: NmpcController, constants: str = "baked") -> ca.Function:
    """`NmpcController._govern` as an MX Function: (t0, requested [θ; K] at the N+1 nodes,
    state [t, θ, K]) -> (governed [θ; K] at the nodes, next state), with the same operations
    as `FeasibleReferences.govern`, `bounds_at` and `RateLimits.follow`. Without a governor
    (`governor: false`) the references pass as they are and the state is kept. With
    `constants="input"` the governor's numbers (`governor_numbers`, in that order) are a
    fourth input. The table lookups act on all nodes at once (`_interp`); only the rate
    limiter runs node by node, each node's step starting from the last."""
    N, dt = c.dc.N, c.sample_time
    t0 = ca.MX.sym("t0")
    req = ca.MX.sym("ref", 2, N + 1)
    state = ca.MX.sym("state", 3)
    num = StepConstants(governor_numbers(c), constants, ca.MX)
    if c.feasible is None:
        return ca.Function("governor", [t0, req, state], [req, state])  # no numbers to take
    lo_th, hi_th = num["theta_range"][0], num["theta_range"][1]
    table = {k: ca.MX(num[k]) for k in ("grid", "k_min", "k_min_slope", "k_max", "k_max_slope")}

    def bounds_at(theta):  # θ a column, already in the angle range
        grid = table["grid"]
        lo = _interp(theta, grid, table["k_min"], table["k_min_slope"])
        return lo, _interp(theta, grid, table["k_max"], table["k_max_slope"])

    def clip_stiffness(theta, stiffness):
        lo, hi = bounds_at(theta)
        return ca.fmin(ca.fmax(stiffness, lo), ca.fmax(lo, hi))

    rates = num["rates"]
    w_max, w_full, radius, area, gas, flow_max = (rates[i] for i in range(6))

    def follow_step(th, k, h, th_target, k_target):
        dth = ca.fmin(ca.fmax(th_target - th, -w_max * h), w_max * h)
        free = ca.if_else(h > 0, ca.fmax(REFERENCE_FLOW_SHARE - ca.fabs(dth) / (w_full * h), 0), 0)
        volume = 2 * radius * area * (gas / k) ** 0.5
        dk_max = 2 * k * free * flow_max / volume * h
        return th + dth, k + ca.fmin(ca.fmax(k_target - k, -dk_max), dk_max)

    nodes = [t0 + float(x) for x in c._node_offsets]  # t0 + the node offsets, as numpy
    theta_target = ca.fmin(ca.fmax(req[0, :].T, lo_th), hi_th)
    stiffness_target = clip_stiffness(theta_target, req[1, :].T)
    targets = [(theta_target[i], stiffness_target[i]) for i in range(N + 1)]
    t_prev, th_prev, k_prev = state[0], state[1], state[2]
    restart = ca.logic_or(t0 - t_prev > 1.5 * dt, t0 < t_prev)
    th1, k1 = follow_step(th_prev, k_prev, t0 - t_prev, *targets[0])
    th = [ca.if_else(restart, targets[0][0], th1)]
    k = [ca.if_else(restart, targets[0][1], k1)]
    for i in range(1, N + 1):
        a, b = follow_step(th[-1], k[-1], nodes[i] - nodes[i - 1], *targets[i])
        th.append(a)
        k.append(b)
    theta, stiffness = ca.vertcat(*th), ca.vertcat(*k)
    governed_k = clip_stiffness(  # the angles clipped for the lookup, as `bounds_at` does
        ca.fmin(ca.fmax(theta, lo_th), hi_th), stiffness
    )
    return ca.Function(
        "governor",
        [t0, req, state, *num.inputs()],
        [ca.horzcat(theta, governed_k).T, ca.vertcat(t0, th[0], governed_k[0])],
    )


def codegen_collocation(c: NmpcController) -> DirectCollocation:
    """The same transcription as `c.dc`, its solver built without JIT (the code generator
    writes its derivative functions as C itself)."""
    if c.s.solver == "rti_riccati":  # no solver of its own: the graph of `c._rti`
        return c.dc
    solver, opts = _solver_setup(replace(c.s, jit=False))
    s = c.s
    dc = DirectCollocation(
        c.dc.structure,
        s.horizon,
        CollocationScheme(s.points, s.degree),
        solver,
        opts,
        path_points=s.path_points,
        mesh="variable" if c.dc.variable_mesh else "uniform",
    )
    if c.dc.variable_mesh:  # the warm start moves one sample, as the controller's
        dc.set_shift(c.sample_time, c._data.duration, c._data.interval_fractions)
    return dc


def _observer_numbers(c: NmpcController) -> dict[str, np.ndarray]:
    """The numbers of `estimator: observer`: the momentum observer's and the oil-volume
    observer's gains, the joint's inertia, damping and weight moment, and the geometry and
    gas constant of the state from the gauges."""
    p, obs = c.params, c.observer
    return {
        "observer": np.array(
            [
                obs.gain,
                obs._inertia,
                obs._damping,
                p.link_weight_moment,
                p.piston_area,
                p.pulley_radius,
                p.gas_constant,
                p.hpa_volume,
                p.mid_stroke,
                p.theta_mid,
                c.oil_observer.gain,
            ]
        )
    }


def _observer_estimate(c: NmpcController, meas, m: dict, num: StepConstants) -> tuple:
    """The state and moment of `estimator: observer`, symbolic: the momentum observer
    (`MomentObserver.update`, ideal components), the state from the encoder and the gauges
    (`estimate_state`: isothermal gas, rigid cables) and the oil-volume observer
    (`OilVolumeObserver.update`). Returns (x, τ̂, the observers' next memory by name)."""
    dt = c.sample_time
    theta, omega = meas[0], meas[1]
    P = [meas[2 + i] for i in range(4)]
    o = num["observer"]
    gain, inertia, damping_coefficient, weight_moment, S, r, C, v0, x0, theta_mid, oil_gain = (
        o[i] for i in range(11)
    )
    tau = r * (S * (P[1] - P[0]) - S * (P[3] - P[2]))
    momentum = inertia * omega
    damping = damping_coefficient * omega
    tau_g = -weight_moment * ca.cos(theta)
    tau_hat = gain * (momentum - m["momentum0"] - m["integral"])
    integral = m["integral"] + dt * (tau - damping + tau_g + tau_hat)
    v = [C / Pi for Pi in P]
    x1 = x0 + r * (theta - theta_mid)
    x2 = x0 - r * (theta - theta_mid)
    measured_oil = ca.vertcat(
        v0 - v[0] - S * (x1 - x0),
        v0 - v[1] + S * (x1 - x0),
        v0 - v[2] - S * (x2 - x0),
        v0 - v[3] + S * (x2 - x0),
    )
    oo = c.oil_observer
    predicted_oil = m["oil"] + oo.dt * m["last_q"]
    oil = predicted_oil + oil_gain * oo.dt * (measured_oil - predicted_oil)
    memory = {"momentum0": m["momentum0"], "integral": integral, "oil": oil}
    return ca.vertcat(theta, omega, oil), tau_hat, memory


def _ekf_estimate(c: NmpcController, meas, m: dict, num: StepConstants) -> tuple:
    """The state and moment of `estimator: ekf`: one sample of the controller's own filter
    (`ExtendedKalmanFilter.update_function`, the Function its Python `update` calls, here
    with its numbers from `num` when they are inputs) on the encoder and the four gauges,
    under the command of the sample that ended. The measured rate (meas[1]) is not read.
    Returns (x, τ̂, the filter's next memory by name)."""
    ekf = c.ekf
    nz = ekf.nz
    y = ca.vertcat(meas[0], meas[2:6])
    if num.mode == "baked":
        function, extra = ekf.function, []
    else:
        function = ekf.update_function(constants="input")
        extra = [num[name] for name in ekf.numbers()]
    z, P = function(m["ekf_z"], ca.reshape(m["ekf_P"], nz, nz), m["last_q"], y, *extra)
    return z[: nz - 1], z[nz - 1], {"ekf_z": z, "ekf_P": ca.vec(P)}


def design_numbers(c: NmpcController) -> dict[str, np.ndarray]:
    """Every number of controller `c`'s step that its design, limits or settings set (not
    the graph's structure): the `constants` input of the step built with
    `constants="input"`, in this order. Two controllers of one structure differ here only."""
    dc = c.dc
    base_lb, base_ub = c._base_lb, c._base_ub
    span = np.where(np.isfinite(base_ub - base_lb), base_ub - base_lb, np.inf)
    b = c._bounds
    estimator = c.ekf.numbers() if c.ekf is not None else _observer_numbers(c)
    out = {
        "params": np.asarray(c._data.params, dtype=float),
        **estimator,
        "tightening_decay": np.exp(-c.sample_time / c.s.tightening_memory),
        "base_lb": base_lb,
        "base_ub": base_ub,
        "quarter_span": 0.25 * span,
        "moment_bound": c.moment_bound,
        "cable_pretension": c.params.cable_pretension,
        "lbx": np.array(b.lbx).ravel(),
        "ubx": np.array(b.ubx).ravel(),
        "lbg": np.array(b.lbg).ravel(),
        "ubg": np.array(b.ubg).ravel(),
        "cost_weights": np.asarray(c.s.cost_weights, dtype=float),
        "soft_weight": c._data.soft_weight,
        "input_lb": c._input_lb,
        "input_ub": c._input_ub,
    }
    governor = governor_numbers(c)
    if governor:
        out["governor"] = StepConstants(governor).vector()
    if len(out["lbx"]) != dc.n_var:
        raise AssertionError("solver bounds and NLP disagree")
    return out


def step_function(
    c: NmpcController,
    dc: DirectCollocation | None = None,
    name: str = STEP_NAME,
    constants: str = "baked",
    signals: bool = False,
) -> ca.Function:
    """The numeric step of controller `c` (module docstring) as one CasADi Function, on the
    transcription `dc` (default: `codegen_collocation(c)`). Its numbers — parameters, limits,
    weights, gains, the governor's table and moment bound (`design_numbers`) — are constants
    of the graph (`constants="baked"`: the C code's), or a fifth input `constants` (`"input"`:
    one graph for every design of a structure, the value `StepConstants(design_numbers(c))
    .vector()`). With `signals` the Function also returns what `NmpcController.step` reports
    (`STEP_OUTPUTS`): `finite` (1 if the new primal and multipliers are all finite and, for
    `rti_riccati`, the stage QP converged; else 0),
    `slack_max` (the largest soft slack, scaled), `reserve` (the cables' derived reserve
    [N]) and `iterations` (the SQP iterations taken: 0 if the primal did not move, else 1;
    `sqp_iterations` 1)."""
    check_supported(c, exported=False)
    dc = dc or codegen_collocation(c)
    num = StepConstants(design_numbers(c), constants)
    pv = num["params"]
    N, nx, nu, nd = dc.N, dc.nx, dc.nu, dc.nd
    layout = memory_layout(c)
    t = ca.MX.sym("t")
    meas = ca.MX.sym("meas", len(MEASUREMENT_NAMES))
    ref = ca.MX.sym("ref", 2 * (N + 1))
    mem = ca.MX.sym("mem", layout.size)
    m = layout.split(mem)
    if c.ekf is not None:
        x, tau_hat, estimator = _ekf_estimate(c, meas, m, num)
    else:
        x, tau_hat, estimator = _observer_estimate(c, meas, m, num)
    r = pv[PARAMETER_NAMES.index("pulley_radius")]

    # the tightening (`NmpcController._tighten`)
    path = dc.structure.path
    r01 = ca.DM([0.0, 1.0])
    u_pred, d_pred = m["pred_u"], m["pred_d"]
    error = ca.fabs(path(x, u_pred, d_pred, r01, pv) - path(m["pred_x"], u_pred, d_pred, r01, pv))
    keep = np.ones(dc.ng)
    keep[c._tension_rows] = 0.0
    error = error * ca.DM(keep)
    backoff = ca.fmax(error, num["tightening_decay"] * m["backoff"])
    base_lb, base_ub = num["base_lb"], num["base_ub"]
    b = ca.fmin(backoff, num["quarter_span"])
    lb_rows = [base_lb[i] + b[i] for i in range(dc.ng)]
    ub_rows = [base_ub[i] - b[i] for i in range(dc.ng)]
    bound = num["moment_bound"]
    reserve = [
        STEP_PEAK * ca.fmax(bound - tau_hat, 0.0) / (2 * r),
        STEP_PEAK * ca.fmax(bound + tau_hat, 0.0) / (2 * r),
    ]
    for j, row in enumerate(c._tension_rows):
        lb_rows[row] = lb_rows[row] + reserve[j]
    # the co-contraction target (`NmpcController._co_contraction_target`)
    t_pre = num["cable_pretension"]
    excess = [
        lb_rows[c._tension_rows[0]] - t_pre + tau_hat / (2 * r),
        lb_rows[c._tension_rows[1]] - t_pre - tau_hat / (2 * r),
    ]
    target = ca.fmax(ca.fmax(excess[0], excess[1]), 0.0) + STEP_PEAK * bound / (2 * r)

    # the bounds of the path rows (`DirectCollocation.path_bounds_updater`)
    gscale = np.asarray(dc.structure.path_scale, dtype=float)
    plb = [lb_rows[i] / gscale[i] for i in range(dc.ng)]
    pub = [ub_rows[i] / gscale[i] for i in range(dc.ng)]
    lbg, ubg = ca.MX(num["lbg"]), ca.MX(num["ubg"])  # the path blocks replaced below
    hard, soft = list(dc.hard_rows), list(dc.structure.soft_rows)
    blocks = {b.name for b in dc.constraint_layout()}

    def tiled(rows, idx):
        return ca.repmat(ca.vertcat(*[rows[i] for i in idx]), dc.n_points, 1)

    if hard and "path" in blocks:
        sl = dc.block_slice("path")
        lbg[range(sl.start, sl.stop)] = tiled(plb, hard)
        ubg[range(sl.start, sl.stop)] = tiled(pub, hard)
    if soft:
        sl = dc.block_slice("soft_lower")
        lbg[range(sl.start, sl.stop)] = tiled(plb, soft)
        sl = dc.block_slice("soft_upper")
        ubg[range(sl.start, sl.stop)] = tiled(pub, soft)

    # the parameter vector (`DirectCollocation.parameters`)
    M, nb = _interpolation(c)
    governor = governor_function(c, constants)
    extra = [num["governor"]] if constants == "input" and c.feasible is not None else []
    R, governor_state = governor(t, ca.reshape(ref, 2, N + 1), m["governor"], *extra)
    vals = ca.mtimes(R, ca.DM(M.T))  # 2 × samples
    d = dc.scheme.degree
    weights = ca.vertcat(num["cost_weights"], target)
    params = ca.vertcat(
        x,
        pv,
        weights,
        num["soft_weight"],
        c._data.duration,
        *([dc.inverse_fractions(c._data.interval_fractions)] if dc.variable_mesh else []),
        ca.repmat(tau_hat, nd * (N + 1), 1),
        ca.repmat(tau_hat, nd * d * N, 1),
        ca.vec(vals[:, :nb]),
        ca.vec(vals[:, nb:]),
    )
    if params.numel() != dc.n_par:
        raise AssertionError(f"parameter vector of {params.numel()} entries, NLP {dc.n_par}")

    # the warm start shifted one interval, one SQP iteration
    w0, lx0, lg0 = dc._shift_fn(m["x"], m["lam_x"], m["lam_g"])
    if c.s.solver == "rti_riccati":  # the stage QP (ocp/riccati_rti.py), warm-started
        W, qp_stats, lx, lg = c._rti.graph(w0, params, num["lbx"], num["ubx"], lbg, ubg, lx0, lg0)
        res = {"x": W, "lam_x": lx, "lam_g": lg}
        solved = qp_stats[0] == 0
    else:
        res = dc.solver(
            x0=w0,
            lam_x0=lx0,
            lam_g0=lg0,
            p=params,
            lbx=num["lbx"],
            ubx=num["ubx"],
            lbg=lbg,
            ubg=ubg,
        )
        solved = ca.MX(1.0)  # sqpmethod does not report qrqp's status
    W = res["x"]
    xs = ca.DM(np.asarray(dc.model.state_scale, dtype=float))
    us = ca.DM(np.asarray(dc.model.input_scale, dtype=float))
    a = dc._offsets["U"][0]
    u0 = W[a : a + nu] * us
    a = dc._offsets["X"][0]
    x_next = W[a + nx : a + 2 * nx] * xs
    q = ca.fmin(ca.fmax(u0, num["input_lb"]), num["input_ub"])
    parts = {
        "x": W,
        "lam_x": res["lam_x"],
        "lam_g": res["lam_g"],
        **estimator,
        "last_q": q,
        "backoff": backoff,
        "pred_x": x_next,
        "pred_u": u0,
        "pred_d": ca.repmat(tau_hat, nd, 1),
        "governor": governor_state,
    }
    mem_next = ca.vertcat(*[parts[n] for n, _ in layout.sizes])
    inputs, outputs = [t, meas, ref, mem], [q, mem_next, tau_hat]
    if signals:
        new = ca.vertcat(W, res["lam_x"], res["lam_g"])
        # false if an entry is nan or ±inf, or the stage QP did not converge
        finite = ca.logic_and(ca.fabs(ca.sum1(new)) < np.inf, solved)
        slack = _slack_max(dc, W)
        # sqpmethod stops before its QP when the shifted start already satisfies its
        # tolerances (iteration 0, the primal unchanged), else takes one step
        iterations = ca.if_else(ca.mmax(ca.fabs(W - w0)) > 0, 1.0, 0.0)
        outputs += [finite, slack, ca.vertcat(*reserve), iterations]
    names_out = list(STEP_OUTPUTS[: len(outputs)])
    return ca.Function(
        name,
        [*inputs, *num.inputs()],
        outputs,
        ["t", "meas", "ref", "mem", *(["constants"] if num.inputs() else [])],
        names_out,
    )


def _slack_max(dc: DirectCollocation, W):
    """The largest soft slack of primal `W` (scaled; 0 without soft rows), as
    `CollocationSolution.max_slack`."""
    a, b = dc._offsets.get("SL", (0, 0))
    return ca.mmax(W[a:b]) if b > a else ca.MX(0.0)


def memory_of(c: NmpcController) -> np.ndarray:
    """The live controller's memory after its last step, as the step Function's `mem`."""
    start, pred = c._start, c._prediction
    if c.ekf is not None:
        estimated = c.ekf.z is not None
        estimator = [c.ekf.z, np.asarray(c.ekf.P).ravel(order="F")] if estimated else []
    else:
        estimated = c.oil_observer.estimate is not None
        estimator = [[c.observer._p0], [c.observer._integral], c.oil_observer.estimate]
    if start is None or pred is None or not estimated:
        raise ValueError(f"{c.name}: no plan to take the memory from (a failed last step?)")
    parts = [
        np.array(start.x0).ravel(),
        np.array(start.lam_x0).ravel(),
        np.array(start.lam_g0).ravel(),
        *estimator,
        c._last_flows,
        c._backoff,
        pred[0],
        pred[1],
        np.atleast_1d(pred[2]),
        c._governor_state if c._governor_state is not None else np.zeros(3),
    ]
    out = np.concatenate([np.asarray(x, dtype=float).ravel() for x in parts])
    if out.size != memory_layout(c).size:
        raise AssertionError("memory layout and controller disagree")
    return out
