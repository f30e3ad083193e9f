"""Third-party arms from the ``example-robot-data`` package (UR5, Panda, ...), by name."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

from errors import URDFError

# name -> URDF path below example-robot-data/robots
EXAMPLE_ROBOTS: dict[str, str] = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}


def example_robot_share() -> Path:
    """The ``share`` folder that ``package://example-robot-data/...`` URIs resolve against."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise URDFError("example-robot-data is not installed; pip install example-robot-data") from exc
    return Path(str(dist.locate_file("cmeel.prefix/share")))


def example_robot_urdf(name: str) -> Path:
    """Path of the URDF of the example robot ``name`` (one of :data:`EXAMPLE_ROBOTS`)."""
    key = name.lower()
    if key not in EXAMPLE_ROBOTS:
        raise URDFError(f"unknown example robot {name!r}; known: {sorted(EXAMPLE_ROBOTS)}")
    return example_robot_share() / "example-robot-data" / "robots" / EXAMPLE_ROBOTS[key]
