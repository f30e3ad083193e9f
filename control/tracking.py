"""The tracking task of section 4: the paper's arm kinematics, the circle, and eq. 22.

Kinematics (PAPER_NOTES section 3), in the *shoulder frame* (origin on the joint-2 axis,
``Z`` up, so ``Z`` excludes ``l1``; PAPER_NOTES section 5)::

    p = l2 sin th2 + l3 sin(th2 + th3)
    X = p cos th1,   Y = p sin th1,   Z = l2 cos th2 + l3 cos(th2 + th3)

The circle (section 4): ``X = a + r sin(w t)``, ``Y = b``, ``Z = c + r cos(w t)``; the arm
starts at rest at its top (``t = 0``). The outer loop, eq. 22, is
``u = [J K^-1]^-1 (U phi - Q) = K J^-1 (U phi - Q)`` with ``phi = x(th) - x_d(t)`` and
``Q = -xdot_d(t)`` (PAPER_NOTES section 4), so that ``J K^-1 u = xdot`` on the model gives
``phidot = U phi``.

Everything here is plain numpy (no Pinocchio) because it is also what the C runtime
computes; ``tests/test_control_tracking.py`` checks it against Pinocchio.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from errors import ConfigError


@dataclass(frozen=True)
class ArmKinematics:
    """The paper's 3-DOF arm: joint 1 about the vertical, joints 2 and 3 pitch (Fig. 3).

    Attributes:
        l2: m, shoulder (joint 2) to elbow (joint 3).
        l3: m, elbow to the tool point.
        shoulder: (3,) m, the shoulder in world coordinates (task frame origin); the
            paper's arm has it ``l1 = 0.78 m`` above the table.
    """

    l2: float = 0.30
    l3: float = 0.20
    shoulder: tuple[float, float, float] = (0.0, 0.0, 0.78)

    def position(self, q: np.ndarray) -> np.ndarray:
        """Tool position in the shoulder frame: q (3,) or (N, 3) rad -> (3,) or (N, 3) m."""
        q = np.asarray(q, float)
        t1, t2, t23 = q[..., 0], q[..., 1], q[..., 1] + q[..., 2]
        p = self.l2 * np.sin(t2) + self.l3 * np.sin(t23)
        z = self.l2 * np.cos(t2) + self.l3 * np.cos(t23)
        return np.stack([p * np.cos(t1), p * np.sin(t1), z], axis=-1)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """``J = d[X, Y, Z]/d th``: q (3,) rad -> (3, 3) m/rad (PAPER_NOTES section 3)."""
        t1, t2, t3 = (float(x) for x in np.asarray(q, float))
        s1, c1 = np.sin(t1), np.cos(t1)
        s23, c23 = np.sin(t2 + t3), np.cos(t2 + t3)
        p = self.l2 * np.sin(t2) + self.l3 * s23
        z = self.l2 * np.cos(t2) + self.l3 * c23
        return np.array([[-p * s1, z * c1, self.l3 * c23 * c1],
                         [p * c1, z * s1, self.l3 * c23 * s1],
                         [0.0, -p, -self.l3 * s23]])

    def inverse(self, x: np.ndarray, elbow: int = +1) -> np.ndarray:
        """Joint angles reaching ``x`` (shoulder frame, m): (3,) or (N, 3) -> same shape, rad.

        ``elbow = +1`` is the branch ``th3 > 0`` (PAPER_NOTES section 5).

        Raises:
            ConfigError: a point out of reach.
        """
        x = np.asarray(x, float)
        X, Y, Z = x[..., 0], x[..., 1], x[..., 2]
        p = np.hypot(X, Y)
        c3 = (p**2 + Z**2 - self.l2**2 - self.l3**2) / (2 * self.l2 * self.l3)
        if np.any(np.abs(c3) > 1.0):
            raise ConfigError(f"task point(s) out of reach of l2 = {self.l2} m, l3 = {self.l3} m: "
                              f"distance from the shoulder must be within [{abs(self.l2 - self.l3):.3f}, "
                              f"{self.l2 + self.l3:.3f}] m")
        t3 = elbow * np.arccos(np.clip(c3, -1.0, 1.0))
        # th2 is measured from the vertical: atan2(p, Z) is the direction of the tool
        t2 = np.arctan2(p, Z) - np.arctan2(self.l3 * np.sin(t3), self.l2 + self.l3 * np.cos(t3))
        t1 = np.arctan2(Y, X)
        return np.stack([t1, t2, t3], axis=-1)

    def to_dict(self) -> dict[str, Any]:
        return {"l2": self.l2, "l3": self.l3, "shoulder": list(self.shoulder), "units": "m",
                "frame": "shoulder (joint-2 axis) origin, Z up; world = shoulder + task"}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> "ArmKinematics":
        return cls(float(doc["l2"]), float(doc["l3"]), tuple(float(v) for v in doc["shoulder"]))


def kinematics_from_robot(robot: Any, tool_frame: str = "tool") -> ArmKinematics:
    """Read ``l2``, ``l3`` and the shoulder height from a ``RobotModel`` of the paper's arm.

    Raises:
        ConfigError: the robot is not a 3-joint arm with axes z, y, y in a vertical chain
            (eq. 22's analytic Jacobian and the C runtime assume that structure).
    """
    import pinocchio as pin

    m = robot.model
    kinds = [m.joints[j].shortname() for j in range(1, m.njoints)]
    if kinds != ["JointModelRZ", "JointModelRY", "JointModelRY"]:
        raise ConfigError(f"{robot.name}: the circle task and eq. 22 need the paper's 3-DOF arm "
                          f"(joint axes z, y, y); this robot has {kinds}")
    trans = [np.asarray(m.jointPlacements[j].translation, float) for j in (2, 3)]
    tool = np.asarray(m.frames[robot.frame_id(tool_frame)].placement.translation, float)
    for name, t in (("joint3", trans[1]), (tool_frame, tool)):
        if np.linalg.norm(t[:2]) > 1e-9:
            raise ConfigError(f"{robot.name}: {name} is offset sideways ({t.tolist()}); the paper's "
                              "kinematics need each link along the previous one's z axis")
    data = m.createData()
    pin.forwardKinematics(m, data, np.zeros(m.nq))
    shoulder = np.asarray(data.oMi[2].translation, float)
    return ArmKinematics(float(trans[1][2]), float(tool[2]), tuple(float(v) for v in shoulder))


@dataclass(frozen=True)
class CircleTask:
    """The desired path of section 4 (shoulder frame).

    Attributes:
        centre: (3,) m, ``(a, b, c)``; PAPER_NOTES section 5 chooses (0.30, 0.10, 0.00).
        radius: m, ``r`` (0.05).
        omega: rad/s, ``w`` (0.2: one turn in 31.4 s).
        elbow: +1 for the branch ``th3 > 0``.
    """

    centre: tuple[float, float, float] = (0.30, 0.10, 0.00)
    radius: float = 0.05
    omega: float = 0.2
    elbow: int = +1

    def reference(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``x_d(t)`` (m) and ``xdot_d(t)`` (m/s): each (3,) for scalar t, else (N, 3)."""
        t = np.asarray(t, float)
        a, b, c = self.centre
        ph = self.omega * t
        x = np.stack([a + self.radius * np.sin(ph), np.full_like(ph, b), c + self.radius * np.cos(ph)], axis=-1)
        xd = np.stack([self.radius * self.omega * np.cos(ph), np.zeros_like(ph),
                       -self.radius * self.omega * np.sin(ph)], axis=-1)
        return x, xd

    @property
    def period(self) -> float:
        """s, one turn."""
        return 2 * np.pi / self.omega

    def samples(self, Ts: float) -> int:
        """``N = floor(2 pi / (w Ts))``: the last sample index of the ``Ip`` sum (PAPER_NOTES 5)."""
        return int(np.floor(self.period / Ts + 1e-9))

    def joint_reference(self, kin: ArmKinematics, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``th_d(t)`` (N, 3) rad and ``thdot_d = J^-1 xdot_d`` (N, 3) rad/s along the circle."""
        x, xd = self.reference(np.asarray(t, float))
        q = kin.inverse(x, self.elbow)
        dq = np.array([np.linalg.solve(kin.jacobian(qk), vk) for qk, vk in zip(q, xd)])
        return q, dq

    def to_dict(self) -> dict[str, Any]:
        return {"centre": list(self.centre), "radius": self.radius, "omega": self.omega, "elbow": self.elbow,
                "units": {"centre": "m", "radius": "m", "omega": "rad/s"},
                "path": "X = a + r sin(w t), Y = b, Z = c + r cos(w t) (shoulder frame); start at rest at the top"}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> "CircleTask":
        return cls(tuple(float(v) for v in doc["centre"]), float(doc["radius"]), float(doc["omega"]),
                   int(doc.get("elbow", 1)))


def eq22_input(kin: ArmKinematics, K: np.ndarray, U: float, x_d: np.ndarray, xdot_d: np.ndarray,
               q: np.ndarray) -> np.ndarray:
    """Eq. 22: ``u = [J K^-1]^-1 (U phi - Q)`` with ``phi = x(q) - x_d``, ``Q = -xdot_d``.

    Args:
        kin: the arm's kinematics.
        K: (3,) V s/rad, the nominal model of eq. 20.
        U: 1/s, the outer-loop gain (< 0).
        x_d, xdot_d: (3,) m and m/s, the reference now.
        q: (3,) rad, measured angles.

    Returns:
        (3,) V, the model input ``u`` (``J K^-1 u = xdot`` on the model).
    """
    phi = kin.position(q) - x_d
    return np.asarray(K, float) * np.linalg.solve(kin.jacobian(q), U * phi + xdot_d)
