"""The plant family the certificate must hold for: what ``model.json`` says the arm may be.

Every member is a linear plant in voltage units, linearised at a configuration ``q_m`` of
the task (velocities on the circle are ~0.03 rad/s, so Coriolis terms are dropped)::

    M ddq + B dq + Kq (q - q_m) = v - d_m          M, B, Kq: (n, n)

* **compact** members (eq. 19): ``M = diag(A)``, ``B = diag(B)``, ``Kq = dc/dq (q_m)`` (the
  configuration terms, linearised: they couple the joints), ``d_m = c(q_m)`` plus Coulomb
  friction ``C sgn(dq)``. ``A`` and ``B`` are widened to ``value +- coverage * std``.
* **rigid** members (eq. 15 with eq. 16's gravity cancellation): ``M = D^-1 (Jo + M(q_m))``
  with its off-diagonal coupling, ``B = D^-1 K``, ``Kq = (1 - alpha) D^-1 dg/dq`` (the part
  of gravity eq. 16 leaves), widened by ``inertia_rel_std``: the whole of ``Jo + M`` scaled
  by ``1 +- coverage * std``, and a "coupling" corner with the diagonal scaled down and the
  off-diagonal up (the worst case for diagonal dominance). Viscous ``B`` is widened by the
  compact section's viscous std (the same quantity in voltage units).

The configuration grid is the circle task and a tube around it: angles around circles of
radius ``radius * (0.5, 1, 1.5)`` and the centre, solved on the elbow branch ``th3 > 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from control.tracking import ArmKinematics, CircleTask
from errors import ConfigError

#: radii of the configuration grid, as fractions of the circle's radius (0: the centre).
DEFAULT_RADII = (0.0, 0.5, 1.0, 1.5)


@dataclass(frozen=True)
class PlantMember:
    """One linear plant of the family (voltage units).

    Attributes:
        name: e.g. ``"rigid c3 M+30%"``.
        source: ``"compact"`` (eq. 19) or ``"rigid"`` (eq. 15).
        q: (n,) rad, the configuration it is linearised at.
        M: (n, n) V s^2/rad, inertia.
        B: (n, n) V s/rad, viscous (back-EMF and friction).
        Kq: (n, n) V/rad, stiffness of the configuration or residual gravity terms.
        offset: (n,) V, the constant load at ``q`` (``c(q)`` or residual gravity).
        coulomb: (n,) V, sliding Coulomb friction.
    """

    name: str
    source: str
    q: np.ndarray
    M: np.ndarray
    B: np.ndarray
    Kq: np.ndarray
    offset: np.ndarray
    coulomb: np.ndarray

    @property
    def n(self) -> int:
        return int(self.M.shape[0])

    def frequency_response(self, s: np.ndarray) -> np.ndarray:
        """``Gp(s) = (M s^2 + B s + Kq)^-1``: s (F,) complex -> (F, n, n) rad/V."""
        s = np.asarray(s, complex)[:, None, None]
        return np.linalg.inv(self.M * s**2 + self.B * s + self.Kq)

    def state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``(A, B)`` with state ``[q - q_m, dq]`` (2n) and input ``v`` (n)."""
        n = self.n
        Mi = np.linalg.inv(self.M)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ self.Kq, -Mi @ self.B]])
        return A, np.vstack([np.zeros((n, n)), Mi])

    def open_loop_unstable_poles(self) -> int:
        """Number of poles of ``Gp`` with real part > 1e-9 (``det(M s^2 + B s + Kq) = 0``)."""
        A, _ = self.state_space()
        return int(np.sum(np.linalg.eigvals(A).real > 1e-9))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "source": self.source, "q": self.q.tolist(),
                "M_diag": np.diag(self.M).tolist(), "B_diag": np.diag(self.B).tolist()}


@dataclass(frozen=True)
class PlantFamily:
    """The members and how they were made.

    Attributes:
        members: the plants.
        configurations: (C, n) rad, the configuration grid.
        description: the grid and widening, as it goes into the certificate.
    """

    members: tuple[PlantMember, ...]
    configurations: np.ndarray
    description: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.members[0].n

    def __len__(self) -> int:
        return len(self.members)

    def subset(self, source: str) -> "PlantFamily":
        """The members of one source (``"compact"`` or ``"rigid"``)."""
        return PlantFamily(tuple(m for m in self.members if m.source == source), self.configurations,
                           self.description)

    def to_dict(self) -> dict[str, Any]:
        return {**self.description, "size": len(self.members),
                "configurations": np.round(self.configurations, 6).tolist()}


def configuration_grid(kin: ArmKinematics, task: CircleTask, angles: int = 8,
                       radii: tuple[float, ...] = DEFAULT_RADII) -> np.ndarray:
    """Configurations on and around the circle: (C, 3) rad.

    Args:
        kin: the arm.
        task: the circle (its plane is ``Y = b``).
        angles: points per circle.
        radii: fractions of ``task.radius``; 0 is the centre (one point).
    """
    a, b, c = task.centre
    pts = []
    for frac in radii:
        if frac == 0.0:
            pts.append((a, b, c))
            continue
        for ph in np.linspace(0.0, 2 * np.pi, angles, endpoint=False):
            rr = frac * task.radius
            pts.append((a + rr * np.sin(ph), b, c + rr * np.cos(ph)))
    return kin.inverse(np.array(pts), task.elbow)


def _jacobian_fd(fun, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of ``fun: (n,) -> (n,)``."""
    n = q.size
    J = np.zeros((n, n))
    for k in range(n):
        dq = np.zeros(n)
        dq[k] = h
        J[:, k] = (fun(q + dq) - fun(q - dq)) / (2 * h)
    return J


def _levels(std: np.ndarray, coverage: float) -> list[tuple[str, np.ndarray]]:
    """``[("", 0), ("-", -k std), ("+", +k std)]``, only the nominal when std is zero."""
    if not np.any(std > 0):
        return [("", np.zeros_like(std))]
    return [("", np.zeros_like(std)), ("-", -coverage * std), ("+", coverage * std)]


def compact_members(model_file: Any, configurations: np.ndarray, coverage: float) -> list[PlantMember]:
    """The eq. 19 members (see the module docstring)."""
    cm = model_file.compact
    n = cm.n
    std = cm.std or {}
    s_A = np.asarray(std.get("inertia", np.zeros(n)), float)
    s_B = np.asarray(std.get("viscous", np.zeros(n)), float)
    if np.any(cm.inertia <= 0):
        bad = int(np.argmin(cm.inertia))
        raise ConfigError(f"model.json: compact.inertia of {cm.joint_names[bad]} is {cm.inertia[bad]}; the sampled "
                          "analysis needs every joint second order (inertia > 0). The paper prints 0 for joint 3; "
                          "PAPER_NOTES section 5 reads 0.2. Fix the model or identify it.")
    out = []
    for ci, q in enumerate(configurations):
        Kq = _jacobian_fd(cm.config_torque, q)
        offset = cm.config_torque(q)
        for la, dA in _levels(s_A, coverage):
            for lb, dB in _levels(s_B, coverage):
                A = cm.inertia + dA
                B = cm.viscous + dB
                if np.any(A <= 0) or np.any(B <= 0):
                    raise ConfigError(f"model.json: compact inertia/viscous minus {coverage} std is not positive "
                                      f"(A = {A.tolist()}, B = {B.tolist()}); the std values are too large to "
                                      "certify anything, or lower --coverage")
                tag = (f" A{la}" if la else "") + (f" B{lb}" if lb else "")
                out.append(PlantMember(f"compact c{ci}{tag}", "compact", q.copy(), np.diag(A), np.diag(B), Kq,
                                       offset, cm.coulomb.copy()))
    return out


def rigid_members(robot: Any, configurations: np.ndarray, coverage: float, inertia_rel_std: float,
                  viscous_std: np.ndarray, gravity_compensation: float = 1.0) -> list[PlantMember]:
    """The rigid-body members (see the module docstring); ``robot`` is a ``RobotModel``."""
    act = robot.actuators
    Dinv = 1.0 / np.asarray(act.input_gain, float)
    k = coverage * inertia_rel_std
    if k >= 1.0:
        raise ConfigError(f"inertia_rel_std {inertia_rel_std} x coverage {coverage} >= 1: the family would hold "
                          "zero or negative inertia; lower --coverage or identify the arm better")
    corners = [("", 1.0, 1.0)] if k == 0 else [("", 1.0, 1.0), (f" M-{100 * k:.0f}%", 1 - k, 1 - k),
                                               (f" M+{100 * k:.0f}%", 1 + k, 1 + k),
                                               (f" coupling+{100 * k:.0f}%", 1 - k, 1 + k)]
    B0 = Dinv * np.asarray(act.viscous, float)
    out = []
    residual = 1.0 - gravity_compensation
    for ci, q in enumerate(configurations):
        Mq = robot.mass_matrix(q)
        G = _jacobian_fd(robot.gravity, q)
        Kq = residual * Dinv[:, None] * G
        offset = residual * Dinv * robot.gravity(q)
        for name, dscale, oscale in corners:
            Ms = Mq * oscale
            Ms[np.diag_indices_from(Ms)] = np.diag(Mq) * dscale
            if np.any(np.linalg.eigvalsh(Ms) <= 0):
                continue  # not a physical inertia: outside the family
            for lb, dB in _levels(np.asarray(viscous_std, float), coverage):
                B = B0 + dB
                if np.any(B <= 0):
                    raise ConfigError("model.json: viscous minus coverage x std is not positive; lower --coverage")
                out.append(PlantMember(f"rigid c{ci}{name}{(' B' + lb) if lb else ''}", "rigid", q.copy(),
                                       Dinv[:, None] * Ms, np.diag(B), Kq, offset,
                                       Dinv * np.asarray(act.coulomb, float)))
    return out


def plant_family(model_file: Any, kin: ArmKinematics, task: CircleTask, coverage: float = 3.0,
                 angles: int = 8, radii: tuple[float, ...] = DEFAULT_RADII,
                 gravity_compensation: float = 1.0, robot: Any = None,
                 sources: tuple[str, ...] = ("compact", "rigid")) -> PlantFamily:
    """Build the family from ``model.json`` (an ``ident.model_file.ModelFile``).

    Args:
        model_file: the identified model.
        kin, task: the arm and the circle; the grid is :func:`configuration_grid`.
        coverage: how many standard deviations the parameters are widened by (3: the
            certificate covers +-3 sigma).
        angles, radii: the configuration grid.
        gravity_compensation: fraction of ``g`` eq. 16 cancels on the rigid arm.
        robot: the rigid arm (``model_file.rigid_robot()`` when None).
        sources: which members to build, ``"compact"`` and/or ``"rigid"`` (the rigid ones
            only when model.json has a rigid-body section).
    """
    if coverage < 0:
        raise ConfigError(f"coverage {coverage} must be >= 0 (number of standard deviations)")
    bad = set(sources) - {"compact", "rigid"}
    if bad or not sources:
        raise ConfigError(f"plant family sources {sorted(sources)}: choose 'compact' and/or 'rigid'")
    configurations = configuration_grid(kin, task, angles, radii)
    members = compact_members(model_file, configurations, coverage) if "compact" in sources else []
    if "rigid" in sources:
        robot = robot if robot is not None else model_file.rigid_robot()
        if robot is None and "compact" not in sources:
            raise ConfigError("model.json has no rigid-body section (or no URDF); use the compact family")
    else:
        robot = None
    n_rigid = 0
    if robot is not None:
        if robot.n != model_file.n:
            raise ConfigError(f"model.json: the rigid body has {robot.n} joints, the compact model {model_file.n}")
        s_B = np.asarray((model_file.compact.std or {}).get("viscous", np.zeros(model_file.n)), float)
        rigid = rigid_members(robot, configurations, coverage, model_file.inertia_rel_std, s_B,
                              gravity_compensation)
        members += rigid
        n_rigid = len(rigid)
    description = {
        "linearisation": "M ddq + B dq + Kq (q - q_m) = v - d_m at each configuration q_m (voltage units)",
        "configuration_grid": {"task": task.to_dict(), "angles": angles,
                               "radii_m": [float(f * task.radius) for f in radii],
                               "count": int(configurations.shape[0])},
        "widening": {"coverage_sigma": coverage, "inertia_rel_std": model_file.inertia_rel_std,
                     "compact_std": model_file.compact.std or {},
                     "rigid_corners": "Jo + M scaled by 1 -+ coverage x inertia_rel_std; coupling corner: "
                                      "diagonal x (1 - k), off-diagonal x (1 + k)"},
        "members": {"compact": len(members) - n_rigid, "rigid": n_rigid},
        "neglected": "Coriolis and centrifugal terms (path speed ~0.01 m/s), the change of configuration during "
                     "a sample, Coulomb friction (a nonlinearity: docs/control.md section 8)",
        "gravity_compensation": gravity_compensation,
    }
    return PlantFamily(tuple(members), configurations, description)
