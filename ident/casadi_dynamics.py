"""Symbolic (CasADi) rigid-body dynamics of a serial arm, linear in its inertial parameters.

A recursive Newton-Euler algorithm written once for CasADi ``SX``/``MX`` from the Pinocchio
model's joint placements and axes (any serial chain of revolute joints, aligned or not, and
prismatic joints), with the 10 inertial parameters of every body as *symbols*, in
Pinocchio's order about each joint frame (``m, m cx, m cy, m cz, Ixx, Ixy, Iyy, Ixz, Iyz,
Izz``). It is the same model as ``pin.rnea`` / ``pin.aba`` (tested against them), but its
parameters can be decision variables of an NLP, which Pinocchio's pip wheel (no
``pinocchio.casadi``) cannot offer.

Forward dynamics: ``ddq = (M(q) + diag(armature))^-1 (tau - b(q, dq))`` with the columns of
``M`` and the bias ``b = h + g`` from ``n + 1`` RNEA passes (cheap for the few joints of an
arm; the symbolic 3x3 solve is exact).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from errors import ConfigError

_AXES = {"RX": (0, 1, 0), "RY": (1, 1, 0), "RZ": (2, 1, 0), "PX": (0, 0, 1), "PY": (1, 0, 1), "PZ": (2, 0, 1)}


def _joint_axes(model: pin.Model) -> list[tuple[np.ndarray, bool]]:
    """(axis in the joint frame, is_revolute) per joint; raises for unsupported joints."""
    out = []
    for j in range(1, model.njoints):
        joint = model.joints[j]
        name = joint.shortname()
        if joint.nq != 1 or joint.nv != 1:
            raise ConfigError(f"joint {model.names[j]!r} ({name}): only 1-DOF revolute/prismatic joints are "
                              f"supported by the symbolic dynamics")
        if model.parents[j] != j - 1:
            raise ConfigError(f"joint {model.names[j]!r}: the symbolic dynamics need a serial chain")
        key = name.removeprefix("JointModel")
        if key in _AXES:
            axis = np.zeros(3)
            axis[_AXES[key][0]] = 1.0
            out.append((axis, key.startswith("R")))
        elif key in ("RevoluteUnaligned", "PrismaticUnaligned"):
            axis = np.asarray(joint.extract().axis, float).ravel()
            out.append((axis / np.linalg.norm(axis), key.startswith("R")))
        else:
            raise ConfigError(f"joint {model.names[j]!r} ({name}) is not supported by the symbolic dynamics")
    return out


def _skew(v):
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def _rotation(axis: np.ndarray, angle):
    """Rodrigues: rotation by ``angle`` about the unit ``axis`` (numeric axis, symbolic angle)."""
    S = ca.DM(np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]))
    return ca.DM.eye(3) + ca.sin(angle) * S + (1 - ca.cos(angle)) * ca.mtimes(S, S)


def _inertia(pi):
    """Rotational inertia about the joint-frame origin from Pinocchio's 10 parameters."""
    # pi = m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz  (about the origin)
    return ca.vertcat(ca.horzcat(pi[4], pi[5], pi[7]), ca.horzcat(pi[5], pi[6], pi[8]),
                      ca.horzcat(pi[7], pi[8], pi[9]))


class SymbolicArm:
    """RNEA / mass matrix / forward dynamics of ``model`` with symbolic inertial parameters."""

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.n = model.nv
        self.axes = _joint_axes(model)
        self.placements = [(np.asarray(model.jointPlacements[j].rotation), np.asarray(model.jointPlacements[j].translation))
                           for j in range(1, model.njoints)]
        self.g = np.asarray(model.gravity.linear, float)

    def rnea(self, q, dq, ddq, pi, gravity: bool = True):
        """Joint forces ``M(q) ddq + h(q, dq) + g(q)`` (no armature) for parameters ``pi`` (10 n)."""
        n = self.n
        w = ca.DM.zeros(3)
        v = ca.DM.zeros(3)
        dw = ca.DM.zeros(3)
        a = ca.DM(-self.g if gravity else np.zeros(3))  # base "accelerates up" against gravity
        rot, pos, forces, moments = [], [], [], []
        for i in range(n):
            axis, revolute = self.axes[i]
            R0, p0 = self.placements[i]
            s = ca.DM(axis)
            if revolute:
                R = ca.mtimes(ca.DM(R0), _rotation(axis, q[i]))
                p = ca.DM(p0)
            else:
                R = ca.DM(R0)
                p = ca.DM(p0) + ca.mtimes(ca.DM(R0), s) * q[i]
            Rt = R.T
            # parent quantities at the child's origin, in the child's frame
            a_o = ca.mtimes(Rt, a + ca.cross(dw, p) + ca.cross(w, ca.cross(w, p)))
            v_o = ca.mtimes(Rt, v + ca.cross(w, p))
            w_c = ca.mtimes(Rt, w)
            dw_c = ca.mtimes(Rt, dw)
            if revolute:
                w = w_c + s * dq[i]
                dw = dw_c + s * ddq[i] + ca.cross(w_c, s * dq[i])
                v, a = v_o, a_o
            else:
                w, dw = w_c, dw_c
                v = v_o + s * dq[i]
                a = a_o + s * ddq[i] + 2 * ca.cross(w_c, s * dq[i])
            b = pi[10 * i:10 * i + 10]
            m, h, I = b[0], b[1:4], _inertia(b)
            f = m * a + ca.cross(dw, h) + ca.cross(w, ca.cross(w, h))
            mo = ca.mtimes(I, dw) + ca.cross(w, ca.mtimes(I, w)) + ca.cross(h, a)
            rot.append(R)
            pos.append(p)
            forces.append(f)
            moments.append(mo)
        tau = [None] * n
        F = ca.DM.zeros(3)
        N = ca.DM.zeros(3)
        for i in reversed(range(n)):
            if i < n - 1:
                Rc, pc = rot[i + 1], pos[i + 1]
                Fc = ca.mtimes(Rc, F)
                N = moments[i] + ca.mtimes(Rc, N) + ca.cross(pc, Fc)
                F = forces[i] + Fc
            else:
                F, N = forces[i], moments[i]
            axis, revolute = self.axes[i]
            tau[i] = ca.dot(ca.DM(axis), N if revolute else F)
        return ca.vertcat(*tau)

    def mass_and_bias(self, q, dq, pi):
        """``(M(q), b(q, dq))`` without armature: ``M`` from ``n`` RNEA passes, ``b = h + g``."""
        n = self.n
        zero = ca.DM.zeros(n)
        cols = [self.rnea(q, zero, ca.DM(np.eye(n)[:, j]), pi, gravity=False) for j in range(n)]
        return ca.horzcat(*cols), self.rnea(q, dq, zero, pi, gravity=True)

    def forward_dynamics(self, q, dq, tau, pi, armature):
        """``ddq`` of eq. 15 without friction (``tau`` is the net joint torque)."""
        M, b = self.mass_and_bias(q, dq, pi)
        M = M + ca.diag(armature)
        return spd_solve(M, tau - b)


def spd_solve(M: ca.SX, b: ca.SX) -> ca.SX:
    """``M^-1 b`` for a symmetric positive definite ``M`` (n, n) by LDL' without pivoting,
    from ``M``'s lower triangle alone: the UR5's forward dynamics take 30 % fewer
    instructions than with ``ca.solve`` (the upper triangle's RNEA terms drop out too)."""
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        D[j] = M[j, j] - sum(L[j][k] ** 2 * D[k] for k in range(j))
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum(L[i][k] * L[j][k] * D[k] for k in range(j))) / D[j]
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum(L[i][k] * y[k] for k in range(i))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / D[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))
    return ca.vertcat(*x)


def aba_function(model: pin.Model) -> ca.Function:
    """``fd(q, dq, tau, pi, armature) -> ddq`` as a CasADi Function (SX inside)."""
    arm = SymbolicArm(model)
    n = arm.n
    q, dq, tau, arma = (ca.SX.sym(s, n) for s in ("q", "dq", "tau", "armature"))
    pi = ca.SX.sym("pi", 10 * n)
    return ca.Function("fd", [q, dq, tau, pi, arma], [arm.forward_dynamics(q, dq, tau, pi, arma)],
                       ["q", "dq", "tau", "pi", "armature"], ["ddq"])


def rnea_function(model: pin.Model) -> ca.Function:
    """``id(q, dq, ddq, pi) -> tau`` (no armature), for tests against ``pin.rnea``."""
    arm = SymbolicArm(model)
    n = arm.n
    q, dq, ddq = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq"))
    pi = ca.SX.sym("pi", 10 * n)
    return ca.Function("id", [q, dq, ddq, pi], [arm.rnea(q, dq, ddq, pi)])


def compact_config_torque(terms: Any, n: int, q) -> Any:
    """``c(q)`` of eq. 19 in CasADi: ``terms`` is ``[(joint, expr, weight_symbol), ...]``."""
    env = {"__builtins__": {}, "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "abs": ca.fabs,
           "sqrt": ca.sqrt, "tanh": ca.tanh, "sign": ca.sign}
    local = {f"q{i + 1}": q[i] for i in range(n)}
    c = [0] * n
    for joint, expr, weight in terms:
        c[joint] = c[joint] + weight * eval(expr, env, local)  # noqa: S307 (checked by CompactModel)
    return ca.vertcat(*c)
