"""Actuator parameters: the paper's ``Jo`` (armature), ``K``, ``F`` and ``D`` per joint.

Viscous ``K`` and Coulomb ``F`` friction come from the URDF's ``<dynamics damping friction>``;
the values with no URDF field (armature, the voltage-to-torque constant ``D`` and the input
limit) come from ``<robot>.actuators.json`` beside the URDF. A URDF without that file is a
torque-driven robot: ``D = 1``, no armature, input limit from the URDF's effort limits.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from atomic_io import read_json
from errors import ConfigError

ACTUATORS_SCHEMA = "actuators/1"


@dataclass(frozen=True)
class Actuators:
    """Per-joint actuator parameters, in the model's actuated-joint order.

    Eq. 15 of the paper: ``[Jo + M] ddq + h + g + K dq + F sgn(dq) = D v``.

    Attributes:
        joint_names: (n,) actuated joints.
        armature: (n,) kg m^2, motor rotor inertia reflected to the joint (``Jo``).
        viscous: (n,) N m s/rad (``K``: back-EMF plus viscous friction).
        coulomb: (n,) N m (``F``).
        input_gain: (n,) N m per input unit (``D``; 1 for torque input).
        input_limit: (n,) input units, symmetric saturation ``|v| <= input_limit``.
        input_kind: ``"voltage"`` or ``"torque"``.
    """

    joint_names: tuple[str, ...]
    armature: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    input_gain: np.ndarray
    input_limit: np.ndarray
    input_kind: str = "torque"

    def scaled(self, viscous: float = 1.0, coulomb: float = 1.0, armature: float = 1.0,
               input_gain: float = 1.0) -> "Actuators":
        """A copy with the parameters multiplied by the given factors (parameter changes)."""
        return replace(self, viscous=self.viscous * viscous, coulomb=self.coulomb * coulomb,
                       armature=self.armature * armature, input_gain=self.input_gain * input_gain)

    def to_dict(self) -> dict[str, Any]:
        """The sidecar-file form (without the URDF's friction, which the URDF holds)."""
        return {
            "schema": ACTUATORS_SCHEMA,
            "input_kind": self.input_kind,
            "units": {"armature": "kg m^2", "input_gain": f"N m / {'V' if self.input_kind == 'voltage' else 'N m'}",
                      "input_limit": "V" if self.input_kind == "voltage" else "N m"},
            "joints": {
                name: {"armature": float(self.armature[i]), "input_gain": float(self.input_gain[i]),
                       "input_limit": float(self.input_limit[i])}
                for i, name in enumerate(self.joint_names)
            },
        }


def actuators_path_for(urdf_path: str | Path) -> Path:
    """The sidecar file that belongs to ``urdf_path`` (``arm.urdf`` -> ``arm.actuators.json``)."""
    p = Path(urdf_path)
    return p.with_name(p.name.removesuffix(".urdf") + ".actuators.json")


def load_actuators(path: str | Path | None, joint_names: tuple[str, ...], viscous: np.ndarray,
                   coulomb: np.ndarray, effort_limit: np.ndarray) -> Actuators:
    """Combine the URDF's friction with the sidecar file at ``path`` (or torque defaults).

    Args:
        path: the ``*.actuators.json`` file, or None for a torque-driven robot.
        joint_names: (n,) actuated joints of the model.
        viscous, coulomb: (n,) from the URDF's ``<dynamics>``.
        effort_limit: (n,) N m from the URDF's ``<limit effort>`` (used without a sidecar).

    Raises:
        ConfigError: unreadable file, wrong schema, a joint missing or unknown, a
            non-positive gain or limit, a negative armature.
    """
    n = len(joint_names)
    if path is None:
        limit = np.where(effort_limit > 0, effort_limit, np.inf)
        return Actuators(tuple(joint_names), np.zeros(n), np.asarray(viscous, float).copy(),
                         np.asarray(coulomb, float).copy(), np.ones(n), limit, "torque")
    path = Path(path)
    doc = read_json(path, "actuator file")
    if doc.get("schema") != ACTUATORS_SCHEMA:
        raise ConfigError(f"{path}: 'schema' must be '{ACTUATORS_SCHEMA}', found {doc.get('schema')!r}")
    joints = doc.get("joints", {})
    unknown = sorted(set(joints) - set(joint_names))
    missing = [j for j in joint_names if j not in joints]
    if unknown or missing:
        raise ConfigError(f"{path}: joints {unknown or missing} are "
                          f"{'not in the URDF' if unknown else 'missing'}; the URDF's actuated joints are {list(joint_names)}")
    kind = doc.get("input_kind", "voltage")
    if kind not in ("voltage", "torque"):
        raise ConfigError(f"{path}: 'input_kind' must be 'voltage' or 'torque', found {kind!r}")

    def column(key: str, default: float) -> np.ndarray:
        return np.array([float(joints[j].get(key, default)) for j in joint_names])

    armature, gain, limit = column("armature", 0.0), column("input_gain", 1.0), column("input_limit", np.inf)
    for key, values, ok in (("armature", armature, armature >= 0), ("input_gain", gain, gain > 0),
                            ("input_limit", limit, limit > 0)):
        if not np.all(ok):
            bad = joint_names[int(np.argmin(ok))]
            raise ConfigError(f"{path}: joint {bad!r} has {key} = {values[int(np.argmin(ok))]}, which must be "
                              f"{'>= 0' if key == 'armature' else '> 0'}")
    return Actuators(tuple(joint_names), armature, np.asarray(viscous, float).copy(),
                     np.asarray(coulomb, float).copy(), gain, limit, kind)
