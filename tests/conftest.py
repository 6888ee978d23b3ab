"""Shared fixtures: the Table I parameters and the models, built once per session."""

from __future__ import annotations

import numpy as np
import pytest

from bmvsa_ocp.models import ActuatorModel, JointModel
from bmvsa_ocp.params import JointParameters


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
