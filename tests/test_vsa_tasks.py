"""The classic VSA tasks beyond the paper (issue 13): the hammer (`max_velocity`) and periodic
orbits (`periodic`), each against closed forms or independent checks:

* a hammer whose oil cannot move (flow bound ~0) and without damping is a spring released from
  rest: its energy at release equals its stored energy, and the variable and constant modes
  coincide;
* the constant mode holds K_joint_eq at one level; the level the solver picks is no worse than
  any fixed level of a sweep;
* the free oscillation of the undamped joint at constant oil is a periodic orbit with no oil
  moved, and the periodic kind finds it;
* a variable stiffness needs no more oil per cycle than the best constant one; the orbit
  closes to solver tolerance and every table re-simulates.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from bmvsa_ocp import spec
from bmvsa_ocp.models.joint import equilibrium_state
from bmvsa_ocp.ocp.kinds import MaxVelocity, Periodic
from bmvsa_ocp.ocp.problems import JointOcp, TranscriptionSettings
from bmvsa_ocp.ocp.result import evaluate
from bmvsa_ocp.params import JointParameters, Limits
from bmvsa_ocp.runner import run_batch
from bmvsa_ocp.signals import Sine, Table
from bmvsa_ocp.spec import SpecError
from bmvsa_ocp.verify import resimulation_ok

HALF_PI = math.pi / 2
#: a hammer head on the link (as problems/vsa_hammer.yaml): Table I's joint alone (J = 4.6e-3
#: kg m²) swings at 40 Hz, beyond what a 60-interval test grid resolves
HEAD = JointParameters(link_inertia=0.02)
UNDAMPED = replace(HEAD, viscous_damping=0.0)


def _solve(kind, params=HEAD, limits=None, intervals=60):
    """Solve one problem and evaluate it (table, metrics, verdict)."""
    ocp = JointOcp(kind, params, limits or Limits(), TranscriptionSettings(intervals=intervals))
    dc = ocp.build()
    sol, data = ocp.solve(dc)
    assert sol.success, sol.status
    return evaluate("case", ocp, ocp.model, sol, replace(data, x_init=sol.states[:, 0]))


def _hammer(**fields) -> MaxVelocity:
    base = {"kind": "max_velocity", "theta_start": HALF_PI - 0.3, "theta_release": HALF_PI}
    return MaxVelocity(**{**base, "duration": 0.3, **fields})


# ------------------------------------------------------------------------------ the hammer
def test_frozen_oil_hammer_is_a_released_spring_and_the_modes_coincide():
    """Oil that cannot move (q_max = 1e-12 m³/s), no damping, latched start: the link gains
    exactly the energy the springs held, ½ J θ̇(T)² = E(0) − V(T), and variable = constant."""
    frozen = Limits(flow_max=1e-12)
    runs = {
        mode: _solve(_hammer(stiffness_mode=mode, start="latched"), UNDAMPED, frozen)
        for mode in ("variable", "constant")
    }
    for res in runs.values():
        # a flow bound of 1e-12 m³/s is met to IPOPT's bound relaxation (1e-13 m³/s), not to
        # the table check's 1e-6 of q_max: the limits hold to that, the re-simulation agrees
        assert max(res.violations.values()) < 1e-12
        assert resimulation_ok(res.resim_errors, UNDAMPED, res.tolerances)
        model, X = res.ocp.model, res.solution.states
        U = np.zeros((model.nu, X.shape[1]))
        y = model.evaluate_outputs(X, U, np.zeros((1, X.shape[1])), UNDAMPED.vector())
        energy = np.asarray(y["energy"])
        kinetic = 0.5 * UNDAMPED.effective_inertia * X[1, -1] ** 2
        assert kinetic > 1.0  # joules: a real release
        assert abs(energy[-1] - energy[0]) < 1e-5 * kinetic
        assert res.metrics["release_speed"] > 0  # towards θ_release
        assert res.metrics["stiffness_eq_variation"] < 1e-6  # the oil did not move
    v_var, v_const = (runs[m].metrics["release_speed"] for m in ("variable", "constant"))
    assert v_var == pytest.approx(v_const, rel=1e-5)


def test_constant_mode_holds_one_level_and_the_solver_level_beats_fixed_levels(tmp_path):
    """The constant mode's K_joint_eq is one level along the whole table; the level the solver
    chooses (with the runner's re-solve from the best fixed level) is no worse than a sweep of
    fixed levels, and the variable mode no worse than the constant one."""
    doc = {
        "name": "hammer",
        "model": {"overrides": {"link_inertia": 0.02}},
        "transcription": {"intervals": 60},
        "problem": {
            "kind": "max_velocity",
            "theta_start": HALF_PI - 0.3,
            "theta_release": HALF_PI,
            "duration": 0.3,
        },
        "batch": {
            "cases": [
                {"name": "variable", "set": {}},
                {"name": "constant", "set": {"problem.stiffness_mode": "constant"}},
                *(
                    {
                        "name": f"K{k:g}",
                        "set": {"problem.stiffness_mode": "constant", "problem.stiffness_level": k},
                    }
                    for k in (40.0, 70.0, 100.0)
                ),
            ]
        },
        "output": {"plots": False},
    }
    path = tmp_path / "hammer.yaml"
    path.write_text(yaml.safe_dump(doc))
    report = run_batch(spec.load(path), tmp_path / "out", plots=False)
    rows = {r["case"]: r for r in report.rows}
    assert report.all_valid, report.failures
    for name in ("constant", "K40", "K70", "K100"):
        assert rows[name]["stiffness_eq_variation"] < 1e-6
    for k in (40.0, 70.0, 100.0):
        assert rows[f"K{k:g}"]["stiffness_level"] == pytest.approx(k, rel=1e-6)
    fixed = max(rows[f"K{k:g}"]["release_speed"] for k in (40.0, 70.0, 100.0))
    assert rows["constant"]["release_speed"] >= fixed * (1 - 1e-4)
    assert rows["variable"]["release_speed"] >= rows["constant"]["release_speed"] * (1 - 1e-4)
    assert rows["variable"]["release_speed_vs_constant"] >= 1 - 1e-4
    assert (tmp_path / "out" / "summary.csv").read_text().count("release_speed_vs_constant") == 1


def test_free_release_time_is_bounded_and_no_slower_than_a_fixed_one():
    """With `duration_max`, T is free in (0, duration_max] (to IPOPT's bound relaxation): the
    speed is at least that of a fixed T = 0.3 s, one choice of the free one."""
    fixed = _solve(_hammer(duration=0.3))
    free = _solve(_hammer(duration=None, duration_max=0.6, duration_guess=0.3))
    assert free.valid and fixed.valid
    assert 0 < free.metrics["duration"] <= 0.6 * (1 + 1e-7)
    assert free.metrics["release_speed"] >= fixed.metrics["release_speed"] * (1 - 1e-4)


# -------------------------------------------------------------------------- periodic orbits
def _free_oscillation(params: JointParameters, theta0: float, stiffness: float):
    """The undamped joint released from rest at θ0 with the oil of the equilibrium (π/2,
    stiffness): its period (two zero crossings of θ̇) and θ(t) over one period."""
    ocp = JointOcp(_hammer(), params)
    model = ocp.model
    x_eq = equilibrium_state(params, HALF_PI, stiffness, ocp.preload_force(), 0.0, ocp.components)
    x0 = x_eq.copy()
    x0[0], x0[1] = theta0, 0.0
    p, u, d = params.vector(), np.zeros(model.nu), np.zeros(model.nd)

    def rhs(_, x):
        return np.array(model.ode(x, u, d, p)).ravel()

    def turn(_, x):  # θ̇ = 0 going up: back at the starting turning point
        return x[1]

    turn.direction = 1.0
    sol = solve_ivp(rhs, (0, 2.0), x0, rtol=1e-12, atol=1e-12, events=turn, dense_output=True)
    period = float(sol.t_events[0][sol.t_events[0] > 1e-6][0])
    return period, x0, sol.sol


def test_free_oscillation_is_a_periodic_orbit_with_no_oil_moved():
    """θ_ref = the undamped joint's own free oscillation (period from the integration):
    the periodic kind tracks it without moving oil, and the orbit closes."""
    period, _x0, traj = _free_oscillation(UNDAMPED, HALF_PI - 0.05, 60.0)
    times = np.linspace(0.0, period, 401)
    reference = Table(type="table", times=times.tolist(), values=traj(times)[0].tolist())
    res = _solve(
        Periodic(kind="periodic", period=period, theta_ref=reference), UNDAMPED, intervals=100
    )
    assert res.status == "optimal", res.reason
    line_volume = UNDAMPED.hpa_volume
    assert res.metrics["oil_moved"] < 1e-4 * line_volume
    assert res.metrics["theta_rms_error"] < 1e-4
    assert res.metrics["periodicity_error"] < 1e-8
    # it found the oscillation's own oil: K_joint_eq of 60 N m/rad at π/2
    assert res.metrics["stiffness_level"] == pytest.approx(60.0, rel=1e-3)


def test_variable_stiffness_saves_oil_per_cycle_and_every_orbit_closes(tmp_path):
    """A damped swing at 1 Hz: every state periodic in both modes, both verified by the
    re-simulation, and the variable mode's objective and oil per cycle no larger."""
    doc = {
        "name": "swing",
        "transcription": {"intervals": 80},
        "problem": {
            "kind": "periodic",
            "period": 1.0,
            "theta_ref": {"type": "sine", "offset": HALF_PI, "amplitude": 0.3, "frequency": 1.0},
        },
        "batch": {"sweep": {"problem.stiffness_mode": ["variable", "constant"]}},
        "output": {"plots": False},
    }
    path = tmp_path / "swing.yaml"
    path.write_text(yaml.safe_dump(doc))
    report = run_batch(spec.load(path), tmp_path / "out", plots=False)
    assert report.all_valid, report.failures
    by_mode = {r.ocp.kind.stiffness_mode: r for r in report.results}
    for res in report.results:
        X = res.solution.states
        assert np.max(np.abs(X[:, -1] - X[:, 0]) / res.ocp.model.state_scale) < 1e-8
        assert res.status == "optimal"
    var, const = by_mode["variable"], by_mode["constant"]
    assert const.metrics["stiffness_eq_variation"] < 1e-6
    assert var.metrics["objective"] <= const.metrics["objective"] * (1 + 1e-6)
    row = next(r for r in report.rows if r["case"] == var.name)
    assert row["objective_saving_vs_constant"] >= -1e-6
    assert row["oil_saving_vs_constant"] == pytest.approx(
        1 - var.metrics["oil_moved"] / const.metrics["oil_moved"]
    )


def test_periodic_structure_frees_the_initial_state_and_closes_the_orbit():
    """A periodic problem without a pinned level: no initial rows, the periodic block."""
    kind = Periodic(
        kind="periodic",
        period=1.0,
        theta_ref=Sine(type="sine", offset=HALF_PI, amplitude=0.1, frequency=1.0),
    )
    assert JointOcp(kind).structure_key()[-1] == (
        ("initial_names", ()),
        ("release", False),
        ("hold_stiffness", False),
        ("periodic", True),
        ("time_cost", True),
    )


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("problem", "says"),
    [
        ({"duration": 0.3, "duration_max": 1.0}, "exactly one of duration"),
        ({"theta_release": HALF_PI - 0.3}, "must differ"),
        ({"initial": {"theta": 1.0}}, "unknown key"),
        ({"objective": "equilibrium"}, "unknown key"),
        ({"weights": {"theta": 1.0}}, "weights.flow only"),
        ({"stiffness_mode": "soft"}, "variable"),
    ],
)
def test_bad_hammer_fields_are_clear_errors(tmp_path, problem, says):
    doc = {
        "name": "bad",
        "transcription": {"intervals": 10},
        "problem": {
            "kind": "max_velocity",
            "theta_start": HALF_PI - 0.3,
            "theta_release": HALF_PI,
            "duration": 0.3,
            **problem,
        },
    }
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SpecError) as info:
        spec.load(path)
    assert info.value.file == str(path)
    assert info.value.path.startswith("problem")
    assert says in info.value.message


def test_periodic_stiffness_reference_needs_its_weight(tmp_path):
    doc = {
        "name": "bad",
        "problem": {
            "kind": "periodic",
            "period": 1.0,
            "theta_ref": HALF_PI,
            "stiffness_ref": 50.0,
        },
    }
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SpecError, match=r"weights\.stiffness > 0"):
        spec.load(path)


def test_codesign_of_a_hammer_is_refused_with_the_kind_named(tmp_path):
    doc = {
        "name": "bad",
        "problem": {
            "kind": "max_velocity",
            "theta_start": HALF_PI - 0.3,
            "theta_release": HALF_PI,
            "duration": 0.3,
        },
        "codesign": {"hpa_volume": {"min": 1e-4, "max": 3e-4}},
    }
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SpecError) as info:
        spec.load(path)
    assert info.value.path == "problem.kind"
    assert "'max_velocity'" in info.value.message
