"""``model.json``: what ``identify`` writes and ``synthesize`` reads.

Sections (DESIGN.md, "Contracts between the steps")::

    {
      "schema": "model/1",
      "input_kind": "voltage" | "torque",
      "joint_names": [...],
      "urdf": "path of the URDF the rigid-body part refers to (structure, frames, visuals)",
      "compact":   CompactModel.to_dict()        eq. 19, with "std" per field
      "nominal":   {"K": [...], "equation": "K dq = u (eq. 20)"}
      "rigid_body": {
          "standard": {"inertial_parameters": [10 per body, Pinocchio order], "body_names": [...],
                       "armature": [...], "viscous": [...], "coulomb": [...], "offset": [...],
                       "input_gain": [...], "input_limit": [...]},
          "inertia_rel_std": 0.1,          relative 1-sigma uncertainty of M(q) (scalar)
          "base_parameters": {"names": [...], "values": [...], "std": [...]},   (identify)
          "physically_consistent": true, ...
      } | null,
      "validation": {...},
      "source": {...}
    }

Every field a later step needs has a reader here, so a change of layout is one edit.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from atomic_io import read_json, write_text_atomic
from errors import ConfigError
from robot.actuators import Actuators
from robot.compact import PAPER_EQ20_K, CompactModel, paper_eq19
from robot.model import RobotModel, load_robot

MODEL_SCHEMA = "model/1"
DEFAULT_URDF = Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf"


@dataclass(frozen=True)
class ModelFile:
    """The content of ``model.json``.

    Attributes:
        input_kind: ``"voltage"`` or ``"torque"``.
        joint_names: (n,).
        compact: the eq. 19 model (input units).
        nominal_K: (n,) input units s/rad, the ``K`` of eq. 20: ``Go = diag(1 / (K s))``.
        urdf: the URDF the rigid-body section refers to, or None.
        rigid_body: the rigid-body section (see the module docstring), or None.
        validation, source: free-form reports.
    """

    input_kind: str
    joint_names: tuple[str, ...]
    compact: CompactModel
    nominal_K: np.ndarray
    urdf: str | None = None
    rigid_body: dict[str, Any] | None = None
    validation: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.joint_names)

    def rigid_robot(self) -> RobotModel | None:
        """The identified rigid-body arm (the URDF's structure with the identified parameters)."""
        if self.rigid_body is None or self.urdf is None:
            return None
        robot = load_robot(self.urdf)
        std = self.rigid_body.get("standard", {})
        if tuple(robot.joint_names) != self.joint_names:
            raise ConfigError(f"model.json: joints {list(self.joint_names)} do not match the URDF's "
                              f"{list(robot.joint_names)} ({self.urdf})")
        robot = robot.copy()
        params = np.asarray(std.get("inertial_parameters", robot.inertial_parameters()), float)
        if params.shape != (10 * (robot.model.njoints - 1),):
            raise ConfigError(f"model.json: rigid_body.standard.inertial_parameters has {params.size} values, "
                              f"the URDF's {robot.model.njoints - 1} bodies need {10 * (robot.model.njoints - 1)}")
        for j in range(1, robot.model.njoints):
            robot.model.inertias[j] = pin.Inertia.FromDynamicParameters(params[10 * (j - 1):10 * j])
        act = robot.actuators
        get = lambda key, default: np.asarray(std.get(key, default), float)  # noqa: E731
        actuators = Actuators(robot.joint_names, get("armature", act.armature), get("viscous", act.viscous),
                              get("coulomb", act.coulomb), get("input_gain", act.input_gain),
                              get("input_limit", act.input_limit), self.input_kind)
        return robot.with_actuators(actuators)

    @property
    def inertia_rel_std(self) -> float:
        """Relative 1-sigma uncertainty of ``M(q)`` that synthesis widens its grid by."""
        if self.rigid_body is None:
            return 0.1
        return float(self.rigid_body.get("inertia_rel_std", 0.1))

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": MODEL_SCHEMA,
            "input_kind": self.input_kind,
            "joint_names": list(self.joint_names),
            "urdf": self.urdf,
            "compact": self.compact.to_dict(),
            "nominal": {"K": [float(k) for k in self.nominal_K], "equation": "K dq = u (eq. 20)"},
            "rigid_body": self.rigid_body,
            "validation": self.validation,
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, doc: dict[str, Any], where: str = "model.json") -> "ModelFile":
        if doc.get("schema") != MODEL_SCHEMA:
            raise ConfigError(f"{where}: 'schema' must be {MODEL_SCHEMA!r}, found {doc.get('schema')!r}; "
                              "is this a model.json written by `identify`?")
        try:
            names = tuple(doc["joint_names"])
            compact = CompactModel.from_dict(doc["compact"])
            K = np.asarray(doc["nominal"]["K"], float)
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"{where}: missing field {exc}") from exc
        if K.shape != (len(names),) or np.any(K <= 0):
            raise ConfigError(f"{where}: nominal.K must be {len(names)} positive numbers, got {K.tolist()}")
        return cls(doc.get("input_kind", compact.input_kind), names, compact, K, doc.get("urdf"),
                   doc.get("rigid_body"), doc.get("validation", {}), doc.get("source", {}))


def read_model_file(path: str | Path) -> ModelFile:
    """Read and check ``model.json``."""
    path = Path(path)
    doc = read_json(path, "model file", "write one with `pipeline.py identify`")
    return ModelFile.from_dict(doc, str(path))


def write_model_file(model: ModelFile, path: str | Path, overwrite: bool = False) -> Path:
    """Write ``model.json`` atomically (refusing to replace a file unless ``overwrite``)."""
    return write_text_atomic(path, json.dumps(model.to_dict(), indent=2) + "\n", overwrite)


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file (``controller.json`` records the model it came from)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def rigid_body_section(robot: RobotModel, inertia_rel_std: float = 0.1) -> dict[str, Any]:
    """A rigid-body section holding ``robot``'s own (for example CAD) parameters."""
    act = robot.actuators
    return {
        "standard": {
            "inertial_parameters": robot.inertial_parameters().tolist(),
            "order": "pinocchio: m, m cx, m cy, m cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz per body (joint frame)",
            "body_names": robot.body_names(),
            "armature": act.armature.tolist(), "viscous": act.viscous.tolist(),
            "coulomb": act.coulomb.tolist(), "offset": [0.0] * robot.n,
            "input_gain": act.input_gain.tolist(), "input_limit": act.input_limit.tolist(),
        },
        "inertia_rel_std": inertia_rel_std,
        "physically_consistent": True,
    }


def paper_model_file(urdf: str | Path = DEFAULT_URDF) -> ModelFile:
    """The model.json of the paper's printed values: eq. 19 (compact), eq. 20 (nominal ``K``),
    and the bundled URDF's own parameters as the rigid-body part (a stand-in until identified)."""
    robot = load_robot(urdf)
    compact = paper_eq19(robot.joint_names)
    compact = replace(compact, std={"inertia": [0.0] * 3, "viscous": [0.0] * 3, "coulomb": [0.0] * 3})
    return ModelFile("voltage", robot.joint_names, compact, PAPER_EQ20_K.copy(), str(urdf),
                     rigid_body_section(robot), {}, {"kind": "paper", "equations": "19, 20"})
