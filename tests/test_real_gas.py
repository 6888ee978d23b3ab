"""The ideal-gas check against real nitrogen (CoolProp, an optional dependency)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bmvsa_ocp import cli
from bmvsa_ocp.models import real_gas

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def test_nitrogen_departs_a_few_percent_at_20_mpa():
    pytest.importorskip("CoolProp")
    assert real_gas.compressibility(20e6) == pytest.approx(1.052, abs=2e-3)
    assert abs(real_gas.compressibility(8e6) - 1) < 5e-3
    assert real_gas.compressibility(1e4) == pytest.approx(1.0, abs=1e-4)  # a dilute gas


def test_the_model_card_reports_the_error_at_the_highest_pressure(capsys):
    pytest.importorskip("CoolProp")
    assert cli.main(["info", str(PROBLEMS / "point_to_point_example.yaml"), "--json"]) == 0
    card = json.loads(capsys.readouterr().out)
    gas = card["real_gas"]
    assert gas["pressure"] == pytest.approx(card["limits"]["pressure_max"])  # 8 MPa, Table I
    assert gas["ideal_gas_error"] == pytest.approx(real_gas.compressibility(8e6) - 1)


def test_without_coolprop_the_card_says_how_to_get_it(monkeypatch):
    monkeypatch.setattr(real_gas, "compressibility", lambda *a, **k: None)
    assert real_gas.ideal_gas_error(8e6) == {
        "available": False,
        "note": "install CoolProp: pip install bmvsa-ocp[realgas]",
    }
