"""`bmvsa-ocp info`: the model card against closed forms, and the bladder bound
(limits.gas_pressure_min_ratio) through every layer that uses the limits."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.models.joint import stiffness_range
from bmvsa_ocp.params import JointParameters, Limits

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def _card(capsys, path) -> dict:
    assert cli.main(["info", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_model_card_of_table_one(capsys):
    """Table I: 17.30–276.8 N m/rad (Fig. 6); f = √(K/J_eff)/2π with J_eff = 2 m r²."""
    card = _card(capsys, PROBLEMS / "point_to_point_example.yaml")
    k = card["stiffness_range"]
    assert k["min"] == pytest.approx(17.30, abs=0.01)
    assert k["max"] == pytest.approx(276.8, abs=0.05)
    j_eff = 2 * 1.0 * 0.0477**2
    f = card["natural_frequency"]
    assert f["max"] == pytest.approx(math.sqrt(276.834 / j_eff) / (2 * math.pi), rel=1e-4)
    assert f["min"] == pytest.approx(math.sqrt(17.302 / j_eff) / (2 * math.pi), rel=1e-4)
    assert card["states"]["va11"] == "m^3" and card["inputs"]["q11"] == "m^3/s"
    assert card["parameters"]["pulley_radius"] == {"value": 0.0477, "unit": "m"}
    assert card["components"]["settings"]["gas_law"] == "isothermal"
    assert card["components"]["adds"] == {"states": [], "inputs": [], "columns": []}


def test_bladder_bound_raises_the_least_stiffness(tmp_path, capsys):
    """P ≥ 1.1 P0 in operation caps every gas volume at v0/1.1, so the softest joint is
    2 r² · 2 C S² (1.1/v0)² = 17.30 · 1.21 = 20.94 N m/rad (Table I), in the card, in the
    static range and in the limits every OCP and simulation resolves."""
    doc = yaml.safe_load((PROBLEMS / "point_to_point_example.yaml").read_text())
    doc["limits"] = {"gas_pressure_min_ratio": 1.1}
    path = tmp_path / "bladder.yaml"
    path.write_text(yaml.safe_dump(doc))
    card = _card(capsys, path)
    p = JointParameters()
    closed = 4 * p.pulley_radius**2 * p.gas_constant * p.piston_area**2 * (1.1 / p.hpa_volume) ** 2
    assert card["stiffness_range"]["min"] == pytest.approx(closed, rel=1e-12)
    assert closed == pytest.approx(20.94, abs=0.01)
    assert card["limits"]["gas_volume_max"] == pytest.approx(p.hpa_volume / 1.1)
    lim = Limits(gas_pressure_min_ratio=1.1, gas_volume_max=1.2e-4).resolved(p)
    assert lim.gas_volume_max == 1.2e-4  # the tighter of the two
    n13 = JointParameters(polytropic_exponent=1.3)
    assert Limits(gas_pressure_min_ratio=1.1).resolved(n13).gas_volume_max == pytest.approx(
        n13.hpa_volume * 1.1 ** (-1 / 1.3)
    )
    assert stiffness_range(p, Limits(gas_pressure_min_ratio=1.1))[0] == pytest.approx(closed)


def test_info_of_simulation_and_study_files(capsys):
    sim = _card(capsys, PROBLEMS / "nmpc_vs_paper.yaml")
    assert sim["kind"] == "simulation" and sim["plant_differs"] == {}
    study = _card(capsys, PROBLEMS / "hpa_sizing.yaml")
    assert study["kind"] == "study" and study["designs"] == 45


def test_info_of_a_bad_file_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("problem: {kind: tracking}\nlimits: {gas_pressure_min_ratio: 0.5}\n")
    assert cli.main(["info", str(path)]) == cli.EXIT_BAD_INPUT
    assert "gas_pressure_min_ratio" in capsys.readouterr().err


def test_info_lists_each_cases_injected_faults(capsys):
    card = _card(capsys, PROBLEMS / "fault_scenarios.yaml")
    assert card["cases"][0] == "none" and "none" not in card["faults"]
    assert card["faults"]["gauge_bias"] == ["gauge_bias gauge P22, time 1, bias -150000"]
    assert len(card["faults"]["two"]) == 2
    assert cli.main(["info", str(PROBLEMS / "fault_scenarios.yaml")]) == cli.EXIT_OK
    text = capsys.readouterr().out
    assert "faults  gas_leak: gas_leak accumulator 11, time 1, rate 0.2" in text
