"""Phased problems (`kind: phases`): one horizon cut into phases, the state continuous across.

Each phase p has N_p intervals of its own length T_p / N_p, its duration T_p fixed or a
decision within bounds (`DirectCollocation` phases), its cost weights (carried as references,
piecewise constant: `problems.PHASE_WEIGHT_REFERENCES`), its stiffness mode (the hold rows of
its intervals bounded to 0 under `constant`), its flow and tension limits (per-interval
bounds) and the junction rows θ, θ̇, θ̈, log K_joint_eq at its last boundary, bounded by its
`end`. A phase's signals run on its own clock, from 0 at its start; with a free duration they
are sampled on the grid of its `duration_guess`. A `release` on the last phase adds the
hammer's Mayer term −θ̇(T) (`problems.RELEASE_WEIGHT`).
"""

from __future__ import annotations

import numpy as np

from bmvsa_ocp.models.joint import stiffness_range
from bmvsa_ocp.ocp.collocation import DirectCollocation, OcpData
from bmvsa_ocp.ocp.guess import min_jerk
from bmvsa_ocp.ocp.kinds import Phase, Phases
from bmvsa_ocp.ocp.problems import (
    PHASE_END_ROWS,
    PHASE_WEIGHT_REFERENCES,
    JointOcp,
    joint_structure,
    path_bounds,
)
from bmvsa_ocp.params import Limits

#: Intervals a phase gets at least when `transcription.intervals` is shared by duration.
MIN_PHASE_INTERVALS = 2


class PhasedOcp(JointOcp):
    """A `JointOcp` whose kind is `Phases` (see the module docstring)."""

    kind: Phases

    # --------------------------------------------------------------- structure
    @property
    def free_time(self) -> bool:
        """Phases always carry their durations as (possibly fixed) decisions."""
        return True

    @property
    def has_terminal(self) -> bool:
        """The last phase ends on its junction rows, not on a terminal block."""
        return False

    @property
    def free_initial(self) -> bool:
        """Whether the solver chooses the initial equilibrium (`initial.free`)."""
        return self.kind.initial.free

    def stiffness_tolerance(self) -> None:
        """No stiffness band: the phases weigh their stiffness errors."""
        return None

    def phase_intervals(self) -> tuple[int, ...]:
        """N_p per phase: given, or `transcription.intervals` shared by guessed duration."""
        phases = self.kind.phases
        total = sum(ph.guess_duration for ph in phases)
        share = self.transcription.intervals
        return tuple(
            ph.intervals or max(MIN_PHASE_INTERVALS, round(share * ph.guess_duration / total))
            for ph in phases
        )

    @property
    def intervals(self) -> int:
        """N, all phases together."""
        return sum(self.phase_intervals())

    def structure_key(self, intervals: int | None = None) -> tuple:
        """Problems with equal keys share one built solver (phases are not refined:
        `intervals` must be None)."""
        if intervals is not None:
            raise ValueError("phases are not refined: their intervals are given per phase")
        return (*super().structure_key(), self.phase_intervals(), self._holds_any())

    def _holds_any(self) -> bool:
        return any(ph.stiffness_mode == "constant" for ph in self.kind.phases)

    def build(self, ipopt: dict | None = None, intervals: int | None = None) -> DirectCollocation:
        """The phased transcription (one solver for the whole sequence; not refined)."""
        if intervals is not None:
            raise ValueError("phases are not refined: their intervals are given per phase")
        t = self.transcription
        structure = joint_structure(
            self.model,
            free_time=True,
            terminal=False,
            pressure_rows=self.pressure_limited,
            stiffness_row=False,
            free_initial=self.free_initial,
            release=self.kind.phases[-1].release is not None,
            hold_stiffness=self._holds_any(),
            time_cost=False,
            phase_intervals=self.phase_intervals(),
        )
        opts = {
            "ipopt": {"max_iter": t.max_iter, "tol": t.tol, "print_level": t.print_level}
            | (ipopt or {})
        }
        return DirectCollocation(structure, self.intervals, t.scheme, t.solver, opts)

    # ---------------------------------------------------------------- signals
    @property
    def duration(self) -> float:
        """The horizon's guess: the sum of the phases' guessed durations [s]."""
        return float(sum(self.phase_durations()))

    def phase_durations(self) -> tuple[float, ...]:
        """Each phase's guessed (or fixed) duration [s]."""
        return tuple(ph.guess_duration for ph in self.kind.phases)

    def _phase_at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(phase index, time since that phase started) at global times `t` on the guessed
        grid; a boundary time belongs to the phase that starts there."""
        t = np.asarray(t, dtype=float)
        starts = np.concatenate([[0.0], np.cumsum(self.phase_durations())])
        index = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 2)
        return index, t - starts[index]

    def _guides(self) -> list[tuple[float, float, float, float]]:
        """Per phase (θ at start, θ at end, K at start, K at end) of the first guess's guide:
        a phase's `end` where given, else what the phase before left."""
        theta, stiffness = self.initial_theta(), self.initial_stiffness()
        out = []
        for ph in self.kind.phases:
            theta_end = ph.end.theta if ph.end.theta is not None else theta
            k_end = ph.end.stiffness if ph.end.stiffness is not None else stiffness
            out.append((theta, theta_end, stiffness, k_end))
            theta, stiffness = theta_end, k_end
        return out

    def reference(self, t) -> np.ndarray:
        """[θ_ref, K_ref, w_θ, w_K, w_q] at global times `t`: a phase's signals where it has
        them (else a minimum-jerk guide to its end, weight 0), and its weights."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        index, local = self._phase_at(t)
        out = np.zeros((2 + len(PHASE_WEIGHT_REFERENCES), t.size))
        for p, (ph, guide) in enumerate(zip(self.kind.phases, self._guides(), strict=True)):
            at = index == p
            if not at.any():
                continue
            out[:, at] = self._phase_reference(ph, guide, local[at])
        return out

    @staticmethod
    def _phase_reference(ph: Phase, guide, local: np.ndarray) -> np.ndarray:
        s = min_jerk(local / ph.guess_duration)
        theta = (
            ph.theta_ref(local)
            if ph.theta_ref is not None
            else guide[0] + (guide[1] - guide[0]) * s
        )
        k = (
            ph.stiffness_ref(local)
            if ph.stiffness_ref is not None
            else guide[2] + (guide[3] - guide[2]) * s
        )
        w = ph.weights
        weights = np.array([[w.theta], [w.stiffness], [w.flow]]) * np.ones(local.size)
        return np.vstack(
            [np.broadcast_to(theta, local.shape), np.broadcast_to(k, local.shape), weights]
        )

    def theta_reference(self, t) -> np.ndarray:
        """θ_ref (or the guide) at global times [rad]."""
        return self.reference(t)[0]

    def stiffness_reference(self, t) -> np.ndarray:
        """K_ref (or the guide) at global times [N m/rad]."""
        return self.reference(t)[1]

    def initial_theta(self) -> float:
        """The initial angle: `initial.theta`, else the first phase's θ_ref(0), else its end θ."""
        first = self.kind.phases[0]
        if self.kind.initial.theta is not None:
            return self.kind.initial.theta
        if first.theta_ref is not None:
            return float(first.theta_ref(0.0))
        if first.end.theta is not None:
            return first.end.theta
        raise ValueError("phases: give initial.theta (or a theta_ref or end.theta in the first)")

    def initial_stiffness(self) -> float:
        """`initial.stiffness`, else the first phase's K_ref(0), else the reachable middle
        (clamped into the reachable range, as every kind's)."""
        first = self.kind.phases[0]
        lo, hi = stiffness_range(self.params, self.limits, components=self.components)
        if self.kind.initial.stiffness is not None:
            return self.kind.initial.stiffness
        if first.stiffness_ref is None:
            return float(np.sqrt(lo * hi))
        margin = 1e-4 * (hi - lo)
        return float(np.clip(first.stiffness_ref(0.0), lo + margin, hi - margin))

    # ------------------------------------------------------------------- data
    def _phase_limits(self, ph: Phase) -> Limits:
        from dataclasses import replace

        given = {k: v for k, v in ph.limits.model_dump().items() if v is not None}
        return replace(self.limits, **given)

    def data(self) -> OcpData:
        """The numbers: per-interval input and path bounds from each phase's limits, the
        phases' durations and bounds, junction and hold bounds, the release direction."""
        counts = self.phase_intervals()
        v0, rows = self.params.hpa_volume, self.path_rows()
        lbs, ubs, qlb, qub, hlb, hub, jlb, jub = ([] for _ in range(8))
        for ph, n in zip(self.kind.phases, counts, strict=True):
            lim = self._phase_limits(ph)
            lb, ub = path_bounds(lim, v0, rows)
            q_lo, q_hi = self.model.input_bounds(lim, self.params)
            lbs += [lb] * n
            ubs += [ub] * n
            qlb += [q_lo] * n
            qub += [q_hi] * n
            held = 0.0 if ph.stiffness_mode == "constant" else np.inf
            hlb += [-held] * n
            hub += [held] * n
            lo, hi = _end_bounds(ph)
            jlb.append(lo)
            jub.append(hi)
        data = OcpData(
            x_init=self.initial_state(),
            params=self.params.vector(),
            weights=np.array(
                [1.0, 1.0, 1.0] + ([self.kind.direction] if self.kind.phases[-1].release else [])
            ),
            duration=self.duration,
            disturbance=self.disturbance,
            reference=self.reference,
            path_lb=np.array(lbs).T,
            path_ub=np.array(ubs).T,
            input_lb=np.array(qlb).T,
            input_ub=np.array(qub).T,
            soft_weight=1e4,
            phase_durations=self.phase_durations(),
            phase_duration_bounds=tuple(ph.duration_bounds for ph in self.kind.phases),
            junction_lb=np.array(jlb).T,
            junction_ub=np.array(jub).T,
            hold_lb=np.array(hlb)[None, :] if self._holds_any() else None,
            hold_ub=np.array(hub)[None, :] if self._holds_any() else None,
        )
        if self.free_initial:
            data.initial_lb, data.initial_ub = self._initial_row_bounds()
        return data

    def phase_report(self, sol) -> list[dict]:
        """Per phase: its start and end times [s], and θ, θ̇ and K_joint_eq at its end."""
        ends = np.cumsum(self.phase_intervals())
        starts = np.concatenate([[0], ends[:-1]])
        t = sol.times
        y = self.model.evaluate_outputs(
            sol.states,
            np.hstack([sol.inputs, sol.inputs[:, -1:]]),
            self.disturbance(t),
            self.params.vector(),
        )
        return [
            {
                "name": ph.name,
                "start": float(t[a]),
                "end": float(t[b]),
                "duration": float(t[b] - t[a]),
                "theta_end": float(sol.states[0, b]),
                "omega_end": float(sol.states[1, b]),
                "stiffness_eq_end": float(y["K_joint_eq"][b]),
            }
            for ph, a, b in zip(self.kind.phases, starts, ends, strict=True)
        ]


def _end_bounds(ph: Phase) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of `PHASE_END_ROWS` at the end of phase `ph` (±∞ where free)."""
    end = ph.end
    values = {
        "theta": end.theta,
        "omega": 0.0 if end.at_rest else end.omega,
        "omega_dot": 0.0 if end.at_rest else None,
        "log_stiffness_eq": None if end.stiffness is None else np.log(end.stiffness),
    }
    lo = np.array([-np.inf if values[n] is None else values[n] for n in PHASE_END_ROWS])
    hi = np.array([np.inf if values[n] is None else values[n] for n in PHASE_END_ROWS])
    return lo, hi


def make_ocp(kind, *args, **kwargs) -> JointOcp:
    """The problem object of a kind: a `PhasedOcp` for phases, else a `JointOcp`."""
    return (PhasedOcp if isinstance(kind, Phases) else JointOcp)(kind, *args, **kwargs)
