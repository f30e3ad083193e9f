"""Shared fixtures: the paper's arm, loaded once per session."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robot import RobotModel, load_robot

ROOT = Path(__file__).resolve().parent.parent
DD_ARM = ROOT / "urdf" / "dd_arm.urdf"


@pytest.fixture(scope="session")
def arm() -> RobotModel:
    return load_robot(DD_ARM)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
