"""The one regressor builder: eq. 15 written linearly in its parameters.

    Y(q, dq, ddq) theta = D u,   theta = [inertial (10 per body) | armature | viscous | coulomb | offset]

The inertial block is Pinocchio's ``computeJointTorqueRegressor`` (parameters in Pinocchio's
order about each joint frame); armature adds ``ddq_i``, viscous ``dq_i``, Coulomb
``sgn(dq_i)`` and offset ``1`` on joint ``i``'s row.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.model import PARAMS_PER_BODY, RobotModel

INERTIAL_NAMES = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


@dataclass(frozen=True)
class RegressorLayout:
    """Which columns the regressor has, and their names.

    Attributes:
        names: (p,) column names (``link2.mz``, ``joint1.armature``, ``joint3.coulomb``...).
        n_bodies: bodies in the inertial block (10 columns each).
        n_joints: joints (one column each in every actuator block present).
        blocks: name -> slice of columns; keys among ``inertial``, ``armature``,
            ``viscous``, ``coulomb``, ``offset``.
    """

    names: tuple[str, ...]
    n_bodies: int
    n_joints: int
    blocks: dict[str, slice]

    @property
    def p(self) -> int:
        return len(self.names)


def regressor_layout(robot: RobotModel, armature: bool = True, friction: bool = True,
                     offset: bool = False) -> RegressorLayout:
    """The columns for ``robot`` (inertial always; actuator blocks as asked)."""
    nb = robot.model.njoints - 1
    names = [f"{body}.{x}" for body in robot.body_names() for x in INERTIAL_NAMES]
    blocks = {"inertial": slice(0, len(names))}
    kinds = (["armature"] if armature else []) + (["viscous", "coulomb"] if friction else []) + \
        (["offset"] if offset else [])
    for kind in kinds:
        blocks[kind] = slice(len(names), len(names) + robot.n)
        names += [f"{j}.{kind}" for j in robot.joint_names]
    return RegressorLayout(tuple(names), nb, robot.n, blocks)


def parameter_vector(robot: RobotModel, layout: RegressorLayout, offset: np.ndarray | None = None) -> np.ndarray:
    """(p,) the parameters of ``robot`` itself in ``layout``'s order (its URDF and actuators)."""
    act = robot.actuators
    values = {"inertial": robot.inertial_parameters(), "armature": act.armature, "viscous": act.viscous,
              "coulomb": act.coulomb, "offset": np.zeros(robot.n) if offset is None else offset}
    theta = np.empty(layout.p)
    for kind, sl in layout.blocks.items():
        theta[sl] = values[kind]
    return theta


def regressor(robot: RobotModel, layout: RegressorLayout, q: np.ndarray, dq: np.ndarray,
              ddq: np.ndarray) -> np.ndarray:
    """Regressor rows for samples.

    Args:
        q, dq, ddq: (M, n) rad, rad/s, rad/s^2.

    Returns:
        (M, n, p): ``Y[k] @ theta`` is the joint torque (N m) of sample ``k``.
    """
    M, n = q.shape
    Y = np.zeros((M, n, layout.p))
    model, data = robot.model, robot.data
    width = PARAMS_PER_BODY * layout.n_bodies
    for k in range(M):
        Y[k, :, :width] = pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k])
    idx = np.arange(n)
    for kind, column in (("armature", ddq), ("viscous", dq), ("coulomb", np.sign(dq)),
                         ("offset", np.ones_like(dq))):
        sl = layout.blocks.get(kind)
        if sl is not None:
            Y[:, idx, sl.start + idx] = column
    return Y


def regressor_chunks(robot: RobotModel, layout: RegressorLayout, q: np.ndarray, dq: np.ndarray,
                     ddq: np.ndarray, chunk: int = 20000) -> Iterator[tuple[slice, np.ndarray]]:
    """:func:`regressor` over ``chunk`` samples at a time: memory stays ``O(chunk p)``."""
    for start in range(0, q.shape[0], chunk):
        sl = slice(start, min(start + chunk, q.shape[0]))
        yield sl, regressor(robot, layout, q[sl], dq[sl], ddq[sl])
