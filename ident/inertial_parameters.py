"""Inertial parameters of rigid bodies: orders, physical consistency, log-Cholesky.

One body has ten inertial parameters. Tools disagree on their order and on the point the
inertia is taken about; this module is the one tested place that converts between them
(:func:`convert_parameters`). The orders, per body:

=============  ===================================================================  ============
order          values                                                               inertia about
=============  ===================================================================  ============
``pinocchio``  ``[m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]``                    frame origin
``khalil``     ``[XX, XY, XZ, YY, YZ, ZZ, MX, MY, MZ, M]``                          frame origin
``figaroh``    ``[Ixx, Ixy, Ixz, Iyy, Iyz, Izz, mx, my, mz, m]``                    frame origin
``urdf``       ``[m, cx, cy, cz, ixx, ixy, ixz, iyy, iyz, izz]``                    centre of mass
=============  ===================================================================  ============

Units: ``m`` kg, ``mx = m cx`` kg m, ``c`` m, inertias kg m^2. Products of inertia are the
off-diagonal *elements of the inertia matrix* (``Ixy = -int x y dm``) in every order, as
Pinocchio, Khalil & Dombre and the URDF all write them.

- ``pinocchio`` is ``pin.Inertia.toDynamicParameters()`` about the joint frame (for a URDF,
  the frame of the joint's child link). It is the project's internal order.
- ``khalil`` is the standard parameter vector of SYMORO / OpenSYMORO (``inert_names =
  ('XX', 'XY', 'XZ', 'YY', 'YZ', 'ZZ', 'MX', 'MY', 'MZ', 'M')`` in pysymoro). SYMORO takes it
  about the modified Denavit-Hartenberg frame of the link; this module only reorders, it
  does not move the reference frame.
- ``figaroh`` is FIGAROH's standard parameter order, checked in its sources:
  ``reorder_inertial_parameters`` ("Pinocchio order [m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz,
  Izz] to desired order [Ixx, Ixy, Ixz, Iyy, Iyz, Izz, mx, my, mz, m]", index map
  ``[4, 5, 7, 6, 8, 9, 1, 2, 3, 0]``) and ``build_regressor_basic``, which reorders the
  regressor columns the same way. The frame is Pinocchio's joint frame (FIGAROH starts from
  ``toDynamicParameters``). It is the same permutation as ``khalil``, with lower-case names.
  Caution: recent ``figaroh-plus`` versions comment that reordering out and name the
  parameters in Pinocchio's order; state which one a file uses.
- ``urdf`` is the URDF's ``<inertial>`` (``rpy="0 0 0"``): mass, centre of mass, inertia
  about the centre of mass. Converting to or from it is nonlinear (parallel-axis theorem).

Physical consistency (Wensing, Kim & Slotine 2017): a body is realizable iff its
pseudo-inertia ``J = int [x; 1][x; 1]^T dm`` (4x4) is positive definite; equivalently the
mass is positive and the principal moments about the centre of mass satisfy the strict
triangle inequalities. The log-Cholesky parameters (Rucker & Wensing 2022) map all of
``R^10`` onto exactly those bodies, so an optimizer over them (IPOPT through CasADi) can
only produce physically consistent bodies.

Example:
    >>> import numpy as np
    >>> pi = np.array([2.0, 0.2, 0.0, 0.4, 0.5, 0.0, 0.6, 0.0, 0.0, 0.3])
    >>> convert_parameters(pi, "pinocchio", "khalil").tolist()
    [0.5, 0.0, 0.0, 0.6, 0.0, 0.3, 0.2, 0.0, 0.4, 2.0]
    >>> bool(np.allclose(log_cholesky_to_dynamic(dynamic_to_log_cholesky(pi)), pi))
    True
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from errors import ConfigError

#: Parameters of one body.
PARAMS_PER_BODY = 10

#: The named orders :func:`convert_parameters` knows.
ORDERS: tuple[str, ...] = ("pinocchio", "khalil", "figaroh", "urdf")

#: Short parameter names per order (prefixed with the body name by :func:`parameter_names`).
ORDER_NAMES: dict[str, tuple[str, ...]] = {
    "pinocchio": ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz"),
    "khalil": ("XX", "XY", "XZ", "YY", "YZ", "ZZ", "MX", "MY", "MZ", "M"),
    "figaroh": ("Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz", "mx", "my", "mz", "m"),
    "urdf": ("m", "cx", "cy", "cz", "ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
}

# For each linear order, the Pinocchio index of each of its entries: theta_order = pi[idx].
_FROM_PINOCCHIO: dict[str, tuple[int, ...]] = {
    "pinocchio": (0, 1, 2, 3, 4, 5, 6, 7, 8, 9),
    "khalil": (4, 5, 7, 6, 8, 9, 1, 2, 3, 0),
    "figaroh": (4, 5, 7, 6, 8, 9, 1, 2, 3, 0),
}

#: Names of the ten log-Cholesky parameters, in Pinocchio's ``LogCholeskyParameters`` order
#: (checked against ``pin.LogCholeskyParameters(phi).toDynamicParameters()``).
LOG_CHOLESKY_NAMES: tuple[str, ...] = ("alpha", "d1", "d2", "d3", "s12", "s23", "s13", "t1", "t2", "t3")


# -- orders -----------------------------------------------------------------------------
def _check_order(order: str) -> str:
    if order not in ORDERS:
        raise ConfigError(f"unknown inertial-parameter order {order!r}; known orders are {list(ORDERS)}")
    return order


def _blocks(theta: Sequence[float] | np.ndarray, what: str = "theta") -> np.ndarray:
    """``theta: (10 nb,)`` as a float ``(nb, 10)`` array (a copy), checked."""
    arr = np.array(theta, dtype=float)
    if arr.ndim != 1 or arr.size == 0 or arr.size % PARAMS_PER_BODY:
        raise ConfigError(f"{what}: expected a vector of 10 values per body, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what}: contains NaN or infinite values at {np.flatnonzero(~np.isfinite(arr)).tolist()}")
    return arr.reshape(-1, PARAMS_PER_BODY)


def order_permutation(from_order: str, to_order: str) -> np.ndarray:
    """``(10,)`` indices ``p`` with ``theta_to = theta_from[p]`` for one body, linear orders only.

    The same indices reorder regressor columns: ``Y_to = Y_from[:, p]`` keeps
    ``Y_to @ theta_to == Y_from @ theta_from`` (stack ``p + 10 k`` for body ``k``).

    Raises:
        ConfigError: an unknown order, or ``"urdf"`` (not a permutation: use
            :func:`convert_parameters`).
    """
    for order in (_check_order(from_order), _check_order(to_order)):
        if order not in _FROM_PINOCCHIO:
            raise ConfigError(f"order {order!r} is not a reordering of Pinocchio's (the inertia is about the "
                              "centre of mass); use convert_parameters for it")
    to_pin = np.argsort(_FROM_PINOCCHIO[from_order])  # theta_from[to_pin] is Pinocchio's order
    return to_pin[list(_FROM_PINOCCHIO[to_order])]


def _skew_square(c: np.ndarray) -> np.ndarray:
    """``S(c)^T S(c) = |c|^2 1 - c c^T`` (3, 3): the parallel-axis term per unit mass."""
    return float(c @ c) * np.eye(3) - np.outer(c, c)


def _inertia_matrix(pi10: np.ndarray) -> np.ndarray:
    """(3, 3) kg m^2, the rotational inertia about the frame origin of Pinocchio's ``pi10``."""
    _, _, _, _, ixx, ixy, iyy, ixz, iyz, izz = pi10
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _pinocchio_to_urdf(pi10: np.ndarray, body: str) -> np.ndarray:
    m, h = pi10[0], pi10[1:4]
    if m == 0.0:
        if np.any(h != 0.0):
            raise ConfigError(f"{body}: mass is 0 but the first moment m c = {h.tolist()} kg m is not; "
                              "the centre of mass is undefined, so there is no URDF <inertial> for it")
        c = np.zeros(3)
    else:
        c = h / m
    ic = _inertia_matrix(pi10) - m * _skew_square(c)  # parallel-axis theorem, origin -> COM
    return np.array([m, *c, ic[0, 0], ic[0, 1], ic[0, 2], ic[1, 1], ic[1, 2], ic[2, 2]])


def _urdf_to_pinocchio(u10: np.ndarray) -> np.ndarray:
    m, c = u10[0], u10[1:4]
    ixx, ixy, ixz, iyy, iyz, izz = u10[4:]
    io = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]) + m * _skew_square(c)
    return np.array([m, *(m * c), io[0, 0], io[0, 1], io[1, 1], io[0, 2], io[1, 2], io[2, 2]])


def convert_parameters(theta: Sequence[float] | np.ndarray, from_order: str, to_order: str) -> np.ndarray:
    """Convert inertial parameters between named orders (see the module docstring).

    Args:
        theta: ``(10,)`` one body or ``(10 nb,)`` bodies stacked, in ``from_order``.
        from_order, to_order: one of :data:`ORDERS`.

    Returns:
        ``theta`` in ``to_order``, same shape. Linear orders are exact permutations; the
        ``urdf`` order goes through the parallel-axis theorem ``I_O = I_c + m S(c)^T S(c)``.

    Raises:
        ConfigError: unknown order, a length that is not a multiple of 10, NaN, or (to
            ``urdf``) a massless body with a nonzero first moment.
    """
    _check_order(from_order)
    _check_order(to_order)
    blocks = _blocks(theta)
    if from_order == to_order:
        return blocks.reshape(-1)
    if from_order == "urdf":
        pin_blocks = np.array([_urdf_to_pinocchio(b) for b in blocks])
    else:
        pin_blocks = blocks[:, np.argsort(_FROM_PINOCCHIO[from_order])]
    if to_order == "urdf":
        out = np.array([_pinocchio_to_urdf(b, f"body {k}") for k, b in enumerate(pin_blocks)])
    else:
        out = pin_blocks[:, list(_FROM_PINOCCHIO[to_order])]
    return out.reshape(-1)


def parameter_names(body_names: Sequence[str], order: str = "pinocchio") -> list[str]:
    """``10 nb`` readable names ``<body>.<parameter>``, e.g. ``link2.m, link2.mx, ..., link2.Izz``."""
    short = ORDER_NAMES[_check_order(order)]
    return [f"{body}.{p}" for body in body_names for p in short]


# -- physical consistency ---------------------------------------------------------------
def pseudo_inertia(pi10: Sequence[float] | np.ndarray) -> np.ndarray:
    """(4, 4) pseudo-inertia ``J = [[Sigma, h], [h^T, m]]`` of one body, Pinocchio order.

    ``Sigma = tr(I)/2 * 1 - I`` (kg m^2) is the second moment ``int x x^T dm`` about the frame
    origin, ``h = m c`` (kg m). Same as ``pin.PseudoInertia.FromDynamicParameters(pi10)``.
    """
    pi10 = _blocks(pi10, "pi10")
    if pi10.shape[0] != 1:
        raise ConfigError(f"pi10: expected the 10 parameters of one body, got {pi10.size} values")
    pi10 = pi10[0]
    inertia = _inertia_matrix(pi10)
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    J[:3, 3] = J[3, :3] = pi10[1:4]
    J[3, 3] = pi10[0]
    return J


def _com_second_moments(pi10: np.ndarray) -> np.ndarray:
    """(3,) kg m^2, eigenvalues of the second moment about the COM, ``(I_i + I_j - I_k)/2``.

    This is the Schur complement ``Sigma - h h^T / m`` of ``J``: with ``m > 0``, ``J`` is
    positive definite iff these are positive (the strict triangle inequalities).
    """
    J = pseudo_inertia(pi10)
    sigma_c = J[:3, :3] - np.outer(J[:3, 3], J[:3, 3]) / J[3, 3]
    return np.linalg.eigvalsh(sigma_c)


def is_physically_consistent(pi10: Sequence[float] | np.ndarray, tol: float = 0.0) -> bool:
    """True iff the body could exist: its pseudo-inertia ``J`` is positive definite.

    Tested as ``m > 0`` and every second moment about the centre of mass (the principal
    moments' triangle margins ``(I_i + I_j - I_k)/2``) ``> -tol``.

    Args:
        pi10: (10,) Pinocchio order.
        tol: kg m^2, ``>= 0``; 0 demands strict positive definiteness (a point mass or a
            body flat as a plane is refused); a small ``tol`` admits such limiting bodies
            and rounding.
    """
    pi10 = np.asarray(pi10, float)
    if not pi10[0] > 0.0:
        return False
    return bool(np.min(_com_second_moments(pi10)) > -tol)


@dataclass(frozen=True)
class BodyViolation:
    """One physically inconsistent body.

    Attributes:
        index: position of the body in ``theta`` (0-based).
        body: its name.
        reason: what is wrong, in words.
        mass: kg.
        principal_moments: (3,) kg m^2, eigenvalues of the inertia about the centre of mass
            (empty when the mass is not positive and the COM is undefined).
    """

    index: int
    body: str
    reason: str
    mass: float
    principal_moments: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "body": self.body, "reason": self.reason, "mass": self.mass,
                "principal_moments": list(self.principal_moments)}


@dataclass(frozen=True)
class ConsistencyReport:
    """Physical consistency of a stacked parameter vector; ``violations`` lists the bad bodies."""

    bodies: tuple[str, ...]
    violations: tuple[BodyViolation, ...]
    tol: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.violations

    def message(self) -> str:
        """One line per violating body (empty when :attr:`ok`)."""
        return "; ".join(f"body {v.body!r} (#{v.index}): {v.reason}" for v in self.violations)

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "tol": self.tol, "bodies": list(self.bodies),
                "violations": [v.to_dict() for v in self.violations]}


def _violation(index: int, body: str, pi10: np.ndarray, tol: float) -> BodyViolation | None:
    m = float(pi10[0])
    if not m > 0.0:
        return BodyViolation(index, body, f"mass {m:.6g} kg is not positive", m, ())
    c = pi10[1:4] / m
    moments = np.linalg.eigvalsh(_inertia_matrix(pi10) - m * _skew_square(c))
    margins = _com_second_moments(pi10)
    if np.min(margins) > -tol:
        return None
    a, b, cc = moments  # ascending: the binding inequality is a + b > cc
    if a <= 0.0:
        reason = (f"principal moment {a:.6g} kg m^2 about the centre of mass is not positive "
                  f"(moments {a:.6g}, {b:.6g}, {cc:.6g})")
    else:
        reason = (f"principal moments about the centre of mass ({a:.6g}, {b:.6g}, {cc:.6g}) kg m^2 break "
                  f"the triangle inequality: {a:.6g} + {b:.6g} <= {cc:.6g}")
    return BodyViolation(index, body, reason, m, tuple(float(x) for x in moments))


def consistency_report(theta: Sequence[float] | np.ndarray, body_names: Sequence[str] | None = None,
                       tol: float = 0.0) -> ConsistencyReport:
    """Check every body of ``theta: (10 nb,)`` (Pinocchio order); list those that are not consistent.

    Args:
        theta: stacked parameters, Pinocchio order.
        body_names: ``nb`` names for the messages (default ``body0, body1, ...``).
        tol: kg m^2, as in :func:`is_physically_consistent`.
    """
    blocks = _blocks(theta)
    names = tuple(body_names) if body_names is not None else tuple(f"body{k}" for k in range(len(blocks)))
    if len(names) != len(blocks):
        raise ConfigError(f"theta has {len(blocks)} bodies but {len(names)} body names were given")
    found = (_violation(k, names[k], b, tol) for k, b in enumerate(blocks))
    return ConsistencyReport(names, tuple(v for v in found if v is not None), tol)


# -- log-Cholesky (Rucker & Wensing 2022) -----------------------------------------------
def _log_cholesky_terms(phi: Any, exp: Callable[[Any], Any]) -> list[Any]:
    """The ten Pinocchio-order parameters of one body from its log-Cholesky ``phi``.

    Written once for numpy and CasADi (``exp`` is ``np.exp`` or ``casadi.exp``).
    ``J = U U^T`` with ``U = e^alpha [[e^d1, s12, s13, t1], [0, e^d2, s23, t2],
    [0, 0, e^d3, t3], [0, 0, 0, 1]]``, so ``m = e^(2 alpha)``, ``c = t`` and
    ``Sigma = m (L L^T + t t^T)`` with ``L`` the upper-left 3x3 block of ``U / e^alpha``;
    then ``I = tr(Sigma) 1 - Sigma``.
    """
    alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3 = (phi[i] for i in range(PARAMS_PER_BODY))
    e1, e2, e3 = exp(d1), exp(d2), exp(d3)
    # Sigma / m = L L^T + t t^T, entry by entry
    s00 = e1 * e1 + s12 * s12 + s13 * s13 + t1 * t1
    s11 = e2 * e2 + s23 * s23 + t2 * t2
    s22 = e3 * e3 + t3 * t3
    s01 = s12 * e2 + s13 * s23 + t1 * t2
    s02 = s13 * e3 + t1 * t3
    s12_ = s23 * e3 + t2 * t3
    m = exp(2 * alpha)
    return [m, m * t1, m * t2, m * t3, m * (s11 + s22), -m * s01, m * (s00 + s22), -m * s02, -m * s12_,
            m * (s00 + s11)]


def log_cholesky_to_dynamic(phi: Sequence[float] | np.ndarray) -> np.ndarray:
    """Pinocchio-order parameters from log-Cholesky parameters, numpy.

    Args:
        phi: ``(10,)`` ``[alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3]`` (Pinocchio's
            ``LogCholeskyParameters`` order), or ``(10 nb,)`` stacked. Any real values.

    Returns:
        ``pi``, same shape, always physically consistent; equals
        ``pin.LogCholeskyParameters(phi).toDynamicParameters()``.
    """
    blocks = _blocks(phi, "phi")
    return np.concatenate([np.array(_log_cholesky_terms(b, np.exp), float) for b in blocks])


def log_cholesky_to_dynamic_casadi(phi: Any) -> Any:
    """Symbolic :func:`log_cholesky_to_dynamic` for CasADi (IPOPT over ``phi``).

    Args:
        phi: ``casadi.SX`` or ``casadi.MX`` (or ``DM``) with ``10 nb`` elements (a column).

    Returns:
        A ``(10 nb, 1)`` expression of the same CasADi type, Pinocchio order.
    """
    import casadi as ca  # only the CasADi callers pay for the import

    n = int(phi.numel())
    if n == 0 or n % PARAMS_PER_BODY:
        raise ConfigError(f"phi: expected 10 values per body, got {phi.shape}")
    flat = ca.reshape(phi, n, 1)
    terms = [t for k in range(n // PARAMS_PER_BODY)
             for t in _log_cholesky_terms(flat[k * PARAMS_PER_BODY:(k + 1) * PARAMS_PER_BODY], ca.exp)]
    return ca.vertcat(*terms)


def _dynamic_to_log_cholesky_body(pi10: np.ndarray, body: str) -> np.ndarray:
    violation = _violation(0, body, pi10, 0.0)
    if violation is not None:
        raise ConfigError(f"{body}: not strictly physically consistent, so it has no log-Cholesky "
                          f"parameters: {violation.reason}")
    m = pi10[0]
    t = pi10[1:4] / m
    sigma = pseudo_inertia(pi10)[:3, :3]
    A = sigma / m - np.outer(t, t)  # = L L^T, L upper triangular (a "reversed" Cholesky)
    # Solve L L^T = A from the bottom-right corner up; each pivot is positive for a PD A.
    e3 = np.sqrt(A[2, 2])
    s13, s23 = A[0, 2] / e3, A[1, 2] / e3
    p2 = A[1, 1] - s23 * s23
    e2 = np.sqrt(p2) if p2 > 0 else np.nan
    s12 = (A[0, 1] - s13 * s23) / e2
    p1 = A[0, 0] - s12 * s12 - s13 * s13
    if not (A[2, 2] > 0 and p2 > 0 and p1 > 0):  # rounding at the consistency boundary
        raise ConfigError(f"{body}: the second moment about the centre of mass is numerically singular "
                          f"(pivots {A[2, 2]:.3g}, {p2:.3g}, {p1:.3g}); the body is too close to a point, rod or "
                          "plane to have log-Cholesky parameters")
    e1 = np.sqrt(p1)
    return np.array([0.5 * np.log(m), np.log(e1), np.log(e2), np.log(e3), s12, s23, s13, *t])


def dynamic_to_log_cholesky(pi: Sequence[float] | np.ndarray,
                            body_names: Sequence[str] | None = None) -> np.ndarray:
    """Log-Cholesky parameters of strictly consistent bodies; the inverse of :func:`log_cholesky_to_dynamic`.

    Pinocchio does not expose this direction. ``alpha = ln(m)/2``, ``t = c`` and ``L`` the
    upper-triangular factor of ``Sigma_c / m = L L^T`` (``Sigma_c`` the second moment about
    the centre of mass), ``d_i = ln L_ii``.

    Args:
        pi: ``(10,)`` or ``(10 nb,)`` Pinocchio order.
        body_names: names for the error messages.

    Raises:
        ConfigError: a body with mass ``<= 0`` or principal moments that break the strict
            triangle inequalities (its name and the violated condition in the message).
    """
    blocks = _blocks(pi, "pi")
    names = list(body_names) if body_names is not None else [f"body {k}" for k in range(len(blocks))]
    if len(names) != len(blocks):
        raise ConfigError(f"pi has {len(blocks)} bodies but {len(names)} body names were given")
    return np.concatenate([_dynamic_to_log_cholesky_body(b, names[k]) for k, b in enumerate(blocks)])


__all__ = [
    "LOG_CHOLESKY_NAMES", "ORDERS", "ORDER_NAMES", "PARAMS_PER_BODY", "BodyViolation", "ConsistencyReport",
    "consistency_report", "convert_parameters", "dynamic_to_log_cholesky", "is_physically_consistent",
    "log_cholesky_to_dynamic", "log_cholesky_to_dynamic_casadi", "order_permutation", "parameter_names",
    "pseudo_inertia",
]
