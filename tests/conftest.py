"""Shared fixtures: the paper's arm, loaded once per session."""

from __future__ import annotations

from pathlib import Path
import os

# Multi-threaded BLAS stalls on these small matrices (a 576 x 52 SVD took 0.7 s instead of
# 1.5 ms on a 2-core machine); one thread is faster for everything this project does.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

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
