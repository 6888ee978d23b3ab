"""The robustness matrix (problems/robustness_matrix.yaml) at reduced length: three designs
across the reachable range × four scenario types × the default NMPC and the paper's
controller, nothing tuned per cell. The NMPC keeps every limit in every cell and every log
verifies interval by interval; the paper's controller, for contrast, leaves the gas-volume
limit on every stress cell. Step times are reported in comparison.csv, not asserted (the
full-length figures: benchmarks/robustness_matrix.py)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from bmvsa_ocp import cli

ROOT = Path(__file__).resolve().parents[1]
FILE = ROOT / "problems" / "robustness_matrix.yaml"
DURATION = 1.5


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("matrix") / "robustness_matrix"
    args = ["simulate", str(FILE), "--out", str(out), "--duration", str(DURATION)]
    assert cli.main(args) == cli.EXIT_OK
    assert (out / "cases.png").stat().st_size > 0
    return out


@pytest.fixture(scope="module")
def matrix(run) -> list[dict]:
    with (run / "comparison.csv").open() as handle:
        return list(csv.DictReader(handle))


def test_every_cell_ran_the_shortened_scenario(matrix):
    assert len(matrix) == 24
    designs = {r["scenario"].split("_")[0] for r in matrix}
    assert designs == {"table1", "top", "bottom"}
    assert all(r["verified"] == "True" for r in matrix)
    nmpc = [r for r in matrix if r["controller"] == "nmpc"]
    assert all(float(r["log_ends_at"]) == pytest.approx(DURATION) for r in nmpc)


def test_the_nmpc_keeps_every_limit_on_every_design_and_scenario(matrix):
    for r in matrix:
        if r["controller"] != "nmpc":
            continue
        assert float(r["time_outside_total"]) == 0.0, (r["scenario"], r["violations"])
        assert float(r["tension_min"]) >= 0.0
        assert int(r["fallbacks"]) == 0, r["scenario"]
        if not r["scenario"].endswith("_steps"):  # against a stepping reference: below
            assert float(r["theta_eq_rms_error"]) < 0.01, r["scenario"]


def test_steps_of_the_reference_are_followed_within_the_governed_rate(run, matrix):
    """A 0.35 rad step of θ_ref (at 0.5 s) is governed into a ramp within the reference's
    share of the valves' flow: the NMPC's θ_eq follows the governed reference to within 5 %
    of the step's size, from a start co-contracted against the −0.4 N m moment. (The plant
    starts at rest on θ_ref under that moment, so θ_eq starts τ/K away, 0.04 rad on the
    bottom design: the first 0.1 s are the NMPC moving the oil there.)"""
    from bmvsa_ocp.export import read_table

    for design in ("table1", "top", "bottom"):
        t = read_table(run / f"{design}_steps" / "nmpc" / "trajectory.csv")
        th_gov = t["theta_ref"] + t["governor_theta_clip"]
        settled = t["t"] >= 0.1
        error = np.abs(t["theta_eq"] - th_gov)[settled]
        assert np.max(error) < 0.05 * 0.35, design
        assert np.max(t["theta_eq"]) > t["theta_ref"][0] + 0.3, design  # the step was made
        assert min(t["T1"].min(), t["T2"].min()) > 0.0, design


def test_the_paper_controller_leaves_the_gas_limit_under_stress(matrix):
    for r in matrix:
        if r["controller"] == "paper" and r["scenario"].endswith("_stress"):
            assert float(r["time_outside_gas_volume_min"]) > 0.1, r["scenario"]


def test_against_the_governed_reference_the_stiffness_term_does_not_dominate(run):
    """At the bottom of each design's range the raw stiffness reference asks for more (and
    faster) than the valves can give: the NMPC's relative stiffness term against it would
    outweigh the angle term by orders of magnitude. Against the governed reference, which
    is reachable in level and in rate, the stiffness term (weight 10, (K_eq/K_gov − 1)²)
    stays below the angle term (weight 100, (θ_eq − θ_gov)²), both averaged over the run."""
    from bmvsa_ocp.export import read_table

    for design in ("table1", "top", "bottom"):
        t = read_table(run / f"{design}_low" / "nmpc" / "trajectory.csv")
        k_gov = t["K_joint_ref"] + t["governor_stiffness_clip"]
        th_gov = t["theta_ref"] + t["governor_theta_clip"]
        k_term = np.mean(10 * (t["K_joint_eq"] / k_gov - 1) ** 2)
        th_term = np.mean(100 * (t["theta_eq"] - th_gov) ** 2)
        raw = np.mean(10 * (t["K_joint_eq"] / t["K_joint_ref"] - 1) ** 2)
        assert k_term < th_term < raw, (design, k_term, th_term, raw)
