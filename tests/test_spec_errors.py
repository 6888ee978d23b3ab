"""Bad problem files: one clear message (file, key path, what is expected), exit code 2, nothing
written — and no traceback, whatever the file holds (the issue's list, one test each, plus a
property test over random mutations of valid files)."""

from __future__ import annotations

import copy
import math
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bmvsa_ocp import cli, spec
from bmvsa_ocp.spec import SpecError

#: A small valid point-to-point problem: 10 intervals, so even a solve would be quick.
BASE = {
    "name": "base",
    "transcription": {"intervals": 10},
    "problem": {
        "kind": "point_to_point",
        "duration": 0.5,
        "theta_start": math.pi / 2,
        "theta_end": math.pi / 2 + 0.2,
        "stiffness": 100.0,
    },
}

TRACKING = {
    "name": "track",
    "model": {"parameters": "lugo2019", "gas_law": "isothermal", "overrides": {"link_mass": 0.0}},
    "limits": {"flow_max": 3.3e-5, "tension_min": 0.0},
    "transcription": {"points": "radau", "degree": 3, "intervals": 10},
    "problem": {
        "kind": "tracking",
        "duration": 1.0,
        "theta_ref": {"type": "sine", "offset": math.pi / 2, "amplitude": 0.2, "frequency": 0.5},
        "stiffness_ref": {"type": "table", "times": [0.0, 0.5, 1.0], "values": [50, 80, 60]},
        "tau_ext": {"type": "step", "time": 0.5, "before": 0.0, "after": 0.1},
        "weights": {"theta": 100.0, "stiffness": 10.0, "flow": 1e-3},
        "initial": {"preload_force": 3.0},
    },
    "output": {"plots": False},
}

MINIMUM_TIME = {
    "transcription": {"intervals": 10},
    "problem": {
        "kind": "minimum_time",
        "theta_start": math.pi / 2,
        "theta_end": math.pi / 2,
        "stiffness_start": 30.0,
        "stiffness_end": 200.0,
        "duration_guess": 2.0,
    },
    "batch": {
        "cases": [
            {"name": "stiffen", "set": {}},
            {"name": "soften", "set": {"problem.stiffness_end": 40.0}},
        ]
    },
}

SWEEP = {
    **copy.deepcopy(BASE),
    "batch": {"sweep": {"problem.stiffness": [50.0, 150.0], "problem.duration": [0.5, 1.0]}},
}

VALID_DOCUMENTS = (BASE, TRACKING, MINIMUM_TIME, SWEEP)

DELETE = object()


def mutated(base: dict = BASE, **changes) -> dict:
    """A copy of `base` with dotted key paths (`__` for `.`) set, or removed with DELETE."""
    doc = copy.deepcopy(base)
    for dotted, value in changes.items():
        *parents, leaf = dotted.split("__")
        node = doc
        for key in parents:
            node = node.setdefault(key, {})
        if value is DELETE:
            del node[leaf]
        else:
            node[leaf] = value
    return doc


def write(tmp_path: Path, content, name: str = "problem.yaml") -> Path:
    """A problem file from a document (dumped as YAML), text, or bytes."""
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content, encoding="utf-8")
    else:
        path.write_text(yaml.safe_dump(content, sort_keys=False), encoding="utf-8")
    return path


def assert_bad_input(capsys, tmp_path: Path, file: Path, key_path: str, *expected: str) -> str:
    """`solve` exits 2, writes nothing and prints one message with the file, the key path and
    the hints in `expected`; `spec.load` raises a SpecError with that `.path`."""
    with pytest.raises(SpecError) as info:
        spec.load(file)
    assert info.value.path == key_path
    assert str(info.value) == (
        f"{file}: {key_path}: {info.value.message}" if key_path else f"{file}: {info.value.message}"
    )

    out_dir = tmp_path / "out"
    before = sorted(tmp_path.rglob("*"))
    capsys.readouterr()
    code = cli.main(["solve", str(file), "--out", str(out_dir)])
    captured = capsys.readouterr()
    assert code == cli.EXIT_BAD_INPUT == 2
    assert not out_dir.exists(), "nothing may be written for bad input"
    assert sorted(tmp_path.rglob("*")) == before
    err = " ".join(captured.err.split())  # undo any terminal line wrapping
    assert "Traceback" not in err
    assert err.count("error:") == 1, err
    assert file.name in err
    assert key_path in err
    for hint in expected:
        assert hint in err, f"{hint!r} not in {err!r}"
    return err


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    """Run from the test's directory: a stray default `results/` would show up there."""
    monkeypatch.chdir(tmp_path)


# ---------------------------------------------------------------------- the valid bases
@pytest.mark.parametrize("doc", VALID_DOCUMENTS, ids=["p2p", "tracking", "min_time", "sweep"])
def test_base_documents_are_valid(tmp_path, capsys, doc):
    file = write(tmp_path, doc)
    assert cli.main(["validate", str(file)]) == 0
    assert "valid" in capsys.readouterr().out


# ---------------------------------------------------------------- the issue's error list
def test_malformed_yaml(tmp_path, capsys):
    file = write(tmp_path, "problem:\n  kind: [point_to_point\n  duration: 0.5\n")
    assert_bad_input(capsys, tmp_path, file, "line 3, column 11", "malformed YAML", "expected ','")


def test_unknown_key(tmp_path, capsys):
    file = write(tmp_path, mutated(problem__stifness=100.0))
    assert_bad_input(capsys, tmp_path, file, "problem.stifness", "unknown key")


def test_unknown_top_level_section(tmp_path, capsys):
    file = write(tmp_path, mutated(solver={"name": "ipopt"}))
    assert_bad_input(capsys, tmp_path, file, "solver", "unknown key")


def test_wrong_type(tmp_path, capsys):
    file = write(tmp_path, mutated(problem__duration="fast"))
    assert_bad_input(capsys, tmp_path, file, "problem.duration", "valid number", "'fast'")


def test_wrong_type_integer(tmp_path, capsys):
    file = write(tmp_path, mutated(transcription__intervals=10.5))
    assert_bad_input(capsys, tmp_path, file, "transcription.intervals", "valid integer")


def test_missing_required_field(tmp_path, capsys):
    file = write(tmp_path, mutated(problem__duration=DELETE))
    assert_bad_input(capsys, tmp_path, file, "problem.duration", "required field is missing")


def test_missing_problem_section(tmp_path, capsys):
    file = write(tmp_path, mutated(problem=DELETE))
    assert_bad_input(capsys, tmp_path, file, "problem", "required field is missing")


def test_negative_volume(tmp_path, capsys):
    file = write(tmp_path, mutated(model={"overrides": {"hpa_volume": -1.5e-4}}))
    assert_bad_input(
        capsys, tmp_path, file, "model.overrides.hpa_volume", "greater than 0", "-0.00015"
    )


def test_zero_volume(tmp_path, capsys):
    file = write(tmp_path, mutated(model={"overrides": {"hpa_volume": 0}}))
    assert_bad_input(capsys, tmp_path, file, "model.overrides.hpa_volume", "greater than 0")


def test_negative_gas_volume_limit(tmp_path, capsys):
    file = write(tmp_path, mutated(limits={"gas_volume_min": -1e-5}))
    assert_bad_input(capsys, tmp_path, file, "limits.gas_volume_min", "greater than 0")


def test_v_min_not_below_v_max(tmp_path, capsys):
    file = write(tmp_path, mutated(limits={"gas_volume_min": 2e-4, "gas_volume_max": 1e-4}))
    assert_bad_input(capsys, tmp_path, file, "limits.gas_volume_min", "must be < gas_volume_max")


def test_v_min_equal_to_v_max(tmp_path, capsys):
    file = write(tmp_path, mutated(limits={"gas_volume_min": 1e-4, "gas_volume_max": 1e-4}))
    assert_bad_input(capsys, tmp_path, file, "limits.gas_volume_min", "must be < gas_volume_max")


def test_v_min_above_default_v_max(tmp_path, capsys):
    """Only v_min given, above the default v_max = v0 = 1.5e-4 m³."""
    file = write(tmp_path, mutated(limits={"gas_volume_min": 2e-4}))
    assert_bad_input(capsys, tmp_path, file, "limits.gas_volume_min", "must be < gas_volume_max")


def test_initial_state_outside_limits(tmp_path, capsys):
    """An initial stiffness of 1000 N m/rad needs gas volumes below v_min (range 17.3–276.8)."""
    file = write(tmp_path, mutated(problem__initial={"stiffness": 1000.0}))
    assert_bad_input(
        capsys, tmp_path, file, "problem.initial.stiffness", "reachable range", "276.8", "1000"
    )


def test_unknown_problem_kind(tmp_path, capsys):
    file = write(tmp_path, mutated(problem__kind="fastest_path"))
    assert_bad_input(
        capsys,
        tmp_path,
        file,
        "problem.kind",
        "unknown kind 'fastest_path'",
        "expected one of",
        "point_to_point",
    )


def test_missing_problem_kind(tmp_path, capsys):
    file = write(tmp_path, mutated(problem__kind=DELETE))
    assert_bad_input(capsys, tmp_path, file, "problem.kind", "required field", "tracking")


def test_missing_file(tmp_path, capsys):
    file = tmp_path / "no_such_problem.yaml"
    assert_bad_input(capsys, tmp_path, file, "", "file not found")


# -------------------------------------------------------------------- file-level errors
def test_top_level_is_a_list(tmp_path, capsys):
    file = write(tmp_path, "- problem: {kind: point_to_point}\n- name: x\n")
    assert_bad_input(capsys, tmp_path, file, "", "expected a mapping", "got list")


def test_empty_file(tmp_path, capsys):
    file = write(tmp_path, "")
    assert_bad_input(capsys, tmp_path, file, "", "expected a mapping", "got nothing")


def test_comments_only_file(tmp_path, capsys):
    file = write(tmp_path, "# nothing here yet\n")
    assert_bad_input(capsys, tmp_path, file, "", "expected a mapping", "got nothing")


def test_binary_file(tmp_path, capsys):
    file = write(tmp_path, b"\x89PNG\r\n\x1a\n\x00\xff\xfe\xfd" * 8, name="problem.png")
    assert_bad_input(capsys, tmp_path, file, "", "cannot read file", "utf-8")


def test_latin1_file(tmp_path, capsys):
    file = write(tmp_path, "description: Gelenksteifigkeit \xfcber alles\n".encode("latin-1"))
    assert_bad_input(capsys, tmp_path, file, "", "cannot read file", "utf-8")


def test_directory_instead_of_file(tmp_path, capsys):
    folder = tmp_path / "problems.yaml"
    folder.mkdir()
    assert_bad_input(capsys, tmp_path, folder, "", "cannot read file")


def test_yaml_with_python_tag(tmp_path, capsys):
    """safe loading: a Python object tag is refused, never constructed."""
    file = write(tmp_path, "problem: !!python/object/apply:os.system ['echo hi']\n")
    assert_bad_input(
        capsys, tmp_path, file, "line 1, column 10", "malformed YAML", "python/object/apply"
    )


def test_deeply_nested_yaml(tmp_path, capsys):
    file = write(tmp_path, "[" * 50_000 + "]" * 50_000)
    assert_bad_input(capsys, tmp_path, file, "", "malformed YAML", "nested too deeply")


def test_non_string_key(tmp_path, capsys):
    doc = mutated()
    doc[7] = "seven"
    file = write(tmp_path, doc)
    assert_bad_input(capsys, tmp_path, file, "[7]", "Keys should be strings")


# --------------------------------------------------------------- values and cross-checks
# (document, key path, hints)
VALUE_ERRORS = {
    "signal_unknown_type": (
        mutated(problem__stiffness={"type": "wobble", "value": 3.0}),
        "problem.stiffness.type",
        ("unknown type 'wobble'", "'table'"),
    ),
    "signal_missing_type": (
        mutated(problem__tau_ext={"value": 0.1}),
        "problem.tau_ext.type",
        ("required field is missing", "'constant'"),
    ),
    "signal_unknown_field": (
        mutated(problem__tau_ext={"type": "step", "time": 0.2, "after": 0.1, "befor": 0.0}),
        "problem.tau_ext.befor",
        ("unknown key",),
    ),
    "signal_wrong_field_type": (
        mutated(problem__tau_ext={"type": "constant", "value": "high"}),
        "problem.tau_ext.value",
        ("valid number",),
    ),
    "table_times_not_increasing": (
        mutated(problem__tau_ext={"type": "table", "times": [0, 0.3, 0.3], "values": [0, 1, 2]}),
        "problem.tau_ext.times",
        ("strictly increasing",),
    ),
    "table_times_decreasing": (
        mutated(problem__stiffness={"type": "table", "times": [1, 0], "values": [50, 60]}),
        "problem.stiffness.times",
        ("strictly increasing",),
    ),
    "table_lengths_differ": (
        mutated(problem__tau_ext={"type": "table", "times": [0, 1], "values": [0, 1, 2]}),
        "problem.tau_ext",
        ("differ in length",),
    ),
    "ramp_backwards": (
        mutated(
            problem__tau_ext={"type": "ramp", "start_time": 1, "end_time": 0, "start": 0, "end": 1}
        ),
        "problem.tau_ext",
        ("end_time must be greater than start_time",),
    ),
    "signal_as_list": (
        mutated(problem__stiffness=[50, 60]),
        "problem.stiffness",
        ("valid dictionary",),
    ),
    "tracking_signal_in_nested_kind": (
        mutated(TRACKING, problem__theta_ref={"type": "sine", "amplitude": 0.1, "frequency": 0}),
        "problem.theta_ref.frequency",
        ("greater than 0",),
    ),
    "zero_hpa_volume": (
        mutated(model={"overrides": {"hpa_volume": 0.0}}),
        "model.overrides.hpa_volume",
        ("greater than 0",),
    ),
    "negative_piston_area": (
        mutated(model={"overrides": {"piston_area": -3.776e-4}}),
        "model.overrides.piston_area",
        ("greater than 0",),
    ),
    "unknown_override": (
        mutated(model={"overrides": {"spring_rate": 10.0}}),
        "model.overrides.spring_rate",
        ("unknown key",),
    ),
    "unknown_parameter_set": (
        mutated(model={"parameters": "lugo2020"}),
        "model.parameters",
        ("unknown parameter set 'lugo2020'", "known", "lugo2019"),
    ),
    "unknown_gas_law": (
        mutated(model={"gas_law": "adiabatic"}),
        "model.gas_law",
        ("'isothermal'", "'thermal'"),
    ),
    "grid_typo_is_refused_before_building": (  # issue 13: step 1e-8 is 10^8 intervals
        mutated(transcription={"step": 1e-8}),
        "transcription.step",
        ("intervals", "variables", "max_variables"),
    ),
    "refine_negative_rounds": (  # issue 13, item 4: mesh refinement
        mutated(transcription__refine={"max_rounds": -1}),
        "transcription.refine.max_rounds",
        ("greater than or equal to 0", "got -1"),
    ),
    "refine_fractional_rounds": (
        mutated(transcription__refine={"max_rounds": 1.5}),
        "transcription.refine.max_rounds",
        ("valid integer", "got 1.5"),
    ),
    "refine_tolerance_above_one": (
        mutated(transcription__refine={"tolerance": 2.0}),
        "transcription.refine.tolerance",
        ("(0, 1]", "re-simulation", "got 2.0"),
    ),
    "refine_tolerance_zero": (
        mutated(transcription__refine={"tolerance": 0.0}),
        "transcription.refine.tolerance",
        ("greater than 0",),
    ),
    "refine_unknown_key": (
        mutated(transcription__refine={"max_round": 2}),
        "transcription.refine.max_round",
        ("unknown key",),
    ),
    "refine_not_a_mapping": (
        mutated(transcription__refine=3),
        "transcription.refine",
        ("valid dictionary", "got 3"),
    ),
    "polytropic_law_is_retired": (
        mutated(model={"gas_law": "polytropic"}),
        "model.gas_law",
        ("retired", "adiabatic", "thermal_time_constant"),
    ),
    "polytropic_exponent_has_no_law": (
        mutated(model={"overrides": {"polytropic_exponent": 1.4}}),
        "model.overrides.polytropic_exponent",
        ("expected 1", "retired"),
    ),
    "thermal_needs_time_constant": (
        mutated(model={"gas_law": "thermal"}),
        "model",
        ("thermal_time_constant",),
    ),
    "orifice_valve_needs_supply_pressure": (
        mutated(model={"valve": {"type": "orifice", "rated_flow": 3.3e-5}}),
        "model.valve.supply_pressure",
        ("required",),
    ),
    "friction_breakaway_below_coulomb": (
        mutated(model={"friction": {"coulomb": 20.0, "stribeck": 10.0}}),
        "model.friction",
        ("must be ≥ coulomb",),
    ),
    "hose_half_described": (
        mutated(model={"line": {"length": 1.0}}),
        "model.line",
        ("length and diameter",),
    ),
    "elastic_cable_needs_link_inertia": (
        mutated(model={"cable": {"stiffness": 1.0e5}}),
        "model.cable",
        ("link_inertia > 0",),
    ),
    "gas_volume_max_above_hpa_volume": (
        mutated(limits={"gas_volume_max": 2e-4}),
        "limits.gas_volume_max",
        ("must not exceed the HPA volume", "0.00015"),
    ),
    "gas_volume_max_above_overridden_hpa_volume": (
        mutated(model={"overrides": {"hpa_volume": 1e-4}}, limits={"gas_volume_max": 1.2e-4}),
        "limits.gas_volume_max",
        ("must not exceed the HPA volume", "0.0001"),
    ),
    "stroke_limits_reversed": (
        mutated(limits={"stroke_min": 0.1, "stroke_max": 0.05}),
        "limits.stroke_min",
        ("must be < stroke_max",),
    ),
    "pressure_max_below_any_state": (
        mutated(limits={"pressure_max": 1.0e6}),
        "limits.pressure_max",
        ("expected at least", "2e+06"),
    ),
    "initial_stiffness_above_the_pressure_cap": (  # P_max caps the reachable stiffness too
        mutated(limits={"pressure_max": 2.5e6}, problem__initial={"stiffness": 150.0}),
        "problem.initial.stiffness",
        ("reachable range",),
    ),
    "initial_stiffness_too_low": (
        mutated(problem__initial={"stiffness": 5.0}),
        "problem.initial.stiffness",
        ("reachable range", "17.3"),
    ),
    "initial_stiffness_not_positive": (
        mutated(problem__initial={"stiffness": 0.0}),
        "problem.initial.stiffness",
        ("greater than 0",),
    ),
    "initial_theta_outside_stroke": (
        mutated(problem__initial={"theta": 4.0}),
        "problem.initial.theta",
        ("outside the stroke", "[0.0, 0.15] m"),
    ),
    "theta_start_outside_stroke": (
        mutated(problem__theta_start=-0.5),
        "problem.theta_start",
        ("outside the stroke",),
    ),
    "tracking_theta_ref_outside_stroke": (
        mutated(TRACKING, problem__theta_ref=5.0),
        "problem.theta_ref",
        ("outside the stroke",),
    ),
    "negative_stiffness_target": (
        mutated(problem__stiffness=-3.0),
        "problem.stiffness",
        ("> 0 N m/rad", "-3"),
    ),
    "zero_stiffness_target": (
        mutated(problem__stiffness=0),
        "problem.stiffness",
        ("> 0 N m/rad",),
    ),
    "stiffness_reference_dips_below_zero": (
        mutated(
            TRACKING,
            problem__stiffness_ref={
                "type": "sine",
                "offset": 20.0,
                "amplitude": 30.0,
                "frequency": 0.5,
            },
        ),
        "problem.stiffness_ref",
        ("> 0 N m/rad", "-10"),
    ),
    "negative_preload": (
        mutated(problem__initial={"preload_force": -1.0}),
        "problem.initial.preload_force",
        ("greater than or equal to 0",),
    ),
    "infinite_duration": (
        mutated(problem__duration=math.inf),
        "problem.duration",
        ("expected a finite number", "inf"),
    ),
    "nan_in_a_list": (
        mutated(
            TRACKING,
            problem__stiffness_ref={"type": "table", "times": [0, 1], "values": [50, math.nan]},
        ),
        "problem.stiffness_ref.values[1]",
        ("expected a finite number", "nan"),
    ),
    "integer_too_large_for_a_float": (
        mutated(problem__stiffness=10**400),
        "problem.stiffness",
        ("expected a finite number",),
    ),
    "extreme_parameter_magnitude": (
        mutated(model={"overrides": {"piston_area": 1e200}}),
        "model.overrides",
        ("computable range", "SI units"),
    ),
    "zero_duration": (
        mutated(problem__duration=0),
        "problem.duration",
        ("greater than 0",),
    ),
    "transcription_step_negative": (
        mutated(transcription={"step": -0.004}),
        "transcription.step",
        ("greater than 0",),
    ),
    "transcription_degree_too_high": (
        mutated(transcription={"degree": 9}),
        "transcription.degree",
        ("less than or equal to 5",),
    ),
    "transcription_unknown_points": (
        mutated(transcription={"points": "gauss"}),
        "transcription.points",
        ("'radau'", "'legendre'"),
    ),
    "minimum_time_varying_moment": (
        mutated(MINIMUM_TIME, problem__tau_ext={"type": "step", "time": 0.5, "after": 0.1}),
        "problem",
        ("constant tau_ext",),
    ),
    "bad_problem_name": (
        mutated(name="my problem/v2"),
        "name",
        ("should match pattern",),
    ),
}


@pytest.mark.parametrize(("doc", "key_path", "hints"), VALUE_ERRORS.values(), ids=VALUE_ERRORS)
def test_value_error(tmp_path, capsys, doc, key_path, hints):
    file = write(tmp_path, doc)
    assert_bad_input(capsys, tmp_path, file, key_path, *hints)


# -------------------------------------------------------------------------------- batches
BATCH_ERRORS = {
    "negative_sweep_value": (
        mutated(batch={"sweep": {"problem.stiffness": [50, -3]}}),
        "batch case 'stiffness=-3': problem.stiffness",
        ("> 0 N m/rad",),
    ),
    "sweep_value_of_wrong_type": (
        mutated(batch={"sweep": {"problem.duration": [0.5, "long"]}}),
        "batch case 'duration=long': problem.duration",
        ("valid number",),
    ),
    "unknown_sweep_key_path": (
        mutated(batch={"sweep": {"problem.stifness": [50, 60]}}),
        "batch case 'stifness=50': problem.stifness",
        ("unknown key",),
    ),
    "sweep_key_path_in_unknown_section": (
        mutated(batch={"sweep": {"solver.tol": [1e-6]}}),
        "batch case 'tol=1e-06': solver",
        ("unknown key",),
    ),
    "sweep_key_path_through_a_value": (
        mutated(batch={"sweep": {"problem.kind.name": [1, 2]}}),
        "batch case 'name=1': problem.kind.name",
        ("'kind' in 'problem.kind.name' is not a section",),
    ),
    "sweep_key_not_a_path": (
        mutated(batch={"sweep": {"problem..stiffness": [50]}}),
        "batch.sweep",
        ("not a dotted key path", "problem.stiffness"),
    ),
    "empty_sweep": (
        mutated(batch={"sweep": {"problem.stiffness": []}}),
        "batch.sweep",
        ("has no values",),
    ),
    "sweep_not_a_list": (
        mutated(batch={"sweep": {"problem.stiffness": 50}}),
        "batch.sweep.problem.stiffness",
        ("valid list",),
    ),
    "duplicate_sweep_labels": (
        mutated(batch={"sweep": {"problem.duration": [1.0, 1]}}),
        "batch.sweep",
        ("duplicate case name 'duration=1'",),
    ),
    "sweep_initial_state_outside_limits": (
        mutated(SWEEP, batch={"sweep": {"problem.initial.stiffness": [100.0, 1000.0]}}),
        "batch case 'stiffness=1000': problem.initial.stiffness",
        ("reachable range",),
    ),
    "case_with_bad_value": (
        mutated(
            MINIMUM_TIME, batch={"cases": [{"name": "fast", "set": {"problem.duration_max": 0}}]}
        ),
        "batch case 'fast': problem.duration_max",
        ("greater than 0",),
    ),
    "case_with_unknown_key": (
        mutated(batch={"cases": [{"name": "x", "set": {"problem.weights.theta_dot": 1.0}}]}),
        "batch case 'x': problem.weights.theta_dot",
        ("unknown key",),
    ),
    "case_without_name": (
        mutated(batch={"cases": [{"set": {"problem.duration": 1.0}}]}),
        "batch.cases[0].name",
        ("required field is missing",),
    ),
    "case_with_bad_name": (
        mutated(batch={"cases": [{"name": "a b", "set": {}}]}),
        "batch.cases[0].name",
        ("should match pattern",),
    ),
    "duplicate_case_names": (
        mutated(batch={"cases": [{"name": "a"}, {"name": "b"}, {"name": "a"}]}),
        "batch.cases[2].name",
        ("duplicate case name 'a'",),
    ),
    "case_set_not_a_mapping": (
        mutated(batch={"cases": [{"name": "a", "set": ["problem.duration", 1.0]}]}),
        "batch.cases[0].set",
        ("valid dictionary",),
    ),
    "unknown_batch_key": (
        mutated(batch={"grid": {"problem.stiffness": [50]}}),
        "batch.grid",
        ("unknown key",),
    ),
}


@pytest.mark.parametrize(("doc", "key_path", "hints"), BATCH_ERRORS.values(), ids=BATCH_ERRORS)
def test_batch_error(tmp_path, capsys, doc, key_path, hints):
    """An error in any case of a batch stops everything before anything is solved or written."""
    file = write(tmp_path, doc)
    assert_bad_input(capsys, tmp_path, file, key_path, *hints)


def test_batch_error_in_last_case_writes_nothing(tmp_path, capsys):
    """Nine swept cases are fine; the last, explicit case is refused, so none is solved."""
    doc = mutated(
        batch={
            "sweep": {"problem.stiffness": [30.0, 60.0, 90.0], "problem.duration": [0.3, 0.6, 0.9]},
            "cases": [{"name": "too_far", "set": {"problem.initial.theta": 4.5}}],
        }
    )
    file = write(tmp_path, doc)
    assert_bad_input(
        capsys,
        tmp_path,
        file,
        "batch case 'too_far': problem.initial.theta",
        "outside the stroke",
    )


# ----------------------------------------------- keys that look like terminal markup
def test_markup_like_key_is_printed_verbatim(tmp_path, capsys):
    file = write(tmp_path, mutated(**{"problem__[/x]": 1}))
    assert_bad_input(capsys, tmp_path, file, "problem.[/x]", "unknown key")


# ------------------------------------------------------------------ property-based test
_NAMES = sorted(
    {"kind", "type", "value", "stiffness", "duration", "problem", "model", "limits", "batch"}
    | {"tracking", "point_to_point", "minimum_time", "constant", "step", "table", "sine"}
    | {"overrides", "hpa_volume", "gas_volume_min", "gas_volume_max", "initial", "theta"}
    | {"lugo2019", "isothermal", "polytropic", "radau", "sweep", "cases", "set", "name"}
)
_TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
_KEYS = st.one_of(st.sampled_from(_NAMES), _TEXT, st.sampled_from(["problem.stiffness", ""]))
_NUMBERS = st.one_of(
    st.integers(-(10**6), 10**6),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 0.0, -0.0, -1.0, 1e-300, 1e300, -1e300, 1e308, 5e-324, 10**400]),
)
_SCALARS = st.one_of(st.none(), st.booleans(), _NUMBERS, _TEXT, st.sampled_from(_NAMES))
_VALUES = st.one_of(
    _SCALARS,
    st.lists(_SCALARS, max_size=4),
    st.dictionaries(_KEYS, _SCALARS, max_size=3),
    st.lists(st.floats(-10, 10), max_size=5),
)


def _locations(node, loc=()):
    """Every key path into a document (each dict key and list index)."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield (*loc, key)
            yield from _locations(value, (*loc, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield (*loc, i)
            yield from _locations(value, (*loc, i))


@st.composite
def mutated_documents(draw):
    doc = copy.deepcopy(draw(st.sampled_from(VALID_DOCUMENTS)))
    for _ in range(draw(st.integers(1, 3))):
        locations = list(_locations(doc))
        if not locations:
            break
        *parents, leaf = draw(st.sampled_from(locations))
        parent = doc
        for key in parents:
            parent = parent[key]
        op = draw(st.sampled_from(["delete", "replace", "insert", "rename"]))
        if op == "delete":
            del parent[leaf]
        elif op == "replace":
            parent[leaf] = draw(_VALUES)
        elif op == "insert" and isinstance(parent[leaf], dict):
            parent[leaf][draw(_KEYS)] = draw(_VALUES)
        elif op == "insert" and isinstance(parent[leaf], list):
            parent[leaf].append(draw(_VALUES))
        elif op == "rename" and isinstance(parent, dict):
            parent[draw(_KEYS)] = parent.pop(leaf)
        else:
            parent[leaf] = draw(_VALUES)
    return doc


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(doc=mutated_documents())
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy overflow on extreme values
def test_random_mutations_never_raise(capsys, doc):
    with tempfile.TemporaryDirectory() as folder:
        file = Path(folder) / "mutated.yaml"
        file.write_text(yaml.safe_dump(doc), encoding="utf-8")
        capsys.readouterr()
        code = cli.main(["validate", str(file)])
        err = " ".join(capsys.readouterr().err.split())
    assert code in (0, 2)
    if code == 2:
        assert "error:" in err and "mutated.yaml" in err
        assert "Traceback" not in err


def _nmpc_file(tmp_path, nmpc: dict):
    doc = {
        "model": {"parameters": "lugo2019"},
        "scenario": {"duration": 0.1, "theta_ref": 1.5707963, "stiffness_ref": 50.0},
        "controllers": [{"name": "n", "type": "nmpc", "sample_time": 0.005, "nmpc": nmpc}],
    }
    path = tmp_path / "nmpc.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize(
    ("nmpc", "message"),
    [
        ({"solver": "rti_condensed"}, "solver rti_condensed solves a dense QP"),
        ({"qpsol": "daqp+qpoases"}, "qpsol daqp+qpoases is rti_condensed's"),
        ({"solver": "rti_condensed", "qpsol": "qpoases", "condensed_slacks": "all"}, "row"),
        ({"qpsol": "hpipm"}, "qpsol is sqp_rti's: solver rti_riccati"),
        ({"sqp_iterations": 2}, "sqp_iterations is sqp_rti's: solver rti_riccati"),
    ],
)
def test_the_condensed_iterations_settings_are_checked(tmp_path, capsys, nmpc, message):
    path = _nmpc_file(tmp_path, nmpc)
    assert cli.main(["validate", str(path)]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert str(path) in err and "controllers[0].nmpc" in err and message in err


def test_a_simulation_file_runs_the_condensed_iteration(tmp_path):
    """`nmpc: {solver: rti_condensed, qpsol: qpoases}` reaches the controller's settings."""
    from bmvsa_ocp.sim.scenario import load_simulations

    path = _nmpc_file(tmp_path, {"solver": "rti_condensed", "qpsol": "qpoases"})
    (sim,) = load_simulations(path)
    settings = sim.spec.controllers[0].nmpc.settings(0.005, "equilibrium")
    assert (settings.solver, settings.qpsol, settings.condensed_slacks) == (
        "rti_condensed",
        "qpoases",
        "row",
    )
