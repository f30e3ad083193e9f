"""Plants: the equations of motion a simulated arm obeys.

Both plants have the form of eq. 15::

    Mt(q) ddq + b(q, dq) + K dq + F sgn(dq) = D u

with ``Mt = Jo + M(q)`` and ``b = h + g`` for the rigid-body plant (SI units, ``u`` the
voltage or torque), and ``Mt = diag(A)``, ``b = c(q)``, ``D = 1`` for the paper's eq. 19
(voltage units). Coulomb friction is handled by the integrator (``sim.integrator``), which
needs only the pieces below.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np
import pinocchio as pin

from errors import ConfigError
from robot.compact import CompactModel
from robot.model import RobotModel


class Plant(Protocol):
    """What the integrator and the sampled loop need of a plant."""

    joint_names: tuple[str, ...]
    input_kind: str
    input_gain: np.ndarray      # (n,) D, torque units per input unit
    viscous: np.ndarray         # (n,) K, torque units s/rad
    coulomb: np.ndarray         # (n,) F, torque units (sliding)
    static_coulomb: np.ndarray  # (n,) breakaway torque, >= coulomb
    input_limit: np.ndarray     # (n,) input units

    @property
    def n(self) -> int: ...

    def mass_matrix(self, q: np.ndarray) -> np.ndarray: ...

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray: ...

    def gravity(self, q: np.ndarray) -> np.ndarray: ...

    def free_acceleration(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray: ...

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray: ...

    def describe(self) -> dict[str, Any]: ...


@dataclass
class RigidBodyPlant:
    """Eq. 15 on a Pinocchio model: forward dynamics by ``aba`` (armature included).

    Attributes:
        robot: the true arm (build variants with ``RobotModel.with_payload`` and
            ``with_inertia_scale``).
        static_ratio: breakaway over sliding Coulomb friction (1 = no Stribeck peak).
    """

    robot: RobotModel
    static_ratio: float = 1.0

    def __post_init__(self) -> None:
        act = self.robot.actuators
        if self.static_ratio < 1.0:
            raise ConfigError(f"static_ratio = {self.static_ratio}: breakaway friction cannot be below sliding")
        self.joint_names = self.robot.joint_names
        self.input_kind = act.input_kind
        self.input_gain = act.input_gain.copy()
        self.viscous = act.viscous.copy()
        self.coulomb = act.coulomb.copy()
        self.static_coulomb = self.coulomb * self.static_ratio
        self.input_limit = act.input_limit.copy()

    @property
    def n(self) -> int:
        return self.robot.n

    # The integrator calls these thousands of times a second: straight to Pinocchio.
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return self.robot.mass_matrix(q)

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        return pin.nonLinearEffects(self.robot.model, self.robot.data, q, dq).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.robot.model, self.robot.data, q).copy()

    def free_acceleration(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.aba(self.robot.model, self.robot.data, q, dq, tau).copy()

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        return pin.rnea(self.robot.model, self.robot.data, q, dq, ddq).copy()

    def energy(self, q: np.ndarray, dq: np.ndarray) -> float:
        """Kinetic (links and rotors) plus potential energy, J: conserved without friction or input."""
        kinetic = 0.5 * dq @ self.mass_matrix(q) @ dq
        return float(kinetic + pin.computePotentialEnergy(self.robot.model, self.robot.data, np.asarray(q, float)))

    def describe(self) -> dict[str, Any]:
        """The plant's true parameters, for a log's metadata (the identification truth)."""
        act = self.robot.actuators
        return {
            "plant": "urdf",
            "robot": self.robot.name,
            "urdf": str(self.robot.urdf_path) if self.robot.urdf_path else None,
            "joint_names": list(self.joint_names),
            "input_kind": self.input_kind,
            "inertial_parameters": [float(x) for x in self.robot.inertial_parameters()],
            "inertial_parameter_order": "pinocchio: m, m cx, m cy, m cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz per body",
            "body_names": self.robot.body_names(),
            "armature": act.armature.tolist(),
            "viscous": act.viscous.tolist(),
            "coulomb": act.coulomb.tolist(),
            "static_coulomb": self.static_coulomb.tolist(),
            "input_gain": act.input_gain.tolist(),
            "input_limit": act.input_limit.tolist(),
        }


@dataclass
class CompactPlant:
    """The paper's eq. 19 as a plant (voltage units, ``D = 1``).

    Attributes:
        model: the compact model (``robot.compact.paper_eq19()`` for the paper's).
        input_limit: (n,) V.
        static_ratio: breakaway over sliding Coulomb friction.
    """

    model: CompactModel
    input_limit: np.ndarray | None = None
    static_ratio: float = 1.0
    #: diagonal inertia, joints coupled only through ``c(q)``: the integrator's fast path
    decoupled: ClassVar[bool] = True

    def __post_init__(self) -> None:
        m = self.model
        if np.any(m.inertia <= 0):
            raise ConfigError(f"eq. 19 plant: every inertia must be > 0 to integrate it, got {m.inertia.tolist()}")
        self.joint_names = m.joint_names
        self.input_kind = m.input_kind
        self.input_gain = np.ones(m.n)
        self.viscous = m.viscous.copy()
        self.coulomb = m.coulomb.copy()
        self.static_coulomb = self.coulomb * self.static_ratio
        self.input_limit = (np.full(m.n, np.inf) if self.input_limit is None
                            else np.broadcast_to(np.asarray(self.input_limit, float), (m.n,)).copy())

    @property
    def n(self) -> int:
        return self.model.n

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return np.diag(self.model.inertia)

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        return self.model.config_torque(q)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        # eq. 19 is the arm after its counterbalance: c(q) is the residual that eq. 16 would cancel
        return self.model.config_torque(q)

    def free_acceleration(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return (tau - self.model.config_torque(q)) / self.model.inertia

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        return self.model.inertia * ddq + self.model.config_torque(q)

    def describe(self) -> dict[str, Any]:
        return {"plant": "eq19", "joint_names": list(self.joint_names), "input_kind": self.input_kind,
                "compact": self.model.to_dict(), "static_coulomb": self.static_coulomb.tolist(),
                "input_limit": self.input_limit.tolist()}
