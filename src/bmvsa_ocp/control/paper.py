"""The paper's controllers: the actuator-level model-based law (eq. 5–15) under the revolute
joint controller (RJC, Section IV), in two variants (docs/physics.md#the-papers-controller).

Both variants share the RJC and the design:
  • RJC: θ_d → x_j* by eq. 17 (x1* = x0 + r(θ_d − θ0), x2* = x0 − r(θ_d − θ0));
    K_joint,d → K_j* = K_joint,d / (2 r²) (eq. 19, equal split).
  • Position through a virtual spring, eq. 5: u_j* = −K_E (x_j − x_j*). Tension distribution
    (Section IV, "checking the sign of the generated moment and pulling from the corresponding
    cable"): the springs' joint moment τ* = r (u1* − u2*) = −2 K_E r² (θ − θ_d) is produced by
    the cable on its side only, F1* = F_pre + max(τ*, 0)/r, F2* = F_pre + max(−τ*, 0)/r, so no
    actuator is asked to push (F_pre: optional co-contraction, default 0; T_pre keeps the cables
    taut).
  • Force error e = u − u*, u the actuator's net pressure force (eq. 6), driven by ė = −|γ| e
    (eq. 7); stiffness through the mean pressure, e_p = (P1 + P2)/2 − P_ref (eq. 8), driven by
    ė_p = −|λ| e_p (eq. 9).

`paper` — eq. 10–15 as printed, with the smallest corrections that make them run:
  C1 (eq. 7, 9, Table I): γ = −70 and λ = −100 with ė = −γ e diverge; |γ|, |λ| are used.
  C2 (eq. 4, 12–14, sign convention): the paper's K = ∂F_p/∂x_p > 0 only holds for
     F_p = S (P1 − P2), which with eq. 1 would be an anti-restoring spring. With docs/physics.md's
     u = F = S (P2 − P1) (restoring, pulls the cable), the ẋ term of w_xp (eq. 14) changes
     sign and the first column of eq. 10 becomes [−P1², P2²]ᵀ.
  C3 (eq. 15, dimension): S² ẋ (P1² + P2²)/(2C) is not homogeneous with Ṗ_ref; S ẋ is used.
     The printed "+" in (P1² + P2²) is kept, although the model gives (P1² − P2²) (kept on
     purpose: it is what was printed; `exact` has the derived term).
  The approximate inverse (10)–(11), D = 1/(P1⁴ + P2⁴), is kept: exact only when P1 = P2.
  P_ref from K_j* = 2 S² P² / C (eq. 4 at P1 = P2).
`exact` — the same design derived symbolically from the actuator model (CasADi jacobians of F
  and of the mean pressure along ẋ, q), the 2×2 flow map inverted exactly, and P_ref chosen so
  that eq. 4 gives K_j* *with* the force u* applied (P̄² = K C/(2 S²) − (u*/S)²/4), saturated
  below at P̄ = |u*|/(2S) + P0 so that the lower chamber stays at or above the precharge pressure
  P0 = C/v0 (its gas volume within v0). Where the floor binds (a low K_j*, or u*² ≥ 2 K_j* C) the
  force has priority — it balances the load and keeps the cables taut — and the stiffness
  obtained is above K_j*. In continuous time ė = −|γ| e and ė_p = −|λ| e_p then hold exactly.
The controller's model is isothermal Table I (the plant may differ: see the simulator).

Objective (an extension of the paper). `position` is the paper's design: the virtual springs'
gain K_E is the constant of Table I (2500 N/m), so an external moment meets 2 K_E r² (11.4 N m/rad
with Table I) whatever K_joint,d is. `equilibrium` chooses the virtual spring from the stiffness
reference, K_E = K_j* = K_joint,d/(2 r²), i.e. 2 K_E r² = K_joint,d: the force loop then asks for
the force the gas springs give by themselves, and a slow moment meets the commanded stiffness.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from bmvsa_ocp.control.base import ControlOutput, Measurement
from bmvsa_ocp.control.screening import FaultScreen
from bmvsa_ocp.models.actuator import actuator_state
from bmvsa_ocp.models.gas import gas_volume
from bmvsa_ocp.models.kinematics import added_oil, piston_positions, piston_velocities
from bmvsa_ocp.ocp.kinds import OBJECTIVES
from bmvsa_ocp.params import PARAMETER_NAMES, JointParameters, PaperGains

VARIANTS = ("paper", "exact")
_DIFF_STEP = 1e-4  # s, central differences of the (analytic) reference signals


def _exact_flow_law() -> ca.Function:
    """z = [x, ẋ, va1, va2, u*, u̇*, P_ref, Ṗ_ref, |γ|, |λ|], p → [q1, q2, e, e_p]: the exact
    inverse, for both actuators in one call (z: 10 × 2)."""
    x, xd, va1, va2 = (ca.SX.sym(n) for n in ("x", "xd", "va1", "va2"))
    us, usd, pr, prd, g, lam = (ca.SX.sym(n) for n in ("us", "usd", "pr", "prd", "g", "lam"))
    q = ca.SX.sym("q", 2)
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    a = actuator_state(x, va1, va2, p, "isothermal")
    s, sdot = ca.vertcat(x, va1, va2), ca.vertcat(xd, q)
    force_rate = ca.jtimes(a["F"], s, sdot)  # affine in q
    mean_rate = ca.jtimes((a["P1"] + a["P2"]) / 2, s, sdot)
    rates = ca.vertcat(force_rate, mean_rate)
    A = ca.jacobian(rates, q)
    b0 = ca.substitute(rates, q, ca.DM.zeros(2))
    e, ep = a["F"] - us, (a["P1"] + a["P2"]) / 2 - pr
    target = ca.vertcat(-g * e + usd, -lam * ep + prd)
    flows = ca.solve(A, target - b0)
    z = ca.vertcat(x, xd, va1, va2, us, usd, pr, prd, g, lam)
    law = ca.Function("exact_flow_law", [z, p], [ca.vertcat(flows, e, ep)])
    return law.map(2)


@dataclass(frozen=True)
class JointReference:
    """θ_d(t) and K_joint,d(t): callables of a time array."""

    theta: object
    stiffness: object

    def values(self, t: float) -> tuple[float, float, float, float]:
        """θ_d, θ̇_d, K_d, K̇_d at t (derivatives by central differences)."""
        ts = np.array([t - _DIFF_STEP, t, t + _DIFF_STEP])
        th = np.asarray(self.theta(ts), dtype=float)
        k = np.asarray(self.stiffness(ts), dtype=float)
        return th[1], (th[2] - th[0]) / (2 * _DIFF_STEP), k[1], (k[2] - k[0]) / (2 * _DIFF_STEP)


class PaperController:
    """RJC + two actuator-level controllers (eq. 5–15); `variant` is `paper` or `exact`."""

    signal_names = (
        "x1_ref",
        "x2_ref",
        "K1_ref",
        "K2_ref",
        "F1_ref",
        "F2_ref",
        "P_ref1",
        "P_ref2",
        "e1",
        "e2",
        "ep1",
        "ep2",
    )

    def __init__(
        self,
        reference: JointReference,
        params: JointParameters | None = None,
        gains: PaperGains | None = None,
        variant: str = "exact",
        sample_time: float = 1e-3,
        preload_force: float = 0.0,
        name: str | None = None,
        objective: str = "position",
        screen: FaultScreen | None = None,
    ) -> None:
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        self.objective = objective
        self.reference = reference
        self.params = params or JointParameters()
        self.gains = gains or PaperGains()
        self.variant = variant
        self.sample_time = sample_time
        self.preload_force = preload_force
        self.name = name or variant
        self._p = self.params.vector()
        self._law = _exact_flow_law() if variant == "exact" else None
        #: fault diagnosis between the sensors, the law and the valves (`control.screening`)
        self.screen = screen

    def reset(self, measurement: Measurement) -> None:
        """The law is stateless; a fault screen starts afresh."""
        if self.screen is not None:
            self.screen.reset()

    @property
    def fault_events(self) -> list:
        """The faults detected in this run (`control.diagnosis.FaultEvent`)."""
        return self.screen.events if self.screen is not None else []

    # ------------------------------------------------------------------- RJC
    def _rjc(self, m: Measurement):
        """Per-actuator references: x*, ẋ*, K*, K̇*, F*, Ḟ* (tuples over j = 1, 2)."""
        r = self.params.pulley_radius
        th_d, thd_d, k_d, kd_d = self.reference.values(m.t)
        x_ref = piston_positions(th_d, self._p)  # eq. 17
        xd_ref = piston_velocities(thd_d, self._p)
        k_ref, kd_ref = k_d / (2 * r**2), kd_d / (2 * r**2)
        # the virtual springs' gain K_E: the paper's constant, or (`equilibrium`) the actuator
        # stiffness target K_j* itself, so that their joint moment is −K_d (θ − θ_d)
        k_e, kd_e = (
            (k_ref, kd_ref) if self.objective == "equilibrium" else (self.gains.spring_gain, 0)
        )
        tau = -2 * k_e * r**2 * (m.theta - th_d)  # moment of the two virtual springs (eq. 5)
        tau_d = -2 * r**2 * (k_e * (m.omega - thd_d) + kd_e * (m.theta - th_d))
        f_ref = (self.preload_force + max(tau, 0.0) / r, self.preload_force + max(-tau, 0.0) / r)
        fd_ref = (tau_d / r if tau > 0 else 0.0, -tau_d / r if tau < 0 else 0.0)
        return x_ref, xd_ref, (k_ref, k_ref), (kd_ref, kd_ref), f_ref, fd_ref

    # ------------------------------------------------------- actuator level
    def _paper_law(self, P1, P2, xd, u, us, usd, k_ref, kd_ref):
        """Eq. 10–15 with corrections C1–C3 (module docstring)."""
        p, g = self.params, self.gains
        S, C = p.piston_area, p.gas_constant
        gamma, lam = abs(g.gamma), abs(g.lam)
        p_ref = np.sqrt(k_ref * C / (2 * S**2))
        pd_ref = kd_ref * C / (4 * S**2 * p_ref)
        e = u - us  # eq. 6
        ep = (P1 + P2) / 2 - p_ref  # eq. 8
        w_xp = S**2 * xd / C * (P1**2 + P2**2) + usd  # eq. 14, C2
        w_p = S * xd / (2 * C) * (P1**2 + P2**2) - pd_ref  # eq. 15, C3
        b_xp = C / S * (-gamma * e + w_xp)  # eq. 12
        b_p = -2 * C * (lam * ep + w_p)  # eq. 13
        D = 1.0 / (P1**4 + P2**4)  # eq. 11
        q1 = -(P1**2) * D * b_xp + P1**2 * D * b_p  # eq. 10, C2
        q2 = P2**2 * D * b_xp + P2**2 * D * b_p
        return q1, q2, e, ep, p_ref

    def _exact_inputs(self, P1, P2, x, xd, us, usd, k_ref, kd_ref) -> list[float]:
        """One column of the exact law's input: oil volumes estimated from the gauges through
        the controller's gas law, P_ref such that eq. 4 gives K* with the force u* applied.

        P_ref is saturated below at |Δp|/2 + P0 (Δp = u*/S, P0 = C/v0): the lower chamber never
        drops below the precharge pressure (its gas volume would exceed v0, the accumulator).
        Where that floor binds — a low K*, or F*² ≥ 2 K* C — the force has priority (it balances
        the load and keeps the cables taut) and the stiffness obtained is above K*."""
        p, g = self.params, self.gains
        S, C, v0 = p.piston_area, p.gas_constant, p.hpa_volume
        v1, v2 = gas_volume(P1, C, v0, 1.0), gas_volume(P2, C, v0, 1.0)
        va1, va2 = added_oil(x, v1, v2, self._p)  # eq. 3
        dp, dpd = us / S, usd / S
        p_stiff = np.sqrt(max(k_ref * C / (2 * S**2) - dp**2 / 4, 0.0))
        p_floor = abs(dp) / 2 + p.precharge_pressure
        if p_stiff >= p_floor:
            p_ref = p_stiff
            pd_ref = (kd_ref * C / (2 * S**2) - dp * dpd / 2) / (2 * p_ref)
        else:
            p_ref = p_floor
            pd_ref = np.sign(dp) * dpd / 2
        return [x, xd, va1, va2, us, usd, p_ref, pd_ref, abs(g.gamma), abs(g.lam)]

    def step(self, m: Measurement) -> ControlOutput:
        """One sample of the paper's controller: the RJC's piston and stiffness references, then the
        position and mean-pressure loops (eq. 5–15) give the four flows (with a fault screen,
        from the screened measurement, and as `FaultScreen.command` passes them on)."""
        if self.screen is not None:
            m = self.screen.screen(m)
        S = self.params.piston_area
        x_ref, _, k_ref, kd_ref, f_ref, fd_ref = self._rjc(m)
        pos = piston_positions(m.theta, self._p)  # eq. 17
        vel = piston_velocities(m.omega, self._p)
        flows, sig = [], {}
        if self.variant == "exact":
            z = np.array(
                [
                    self._exact_inputs(
                        m.pressures[2 * j],
                        m.pressures[2 * j + 1],
                        pos[j],
                        vel[j],
                        f_ref[j],
                        fd_ref[j],
                        k_ref[j],
                        kd_ref[j],
                    )
                    for j in range(2)
                ]
            ).T
            res = np.array(self._law(z, self._p))
            outs = [(*res[:, j], z[6, j]) for j in range(2)]
        else:
            outs = [
                self._paper_law(
                    m.pressures[2 * j],
                    m.pressures[2 * j + 1],
                    vel[j],
                    S * (m.pressures[2 * j + 1] - m.pressures[2 * j]),
                    f_ref[j],
                    fd_ref[j],
                    k_ref[j],
                    kd_ref[j],
                )
                for j in range(2)
            ]
        for j in range(2):
            q1, q2, e, ep, p_ref = outs[j]
            flows += [q1, q2]
            n = j + 1
            sig.update(
                {
                    f"x{n}_ref": x_ref[j],
                    f"K{n}_ref": k_ref[j],
                    f"F{n}_ref": f_ref[j],
                    f"P_ref{n}": p_ref,
                    f"e{n}": e,
                    f"ep{n}": ep,
                }
            )
        flows = np.array(flows)
        if self.screen is not None:
            flows = self.screen.command(flows)
        return ControlOutput(flows, sig)
