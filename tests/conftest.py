"""Shared fixtures: the Table I parameters, the models and the stiffness sweep, built once per
session."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bmvsa_ocp.models import ActuatorModel, JointModel
from bmvsa_ocp.params import JointParameters
from bmvsa_ocp.runner import run_batch
from bmvsa_ocp.spec import load

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def jit_cache(tmp_path_factory):
    """Compiled solvers go to a per-session cache (not the user's ~/.cache): every session
    compiles what it uses once, exactly as a fresh install does."""
    mp = pytest.MonkeyPatch()
    mp.setenv("BMVSA_OCP_CACHE", str(tmp_path_factory.mktemp("bmvsa_ocp_cache")))
    yield
    mp.undo()


@pytest.fixture(scope="session")
def params() -> JointParameters:
    return JointParameters()


@pytest.fixture(scope="session")
def joint() -> JointModel:
    return JointModel()


@pytest.fixture(scope="session")
def joint_polytropic() -> JointModel:
    return JointModel("polytropic")


@pytest.fixture(scope="session")
def actuator() -> ActuatorModel:
    return ActuatorModel()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def sweep_dir(tmp_path_factory) -> Path:
    """problems/stiffness_sweep.yaml solved exactly as `bmvsa-ocp solve` does (every case in
    order, warm-started from its neighbour), tables only, in a temporary directory. Shared by
    the sweep verification and the results/ drift test, so the suite solves it once."""
    out = tmp_path_factory.mktemp("sweep")
    report = run_batch(load(ROOT / "problems" / "stiffness_sweep.yaml"), out, plots=False)
    assert len(report.rows) == 28
    return out
