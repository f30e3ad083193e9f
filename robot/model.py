"""The robot model: any URDF loaded into Pinocchio, validated with yourdfpy.

One :class:`RobotModel` gives everything the pipeline asks of a robot: forward kinematics
of a frame and its Jacobian, ``M(q)``, ``h(q, dq)``, ``g(q)``, inverse and forward
dynamics, and the torque regressor, plus the actuators (armature, friction, ``D``) of
eq. 15. Joint order is the URDF's actuated joints, everywhere.

Example:
    >>> from robot import load_robot
    >>> arm = load_robot("urdf/dd_arm.urdf")
    >>> arm.joint_names
    ('joint1', 'joint2', 'joint3')
    >>> [round(float(x), 3) for x in arm.frame_position([0.0, 0.0, 0.0])]
    [0.0, 0.0, 1.28]
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from errors import ConfigError, FrameNotFound, URDFError
from robot.actuators import Actuators, actuators_path_for, load_actuators
from robot.example_robots import example_robot_share, example_robot_urdf

#: Number of inertial parameters of one body, Pinocchio's order
#: ``[m, m cx, m cy, m cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` about the joint frame.
PARAMS_PER_BODY = 10


@dataclass
class RobotModel:
    """A Pinocchio model of a fixed-base arm with its actuators.

    Build it with :func:`load_robot`. All arrays are in the actuated-joint order of
    ``joint_names``; ``q: (n,) rad``, ``dq: (n,) rad/s``, ``ddq: (n,) rad/s^2``,
    torques in N m.

    Attributes:
        name: the URDF's robot name.
        urdf_path: the file it was loaded from (None when built from a string).
        model: the Pinocchio model; ``model.armature`` holds the actuators' armature, so
            ``crba``, ``rnea`` and ``aba`` include it.
        actuators: per-joint armature, viscous and Coulomb friction, ``D``, input limit.
        package_dirs: folders that ``package://`` URIs resolve against.
        home: (n,) rad, the nominal posture (the actuator file's ``home``, else the middle
            of the joint limits clipped to +-1 rad).
    """

    name: str
    urdf_path: Path | None
    model: pin.Model
    actuators: Actuators
    package_dirs: tuple[Path, ...] = ()
    home: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.data = self.model.createData()
        self._upper = np.triu_indices(self.model.nv, 1)
        if self.home is None:
            lo, hi = self.lower_limits, self.upper_limits
            self.home = np.clip(0.5 * (lo + hi), -1.0, 1.0)

    # -- description ------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.model.names[i] for i in range(1, self.model.njoints))

    @property
    def lower_limits(self) -> np.ndarray:
        """(n,) rad, the URDF's lower position limits."""
        return np.asarray(self.model.lowerPositionLimit, float).copy()

    @property
    def upper_limits(self) -> np.ndarray:
        """(n,) rad, the URDF's upper position limits."""
        return np.asarray(self.model.upperPositionLimit, float).copy()

    @property
    def velocity_limits(self) -> np.ndarray:
        """(n,) rad/s, the URDF's velocity limits."""
        return np.asarray(self.model.velocityLimit, float).copy()

    def frame_names(self) -> list[str]:
        return [f.name for f in self.model.frames]

    def frame_id(self, frame: str) -> int:
        """Index of ``frame``; raises :class:`FrameNotFound` listing the frames there are."""
        if not self.model.existFrame(frame):
            raise FrameNotFound(f"{self.name}: no frame named {frame!r}; frames are {self.frame_names()}")
        return int(self.model.getFrameId(frame))

    def default_tool_frame(self) -> str:
        """``tool`` if the URDF has it, else the last frame of the kinematic chain."""
        return "tool" if self.model.existFrame("tool") else self.model.frames[len(self.model.frames) - 1].name

    def _q(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ValueError(f"{self.name}: expected a vector of {self.n} joint values, got shape {q.shape}")
        return q

    # -- kinematics -------------------------------------------------------------------
    def frame_placement(self, q: Sequence[float], frame: str = "tool") -> pin.SE3:
        """Placement of ``frame`` in the world at ``q``."""
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return pin.SE3(self.data.oMf[fid])

    def frame_position(self, q: Sequence[float], frame: str = "tool") -> np.ndarray:
        """(3,) m, position of ``frame`` in the world at ``q``."""
        return self.frame_placement(q, frame).translation.copy()

    def frame_jacobian(self, q: Sequence[float], frame: str = "tool") -> np.ndarray:
        """(3, n) m/rad, ``d p_frame / d q`` in world axes (the paper's ``J(theta)``)."""
        fid = self.frame_id(frame)
        J = pin.computeFrameJacobian(self.model, self.data, self._q(q), fid, pin.LOCAL_WORLD_ALIGNED)
        return J[:3].copy()

    # -- dynamics ---------------------------------------------------------------------
    def mass_matrix(self, q: Sequence[float], armature: bool = True) -> np.ndarray:
        """(n, n) kg m^2, the joint-space inertia ``Jo + M(q)`` (``M(q)`` without armature)."""
        M = pin.crba(self.model, self.data, self._q(q)).copy()
        M[self._upper[::-1]] = M[self._upper]  # crba fills the upper triangle only
        if not armature:
            M -= np.diag(self.model.armature)
        return M

    def gravity(self, q: Sequence[float]) -> np.ndarray:
        """(n,) N m, ``g(q)``: the torque that holds the arm still against gravity."""
        return pin.computeGeneralizedGravity(self.model, self.data, self._q(q)).copy()

    def coriolis(self, q: Sequence[float], dq: Sequence[float]) -> np.ndarray:
        """(n,) N m, ``h(q, dq)``: Coriolis and centrifugal torques (no gravity)."""
        q = self._q(q)
        return pin.nonLinearEffects(self.model, self.data, q, np.asarray(dq, float)) - self.gravity(q)

    def inverse_dynamics(self, q: Sequence[float], dq: Sequence[float], ddq: Sequence[float]) -> np.ndarray:
        """(n,) N m, ``[Jo + M] ddq + h + g`` (rigid body and armature, no friction)."""
        return pin.rnea(self.model, self.data, self._q(q), np.asarray(dq, float), np.asarray(ddq, float)).copy()

    def forward_dynamics(self, q: Sequence[float], dq: Sequence[float], tau: Sequence[float]) -> np.ndarray:
        """(n,) rad/s^2, ``ddq`` under joint torque ``tau`` (rigid body and armature)."""
        return pin.aba(self.model, self.data, self._q(q), np.asarray(dq, float), np.asarray(tau, float)).copy()

    def torque_regressor(self, q: Sequence[float], dq: Sequence[float], ddq: Sequence[float]) -> np.ndarray:
        """(n, 10 n_bodies) rigid-body regressor ``Y`` with ``Y @ inertial_parameters() = rnea - Jo ddq``.

        Columns are Pinocchio's per-body order (see :data:`PARAMS_PER_BODY`); armature and
        friction are not in it (identification adds their columns).
        """
        return pin.computeJointTorqueRegressor(self.model, self.data, self._q(q), np.asarray(dq, float),
                                               np.asarray(ddq, float)).copy()

    def inertial_parameters(self) -> np.ndarray:
        """(10 n_bodies,) the bodies' inertial parameters, Pinocchio order, joint frames."""
        return np.concatenate([self.model.inertias[j].toDynamicParameters()
                               for j in range(1, self.model.njoints)])

    def body_names(self) -> list[str]:
        """Name of the link carried by each joint (fixed children merged by Pinocchio)."""
        names = []
        for j in range(1, self.model.njoints):
            links = [f.name for f in self.model.frames if f.parentJoint == j and f.type == pin.FrameType.BODY]
            names.append(links[0] if links else self.model.names[j])
        return names

    # -- variants (plant changes) -----------------------------------------------------
    def copy(self) -> "RobotModel":
        return RobotModel(self.name, self.urdf_path, pin.Model(self.model), self.actuators, self.package_dirs,
                          self.home.copy())

    def with_inertia_scale(self, scale: float | Sequence[float]) -> "RobotModel":
        """A copy whose bodies' inertial parameters are multiplied by ``scale`` (per body)."""
        out = self.copy()
        scales = np.broadcast_to(np.asarray(scale, float), (self.model.njoints - 1,))
        for j in range(1, out.model.njoints):
            pi = out.model.inertias[j].toDynamicParameters() * scales[j - 1]
            out.model.inertias[j] = pin.Inertia.FromDynamicParameters(pi)
        return out

    def with_payload(self, mass: float, frame: str | None = None,
                     offset: Sequence[float] = (0.0, 0.0, 0.0)) -> "RobotModel":
        """A copy carrying a point mass ``mass`` kg at ``offset`` m in ``frame`` (default tool)."""
        out = self.copy()
        if mass <= 0:
            return out
        f = out.model.frames[out.frame_id(frame or out.default_tool_frame())]
        placement = f.placement * pin.SE3(np.eye(3), np.asarray(offset, float))
        point = pin.Inertia(mass, np.zeros(3), np.zeros((3, 3)))
        out.model.inertias[f.parentJoint] = out.model.inertias[f.parentJoint] + placement.act(point)
        return out

    def with_actuators(self, actuators: Actuators) -> "RobotModel":
        """A copy with other actuators (armature is written into the Pinocchio model)."""
        out = RobotModel(self.name, self.urdf_path, pin.Model(self.model), actuators, self.package_dirs,
                         self.home.copy())
        out.model.armature = np.asarray(actuators.armature, float).copy()
        out.data = out.model.createData()
        return out


# ---------------------------------------------------------------------------------------
def resolve_urdf(spec: str | Path) -> tuple[Path, tuple[Path, ...]]:
    """Turn a URDF argument into a path and the ``package://`` search folders.

    ``spec`` is a file path, or ``example:NAME`` for a robot of example-robot-data
    (``example:ur5``, ``example:panda``).
    """
    text = str(spec)
    if text.startswith("example:"):
        path = example_robot_urdf(text.split(":", 1)[1])
        return path, (example_robot_share(),)
    return Path(text), ()


def _resolve_mesh(uri: str, urdf_dir: Path, package_dirs: Sequence[Path]) -> Path | None:
    """Find the file a mesh URI names, or None."""
    if uri.startswith("package://"):
        rest = uri[len("package://"):]
        candidates = [Path(d) / rest for d in package_dirs]
        # package://pkg/x also resolves as <urdf_dir>/../x, the usual layout of a *_description package
        pkg_rest = rest.split("/", 1)[1] if "/" in rest else rest
        candidates += [urdf_dir.parent / pkg_rest, urdf_dir / pkg_rest]
    elif uri.startswith("file://"):
        candidates = [Path(uri[len("file://"):])]
    else:
        candidates = [urdf_dir / uri, Path(uri)]
    return next((c for c in candidates if c.is_file()), None)


def _validate_urdf(path: Path, package_dirs: Sequence[Path]) -> None:
    """Check the file with ElementTree and yourdfpy before Pinocchio sees it."""
    import yourdfpy  # heavy import (trimesh): only when a URDF is loaded

    if not path.is_file():
        raise URDFError(f"{path}: no such URDF file")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise URDFError(f"{path}: not valid XML ({exc}); fix the file") from exc
    if root.tag != "robot":
        raise URDFError(f"{path}: the root element is <{root.tag}>, a URDF's is <robot>")
    meshes = []
    for link in root.iter("link"):
        for elem in link.iter("mesh"):
            meshes.append((link.get("name"), elem.get("filename", "")))
    for link_name, uri in meshes:
        if _resolve_mesh(uri, path.parent, package_dirs) is None:
            raise URDFError(f"{path}: mesh {uri!r} of link {link_name!r} not found "
                            f"(searched package dirs {[str(d) for d in package_dirs]} and beside the URDF)")
    problems: list = []
    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                  filename_handler=lambda fname: str(_resolve_mesh(fname, path.parent, package_dirs) or fname))
        urdf.validate(validation_fn=lambda errors: problems.extend(errors) or not errors)
    except Exception as exc:  # yourdfpy raises bare exceptions on malformed elements
        raise URDFError(f"{path}: yourdfpy cannot read it ({type(exc).__name__}: {exc})") from exc
    if problems:
        raise URDFError(f"{path}: invalid URDF: " + "; ".join(str(p) for p in problems))


def load_robot(urdf: str | Path, actuators: str | Path | None = "auto",
               package_dirs: Sequence[str | Path] = ()) -> RobotModel:
    """Load a URDF (and its actuator file) into a :class:`RobotModel`.

    Args:
        urdf: path to a URDF, or ``example:NAME`` (see :func:`resolve_urdf`).
        actuators: the ``*.actuators.json`` file; ``"auto"`` takes the one beside the URDF
            if it exists; None means a torque-driven robot without armature.
        package_dirs: extra folders for ``package://`` mesh URIs.

    Raises:
        URDFError: missing file, bad XML, invalid URDF, an unresolved mesh, no actuated
            joint, or a joint kind the pipeline does not handle (continuous, floating).
        ConfigError: a bad actuator file.
    """
    path, dirs = resolve_urdf(urdf)
    dirs = tuple(Path(d) for d in (*dirs, *package_dirs))
    _validate_urdf(path, dirs)
    try:
        model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"{path}: Pinocchio cannot build a model ({exc})") from exc
    if model.nv == 0:
        raise URDFError(f"{path}: no actuated joint (every joint is fixed); nothing to identify or control")
    if model.nq != model.nv:
        odd = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nq != model.joints[j].nv]
        raise URDFError(f"{path}: joints {odd} are continuous or floating; give them limits (type revolute)")
    names = tuple(model.names[i] for i in range(1, model.njoints))
    side = actuators_path_for(path) if actuators == "auto" else actuators
    if actuators == "auto" and not Path(side).is_file():
        side = None
    act = load_actuators(side, names, np.asarray(model.damping, float), np.asarray(model.friction, float),
                         np.asarray(model.effortLimit, float))
    model.armature = act.armature.copy()
    home = None
    if side is not None:
        home_list = json.loads(Path(side).read_text(encoding="utf-8")).get("home")
        if home_list is not None:
            home = np.asarray(home_list, float)
            if home.shape != (model.nv,):
                raise ConfigError(f"{side}: 'home' has {home.size} values, the URDF has {model.nv} joints")
    return RobotModel(model.name, path, model, act, dirs, home)
