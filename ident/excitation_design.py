"""Excitation design: the Fourier trajectory that makes the base parameters identifiable.

The trajectory is :class:`sim.excitation.FourierTrajectory` (Swevers et al., 1997): per joint
``q_i(t) = q0_i + w(t) p_i(t)`` with ``p_i`` a finite Fourier series of ``L`` harmonics of
``wf = 2 pi / T`` and ``w`` a fade-in ramp. Its decision variables are the sine and cosine
coefficients ``a, b`` (n, L) and, optionally, the centre ``q0`` (n,).

**The problem** solved with CasADi/IPOPT::

    min_x   J(W(x))                          J = log cond(W)  or  -log det(W^T W / N)
    s.t.    lower + m <= q(t_k)  <= upper - m
            |dq(t_k)|  <= f_v  v_max
            |ddq(t_k)| <= a_max              (only when an acceleration bound is given)
            |tau(t_k) + K dq(t_k)| <= f_u D u_max - F

on a fixed time grid ``t_k`` covering the ramp and one period. ``W`` is the base regressor
(:mod:`ident.regressor` reduced by :mod:`ident.base_parameters`, the columns the
identification fits) stacked over one period, each joint's rows divided by its torque range
``D u_max`` (so a weak wrist and a strong shoulder count alike) and each column by the
parameter's CAD size (so ``cond`` measures *relative* parameter errors, the quantity users
judge). ``tau`` is Pinocchio's ``rnea`` (armature included); the Coulomb part ``F sgn(dq)``
of the input is bounded by its worst case ``F`` so the constraint stays smooth.

**Why this split.** On a fixed grid the positions, velocities and accelerations are *linear*
in ``x``: they are written as exact CasADi expressions ``A x + c`` (IPOPT sees exact,
sparse constraint Jacobians). The objective and the input constraint need Pinocchio, which
has no CasADi bindings in this environment; they are :class:`casadi.Callback` objects with
their own Jacobian callbacks, so IPOPT stays in charge of the whole problem (line search,
constraint handling, termination) and the Hessian is IPOPT's limited-memory BFGS:

- the input constraint's Jacobian is analytic: ``computeRNEADerivatives`` gives
  ``d tau / d(q, dq, ddq)``, chained with the linear maps;
- the objective's gradient is ``dJ = <G, dW>`` with ``G`` from the SVD of ``W``
  (``G = u_1 v_1^T / s_1 - u_r v_r^T / s_r`` for ``log cond``, ``-2 W^+T`` for D-optimality),
  and ``dW`` from the regressor at perturbed states: central differences in ``q``, central
  (exact: the regressor is quadratic in ``dq``) in ``dq``, one forward difference (exact:
  linear) in ``ddq``. That is ``5 n + 1`` regressor evaluations per grid point instead of the
  ``2 n L + n`` of finite differences on ``x``, and accurate to ``1e-9``.

In the objective the Coulomb column ``sgn(dq)`` is replaced by ``tanh(dq / 0.1 rad/s)`` so
``J`` is differentiable in ``x``; the information it carries is the same.

Several random starts (seeded; the coefficients of :func:`sim.excitation.random_fourier_trajectory`
scaled into the constraints) are optimised and the best is kept. The result is then checked
on a grid four times finer than IPOPT's, each quantity padded by what it can do between two
samples (an eighth of its largest second difference), and shrunk if it strays out of the
margins: the limits hold everywhere, not only at the grid points.

**Defaults, chosen on the paper's arm.** Its joints are damped at ``K / A`` of about 5 rad/s
and it is counterbalanced, so the inertias show only in motion with content above about
1 Hz, while the input limit caps the torque at ``D u_max`` (2, 2, 1 N m) and the
potentiometers' noise, differentiated twice, grows as the 2.5th power of the filter's cutoff
(which :func:`ident.conditioning.auto_cutoff` sets at twice the top harmonic). Scored on 60 s
logs at 16 ms with potentiometer noise and no velocity column (``simulate`` then
``fit_rigid(consistent=False)``), as the median relative error of the base parameters whose
true value is not zero, median over 10 noise seeds (range in brackets):

=============================================  ===================  ===============
trajectory                                     median rel. error    cond (fit data)
=============================================  ===================  ===============
``dopt``, T = 8 s, L = 8 (the default)         1.3 % (0.7 - 3.0)    2.9e3
``cond``, T = 8 s, L = 8                       2.5 % (2.0 - 3.7)    2.2e4
``simulate``'s random one, T = 10 s, L = 5     6.8 % (2.4 - 20)     6.2e4
=============================================  ===================  ===============

These figures predate the simulator's located stick-slip events and the tracker scheduled on
``M(q_d)``, which made every log better: the default design now gives 0.54-1.0 % over seeds
3-5 (``benchmarks/bench_output_error.py``, its least-squares rows); the ranking was not re-run.

A top harmonic near 1 Hz is the sweet spot (``dopt``, seeds 0-2, against 1.1 % for (8, 8)):
(T, L) = (8, 6) 1.5 %, (8, 10) 1.7 %, (6, 6) 1.2 %, (10, 10) 1.1 %, (12, 12) 1.2 %, (20, 20)
0.9 % (but 3 minutes to design). ``dopt`` is the default because ``cond`` is blind to amplitude (``cond(c W) =
cond(W)``): it leaves the input allowance unused, and with noisy angles amplitude is what
buys accuracy. Rows weighted by the torque range or not made no clear difference (1.0 %
against 1.1 % over 8 seeds); weighting them by the joints' inertia was worse (4.4 %, 3 seeds).
"""

from __future__ import annotations

import contextlib
import ctypes
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from errors import ConfigError
from ident.base_parameters import BaseParameters, base_parameters
from ident.regressor import RegressorLayout, parameter_vector, regressor, regressor_layout
from robot.model import RobotModel
from sim.excitation import FourierTrajectory, random_fourier_trajectory

CRITERIA = ("cond", "dopt")
#: s, period of the designed trajectory (the fundamental is 1 / period Hz).
DEFAULT_PERIOD = 8.0
#: harmonics per joint: the highest is ``harmonics / period`` Hz.
DEFAULT_HARMONICS = 8
#: rad/s, width of the smooth sign that stands in for ``sgn(dq)`` in the objective.
SMOOTH_SIGN_WIDTH = 0.1
#: rad, the least peak-to-peak motion per joint a design must allow (a few sensor counts).
MIN_MOTION = 0.02


@dataclass(frozen=True)
class StartResult:
    """One random start: its criterion and condition number before and after IPOPT."""

    seed: int
    start_value: float
    start_condition: float
    value: float
    condition: float
    status: str
    iterations: int

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class ExcitationReport:
    """What the design achieved.

    Attributes:
        criterion: ``"cond"`` or ``"dopt"``.
        value: the criterion of the result: ``ln cond(W)`` for ``cond``,
            ``-ln det(W^T W / N)`` for ``dopt``.
        condition: condition number of the design matrix ``W`` (scaled base regressor).
        raw_condition: condition number of the unscaled base regressor on the same grid.
        start_condition: ``condition`` of the random start the result came from.
        starts: every start.
        position_range: (n, 2) rad, min and max of ``q`` over the ramp and a period.
        lower, upper: (n,) rad, the joint limits.
        velocity_usage, input_usage: (n,) peak ``|dq| / v_max`` and ``|u| / u_max`` (the full
            feedforward input through the plant, Coulomb included).
        acceleration_peak: (n,) rad/s^2.
        seconds: wall time of the design.
        base_names: the base parameters ``W``'s columns stand for.
        settings: the request (period, harmonics, margins, grid sizes).
    """

    criterion: str
    value: float
    condition: float
    raw_condition: float
    start_condition: float
    starts: tuple[StartResult, ...]
    position_range: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity_usage: np.ndarray
    input_usage: np.ndarray
    acceleration_peak: np.ndarray
    seconds: float
    base_names: tuple[str, ...]
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"criterion": self.criterion, "value": self.value, "condition": self.condition,
                "raw_condition": self.raw_condition, "start_condition": self.start_condition,
                "starts": [s.to_dict() for s in self.starts],
                "position_range": self.position_range.tolist(), "lower": self.lower.tolist(),
                "upper": self.upper.tolist(), "velocity_usage": self.velocity_usage.tolist(),
                "input_usage": self.input_usage.tolist(), "acceleration_peak": self.acceleration_peak.tolist(),
                "seconds": self.seconds, "base_names": list(self.base_names), "settings": self.settings,
                "units": {"position_range": "rad", "acceleration_peak": "rad/s^2", "seconds": "s",
                          "velocity_usage": "fraction of the velocity limit",
                          "input_usage": "fraction of the input limit"}}


# --------------------------------------------------------------------------------------
# linear maps: q, dq, ddq on a time grid as A x + c
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Maps:
    """``q = Aq x + cq``, ``dq = Av x``, ``ddq = Aa x`` on a grid, flattened (N n,) row-major (k, i)."""

    t: np.ndarray
    Aq: np.ndarray
    cq: np.ndarray
    Av: np.ndarray
    Aa: np.ndarray

    @property
    def N(self) -> int:
        return int(self.t.shape[0])

    def states(self, x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, n) each: positions, velocities, accelerations at ``x``."""
        return ((self.Aq @ x + self.cq).reshape(-1, n), (self.Av @ x).reshape(-1, n), (self.Aa @ x).reshape(-1, n))


class _Layout:
    """The decision vector ``x = [a_1, b_1, ..., a_n, b_n, (q0)]``, (2 n L [+ n],)."""

    def __init__(self, n: int, L: int, base_frequency: float, ramp: float, q0: np.ndarray, free_centre: bool):
        self.n, self.L, self.wf, self.ramp = n, L, base_frequency, ramp
        self.q0 = np.asarray(q0, float)
        self.free_centre = free_centre
        self.nc = 2 * n * L
        self.nx = self.nc + (n if free_centre else 0)

    def pack(self, traj: FourierTrajectory) -> np.ndarray:
        coef = np.concatenate([traj.a, traj.b], axis=1).ravel()
        return np.concatenate([coef, traj.q0]) if self.free_centre else coef

    def unpack(self, x: np.ndarray) -> FourierTrajectory:
        coef = x[:self.nc].reshape(self.n, 2 * self.L)
        q0 = x[self.nc:] if self.free_centre else self.q0
        return FourierTrajectory(np.array(q0, float), coef[:, :self.L].copy(), coef[:, self.L:].copy(),
                                 self.wf, self.ramp)

    def maps(self, t: np.ndarray, ramp: float) -> _Maps:
        """The linear maps at times ``t`` (s); ``ramp = 0`` for the steady (periodic) part."""
        n, L = self.n, self.L
        N = t.shape[0]
        # one column per coefficient, computed by the trajectory class itself (same formulas)
        basis = []
        for which in ("a", "b"):
            for l in range(L):
                c = np.zeros((1, L))
                c[0, l] = 1.0
                a, b = (c, np.zeros((1, L))) if which == "a" else (np.zeros((1, L)), c)
                basis.append(FourierTrajectory(np.zeros(1), a, b, self.wf, ramp).sample(t))
        Bq, Bv, Ba = (np.stack([s[k][:, 0] for s in basis], axis=1) for k in range(3))  # (N, 2L)
        Aq, Av, Aa = (np.zeros((N, n, self.nx)) for _ in range(3))
        for i in range(n):
            cols = slice(2 * L * i, 2 * L * (i + 1))
            Aq[:, i, cols], Av[:, i, cols], Aa[:, i, cols] = Bq, Bv, Ba
        cq = np.zeros((N, n))
        if self.free_centre:
            Aq[:, np.arange(n), self.nc + np.arange(n)] = 1.0
        else:
            cq[:] = self.q0
        return _Maps(t, Aq.reshape(N * n, self.nx), cq.ravel(), Av.reshape(N * n, self.nx),
                     Aa.reshape(N * n, self.nx))


# --------------------------------------------------------------------------------------
# the objective: a criterion of the scaled base regressor
# --------------------------------------------------------------------------------------
class _Information:
    """``W(x)`` (N n, r) on the period grid, the criterion, and its gradient."""

    def __init__(self, robot: RobotModel, layout: RegressorLayout, base: BaseParameters, maps: _Maps,
                 row_scale: np.ndarray, column_scale: np.ndarray, criterion: str):
        self.robot, self.layout, self.base, self.maps = robot, layout, base, maps
        self.row_scale = row_scale          # (n,) divides each joint's rows
        self.column_scale = column_scale    # (r,) multiplies each base column
        self.criterion = criterion
        self._cache: dict[str, Any] = {}

    def _rows(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """(M, n, r) scaled base regressor of states (M, n), smooth Coulomb column."""
        Y = regressor(self.robot, self.layout, q, dq, ddq)
        sl = self.layout.blocks.get("coulomb")
        if sl is not None:
            idx = np.arange(q.shape[1])
            Y[:, idx, sl.start + idx] = np.tanh(dq / SMOOTH_SIGN_WIDTH)
        Yb = Y[..., self.base.independent] * self.column_scale
        return Yb / self.row_scale[None, :, None]

    def matrix(self, x: np.ndarray) -> np.ndarray:
        """(N n, r) the design matrix ``W`` (rows divided by ``sqrt(N)``)."""
        n = self.robot.n
        q, dq, ddq = self.maps.states(x, n)
        return self._rows(q, dq, ddq).reshape(-1, self.base.r) / np.sqrt(q.shape[0])

    def criterion_of(self, W: np.ndarray) -> tuple[float, np.ndarray]:
        """The criterion of ``W`` and ``G = dJ/dW`` (same shape)."""
        U, s, Vt = np.linalg.svd(W, full_matrices=False)
        if s[-1] <= 1e-300:
            return 1e3, np.zeros_like(W)
        if self.criterion == "cond":
            J = float(np.log(s[0] / s[-1]))
            G = np.outer(U[:, 0], Vt[0]) / s[0] - np.outer(U[:, -1], Vt[-1]) / s[-1]
        else:
            J = float(-2.0 * np.sum(np.log(s)))
            G = -2.0 * (U / s) @ Vt
        return J, G

    def value(self, x: np.ndarray) -> float:
        key = x.tobytes()
        if self._cache.get("key") != key:
            J, G = self.criterion_of(self.matrix(x))
            self._cache = {"key": key, "J": J, "G": G}
        return self._cache["J"]

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """(nx,) ``dJ/dx`` (see the module docstring for how ``dW`` is obtained)."""
        self.value(x)
        if "grad" in self._cache:
            return self._cache["grad"]
        n, r = self.robot.n, self.base.r
        q, dq, ddq = self.maps.states(x, n)
        N = q.shape[0]
        G = self._cache["G"].reshape(N, n, r) / np.sqrt(N)   # the 1/sqrt(N) of W, once
        h = 1e-6
        eye = np.eye(n)
        # perturbed states, stacked: (2n q, 2n dq, n ddq) blocks of N samples each
        Qs, Vs, As = [], [], []
        for j in range(n):
            for sgn in (1.0, -1.0):
                Qs.append(q + sgn * h * eye[j]), Vs.append(dq), As.append(ddq)
        for j in range(n):
            for sgn in (1.0, -1.0):
                Qs.append(q), Vs.append(dq + sgn * h * eye[j]), As.append(ddq)
        for j in range(n):
            Qs.append(q), Vs.append(dq), As.append(ddq + eye[j])
        Qs.append(q), Vs.append(dq), As.append(ddq)
        Y = self._rows(np.concatenate(Qs), np.concatenate(Vs), np.concatenate(As)).reshape(5 * n + 1, N, n, r)
        Y0 = Y[-1]
        # directional sensitivities <G_k, dY_k/dz_kj>, each (N, n)
        sq = np.stack([np.einsum("kir,kir->k", G, (Y[2 * j] - Y[2 * j + 1]) / (2 * h)) for j in range(n)], axis=1)
        sv = np.stack([np.einsum("kir,kir->k", G, (Y[2 * n + 2 * j] - Y[2 * n + 2 * j + 1]) / (2 * h))
                       for j in range(n)], axis=1)
        sa = np.stack([np.einsum("kir,kir->k", G, Y[4 * n + j] - Y0) for j in range(n)], axis=1)
        m = self.maps
        grad = m.Aq.T @ sq.ravel() + m.Av.T @ sv.ravel() + m.Aa.T @ sa.ravel()
        self._cache["grad"] = grad
        return grad


# --------------------------------------------------------------------------------------
# the input constraint: rnea + viscous, normalised by its bound
# --------------------------------------------------------------------------------------
class _Input:
    """``g(x) = (tau + K dq) / bound`` (N n,) on the constraint grid, and its Jacobian."""

    def __init__(self, robot: RobotModel, maps: _Maps, bound: np.ndarray):
        self.robot, self.maps, self.bound = robot, maps, bound
        self.viscous = robot.actuators.viscous.copy()

    def value(self, x: np.ndarray) -> np.ndarray:
        q, dq, ddq = self.maps.states(x, self.robot.n)
        model, data = self.robot.model, self.robot.data
        tau = np.array([pin.rnea(model, data, q[k], dq[k], ddq[k]) for k in range(q.shape[0])])
        return ((tau + self.viscous * dq) / self.bound).ravel()

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """(N n, nx), analytic: RNEA derivatives chained with the linear maps."""
        n = self.robot.n
        q, dq, ddq = self.maps.states(x, n)
        N = q.shape[0]
        model, data = self.robot.model, self.robot.data
        Dq, Dv, Da = np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n, n))
        for k in range(N):
            dtq, dtv, M = pin.computeRNEADerivatives(model, data, q[k], dq[k], ddq[k])
            Dq[k], Dv[k] = dtq, dtv + np.diag(self.viscous)
            Da[k] = np.triu(M) + np.triu(M, 1).T   # Pinocchio fills the upper triangle only
        nx = self.maps.Aq.shape[1]
        m = self.maps
        J = sum(np.einsum("kij,kjx->kix", D, A.reshape(N, n, nx)) for D, A in ((Dq, m.Aq), (Dv, m.Av), (Da, m.Aa)))
        return (J / self.bound[None, :, None]).reshape(N * n, nx)


# --------------------------------------------------------------------------------------
# CasADi callbacks around the two Pinocchio pieces
# --------------------------------------------------------------------------------------
class _Jacobian(ca.Callback):
    """``d out / d x`` of a :class:`_Function` (inputs: ``x`` and the nominal output)."""

    def __init__(self, name: str, fn, nx: int, m: int, opts: dict):
        ca.Callback.__init__(self)
        self.fn, self.nx, self.m = fn, nx, m
        self.construct(name, opts)

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nx, 1) if i == 0 else ca.Sparsity.dense(self.m, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.m, self.nx)

    def eval(self, arg):
        return [ca.DM(np.asarray(self.fn(np.asarray(arg[0]).ravel())).reshape(self.m, self.nx))]


class _Function(ca.Callback):
    """A numeric ``x (nx,) -> out (m,)`` with a numeric Jacobian, as a CasADi function."""

    def __init__(self, name: str, value, jacobian, nx: int, m: int):
        ca.Callback.__init__(self)
        self.value_fn, self.jacobian_fn, self.nx, self.m = value, jacobian, nx, m
        self._jac: _Jacobian | None = None   # kept alive: CasADi holds only a weak reference
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nx, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.m, 1)

    def eval(self, arg):
        return [ca.DM(np.atleast_1d(self.value_fn(np.asarray(arg[0]).ravel())))]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name: str, inames, onames, opts):
        self._jac = _Jacobian(name, self.jacobian_fn, self.nx, self.m, opts)
        return self._jac


# --------------------------------------------------------------------------------------
# the design
# --------------------------------------------------------------------------------------
def _check_request(robot: RobotModel, harmonics: int, period: float, criterion: str, q0: np.ndarray,
                   position_margin: float, velocity_fraction: float, input_fraction: float,
                   acceleration_limit: np.ndarray | None, samples: int, starts: int, ramp: float) -> None:
    if criterion not in CRITERIA:
        raise ConfigError(f"criterion {criterion!r}: choose 'cond' (condition number) or 'dopt' (D-optimality)")
    if int(harmonics) != harmonics or harmonics < 1:
        raise ConfigError(f"harmonics = {harmonics}: need a whole number >= 1")
    if not np.isfinite(period) or period <= 0:
        raise ConfigError(f"period = {period} s must be > 0")
    if ramp < 0:
        raise ConfigError(f"ramp = {ramp} s must be >= 0")
    if samples < 1:
        raise ConfigError(f"samples = {samples}: need at least one grid point per period")
    if starts < 1:
        raise ConfigError(f"starts = {starts}: need at least one start")
    if not 0 < velocity_fraction <= 1 or not 0 < input_fraction <= 1:
        raise ConfigError(f"velocity_fraction {velocity_fraction} and input_fraction {input_fraction} "
                          "must be in (0, 1]")
    if acceleration_limit is not None and np.any(acceleration_limit <= 0):
        raise ConfigError(f"acceleration limit {acceleration_limit.tolist()} rad/s^2 must be > 0")
    lo, hi = robot.lower_limits, robot.upper_limits
    if position_margin < 0 or np.any(hi - lo <= 2 * position_margin):
        raise ConfigError(f"position margin {position_margin} rad leaves no room inside the joint ranges "
                          f"{np.round(hi - lo, 4).tolist()} rad")
    if q0.shape != (robot.n,):
        raise ConfigError(f"centre q0 has shape {q0.shape}, {robot.name} has {robot.n} joints")
    outside = np.nonzero((q0 < lo + position_margin) | (q0 > hi - position_margin))[0]
    if outside.size:
        j = int(outside[0])
        raise ConfigError(f"centre q0[{j}] = {q0[j]:.4g} rad of {robot.joint_names[j]} is outside its limits "
                          f"[{lo[j]:.4g}, {hi[j]:.4g}] rad less the {position_margin:g} rad margin")
    if np.any(robot.velocity_limits <= 0):
        j = int(np.nonzero(robot.velocity_limits <= 0)[0][0])
        raise ConfigError(f"{robot.joint_names[j]} has a velocity limit of {robot.velocity_limits[j]} rad/s in the "
                          "URDF: give it a positive <limit velocity=...>")


def _motion_room(robot: RobotModel, q0: np.ndarray, period: float, position_margin: float,
                 velocity_fraction: float, input_bound: np.ndarray,
                 acceleration_limit: np.ndarray | None) -> np.ndarray:
    """(n,) rad: the largest amplitude each joint alone could swing at the fundamental.

    A single sinusoid of amplitude ``X`` at ``wf = 2 pi / period`` needs ``X wf`` of velocity,
    ``X wf^2`` of acceleration and about ``M_ii X wf^2 + K_i X wf + |g_i|`` of torque; the
    smallest of the allowed ``X`` is what the limits leave. Higher harmonics only need more.
    """
    wf = 2 * np.pi / period
    room = np.minimum(q0 - robot.lower_limits, robot.upper_limits - q0) - position_margin
    vel = velocity_fraction * robot.velocity_limits / wf
    acc = np.full(robot.n, np.inf) if acceleration_limit is None else acceleration_limit / wf**2
    M = np.diag(robot.mass_matrix(q0))
    g = np.abs(robot.gravity(q0))
    torque = np.maximum(input_bound - g, 0.0) / (M * wf**2 + robot.actuators.viscous * wf)
    return np.minimum.reduce([room, vel, acc, torque])


#: (get, set) thread-count symbols of the OpenBLAS builds numpy and scipy ship
_OPENBLAS_SYMBOLS = (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
                     ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
                     ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
                     ("openblas_get_num_threads", "openblas_set_num_threads"))


@contextlib.contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Run the block with every loaded OpenBLAS on one thread (restored afterwards).

    The design makes thousands of small BLAS/LAPACK calls (an SVD of a 576 x 52 matrix per
    evaluation for the UR5). OpenBLAS's threads spin between calls; in a container with a
    CPU quota they get throttled, and such an SVD took 0.7 s instead of 1.5 ms, making a UR5
    design 6 times slower. This is what ``threadpoolctl`` does, by ``ctypes`` on the
    libraries the process has loaded; where none is found the block runs unchanged.
    """
    pools = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.lower() and "/" in line})
        for path in paths:
            lib = ctypes.CDLL(path)
            for get_name, set_name in _OPENBLAS_SYMBOLS:
                if hasattr(lib, get_name) and hasattr(lib, set_name):
                    get, put = getattr(lib, get_name), getattr(lib, set_name)
                    pools.append((put, int(get())))
                    put(1)
                    break
    except OSError:   # no /proc (not Linux) or a library that will not load: leave BLAS alone
        pass
    try:
        yield
    finally:
        for put, before in pools:
            put(before)


def design_excitation(robot: RobotModel, harmonics: int = DEFAULT_HARMONICS, period: float = DEFAULT_PERIOD,
                      criterion: str = "dopt", *, q0: np.ndarray | None = None, free_centre: bool = True,
                      position_margin: float = 0.05, velocity_fraction: float = 0.9, input_fraction: float = 0.85,
                      acceleration_limit: float | np.ndarray | None = None, samples: int | None = None,
                      starts: int = 4, seed: int = 0, ramp: float = 1.0, max_iter: int = 150,
                      scale_columns: bool = True, row_weighting: str = "input"
                      ) -> tuple[FourierTrajectory, ExcitationReport]:
    """Optimise a Fourier trajectory for identifying ``robot``'s base parameters.

    Args:
        robot: the arm (its URDF and actuator values: the CAD guess the design trusts).
        harmonics: ``L``, harmonics per joint.
        period: s, ``T``; the harmonics are at ``l / T`` Hz, ``l = 1..L``.
        criterion: ``"cond"`` (log condition number of the design matrix) or ``"dopt"``
            (``-log det`` of the information matrix).
        q0: (n,) rad, the centre and start; default ``robot.home``.
        free_centre: let IPOPT move the centre too (within the margins).
        position_margin: rad kept from every joint limit.
        velocity_fraction: peak ``|dq|`` as a fraction of the URDF's velocity limit.
        input_fraction: peak ``|u|`` (feedforward, Coulomb included) as a fraction of the
            input limit (room for the tracking controller's feedback).
        acceleration_limit: rad/s^2, scalar or (n,); None: no bound beyond the input's.
        samples: grid points per period for the objective (default ``max(60, 12 L)``).
            IPOPT's constraint grid has ``max(40, 10 L)`` points per period plus the ramp at
            the same spacing; the result is checked (and shrunk if need be) on a grid 4 times
            finer.
        starts: random starts (seeds ``seed, seed + 1, ...``); the best result is kept.
        ramp: s, fade-in of the trajectory (the arm starts at rest at ``q0``).
        max_iter: IPOPT iterations per start.
        scale_columns: divide each base column by its CAD size (``cond`` then measures relative
            errors); ``dopt`` does not depend on column scaling.
        row_weighting: ``"input"`` divides each joint's rows by its torque range ``D u_max``;
            ``"none"`` leaves them in N m.

    Returns:
        The trajectory and an :class:`ExcitationReport`.

    Raises:
        ConfigError: a bad request (criterion, harmonics, margins), a centre outside the
            limits, or a period so short that the limits leave no motion.
    """
    with _single_threaded_blas():
        return _design(robot, harmonics, period, criterion, q0, free_centre, position_margin, velocity_fraction,
                       input_fraction, acceleration_limit, samples, starts, seed, ramp, max_iter, scale_columns,
                       row_weighting)


def _design(robot: RobotModel, harmonics: int, period: float, criterion: str, q0: np.ndarray | None,
            free_centre: bool, position_margin: float, velocity_fraction: float, input_fraction: float,
            acceleration_limit: float | np.ndarray | None, samples: int | None, starts: int, seed: int, ramp: float,
            max_iter: int, scale_columns: bool, row_weighting: str) -> tuple[FourierTrajectory, ExcitationReport]:
    """:func:`design_excitation`'s work (same arguments)."""
    t_start = time.perf_counter()
    n = robot.n
    L = int(harmonics)
    q0 = np.array(robot.home if q0 is None else q0, float).ravel()
    acc = None if acceleration_limit is None else np.broadcast_to(np.asarray(acceleration_limit, float), (n,)).copy()
    N = int(samples or max(60, 12 * L))
    _check_request(robot, harmonics, period, criterion, q0, position_margin, velocity_fraction, input_fraction,
                   acc, N, starts, ramp)
    if row_weighting not in ("input", "none"):
        raise ConfigError(f"row_weighting {row_weighting!r}: choose 'input' or 'none'")
    act = robot.actuators
    torque_range = act.input_gain * act.input_limit                       # N m
    input_bound = input_fraction * torque_range - act.coulomb            # N m, for tau + K dq
    if np.any(input_bound <= 0):
        j = int(np.argmin(input_bound))
        raise ConfigError(f"{robot.joint_names[j]}: Coulomb friction {act.coulomb[j]:.4g} N m alone uses the input "
                          f"allowance {input_fraction * torque_range[j]:.4g} N m; raise input_fraction")
    g0 = np.abs(robot.gravity(q0))
    if np.any(g0 >= input_bound):
        j = int(np.argmax(g0 - input_bound))
        raise ConfigError(f"{robot.joint_names[j]}: holding the centre q0 against gravity takes {g0[j]:.4g} N m of the "
                          f"{input_bound[j]:.4g} N m the input allowance leaves; choose another centre")
    room = _motion_room(robot, q0, period, position_margin, velocity_fraction, input_bound, acc)
    if np.any(2 * room < MIN_MOTION):
        j = int(np.argmin(room))
        raise ConfigError(f"period {period:g} s is too short for the limits: {robot.joint_names[j]} could swing "
                          f"at most "
                          f"{2 * max(room[j], 0.0):.3g} rad peak to peak at its fundamental ({1 / period:.3g} Hz) "
                          f"within the input, velocity and position limits (need {MIN_MOTION} rad); choose a longer "
                          "period")

    wf = 2 * np.pi / period
    xl = _Layout(n, L, wf, ramp, q0, free_centre)
    obj_maps = xl.maps(np.arange(N) * (period / N), 0.0)
    lo = robot.lower_limits + position_margin
    hi = robot.upper_limits - position_margin
    vmax = velocity_fraction * robot.velocity_limits
    # IPOPT's grid: about 10 points per period of the top harmonic; the check grid, 4 times
    # finer, catches what slips between those points (the result is shrunk until it passes)
    n_con = max(40, 10 * L)
    con = _Constraints(robot, xl, _grid_maps(xl, period, n_con), lo, hi, vmax, acc, input_bound)
    check = _Constraints(robot, xl, _grid_maps(xl, period, 4 * n_con), lo, hi, vmax, acc, input_bound)

    layout = regressor_layout(robot, armature=True, friction=True)
    base = base_parameters(robot, layout)
    if N * n < 2 * base.r:
        raise ConfigError(f"samples = {N}: {N * n} equations are too few for {base.r} base parameters")
    beta_cad = base.of(parameter_vector(robot, layout))
    column_scale = _column_scale(robot, layout, base, beta_cad) if scale_columns else np.ones(base.r)
    row_scale = torque_range if row_weighting == "input" else np.ones(n)
    info = _Information(robot, layout, base, obj_maps, row_scale, column_scale, criterion)

    x_lo = np.full(xl.nx, -np.inf)
    x_hi = np.full(xl.nx, np.inf)
    if free_centre:
        x_lo[xl.nc:], x_hi[xl.nc:] = lo, hi
    f_cb = _Function("excitation_criterion", lambda x: info.value(x), lambda x: info.gradient(x)[None, :], xl.nx, 1)
    m_in = con.maps.N * n
    g_cb = _Function("excitation_input", con.input.value, con.input.jacobian, xl.nx, m_in)
    x = ca.MX.sym("x", xl.nx)
    g = ca.densify(ca.vertcat(ca.mtimes(ca.sparsify(ca.DM(con.A)), x), g_cb(x)))   # rows that are 0 at t = 0 too
    lbg = np.concatenate([con.lower, np.full(m_in, -1.0)])
    ubg = np.concatenate([con.upper, np.full(m_in, 1.0)])
    solver = ca.nlpsol("excitation", "ipopt", {"x": x, "f": f_cb(x), "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": max_iter,
                        "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 5,
                        "ipopt.mu_strategy": "adaptive"})

    results: list[tuple[float, np.ndarray, StartResult]] = []
    for s in range(starts):
        x0 = check.feasible_start(random_fourier_trajectory(q0, L, period, seed + s, ramp))
        W0 = info.matrix(x0)
        J0 = info.value(x0)
        sol = solver(x0=x0, lbx=x_lo, ubx=x_hi, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        xs = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(xs)):
            xs = x0
        if free_centre:   # IPOPT may relax a bound by its tolerance: the centre goes back inside
            xs[xl.nc:] = np.clip(xs[xl.nc:], lo, hi)
        xs = check.into_margins(xs)
        Js = info.value(xs)
        if not np.isfinite(Js) or Js > J0:      # IPOPT failed to improve: keep the start
            xs, Js = x0, J0
        Ws = info.matrix(xs)
        results.append((Js, xs, StartResult(seed + s, J0, _cond(W0), Js, _cond(Ws), str(stats.get("return_status")),
                                            int(stats.get("iter_count", 0)))))
    best_J, best_x, best_start = min(results, key=lambda r: r[0])
    traj = xl.unpack(best_x)
    report = _report(robot, traj, info, best_x, base, criterion, best_J, best_start, results,
                     time.perf_counter() - t_start,
                     {"period": period, "harmonics": L, "free_centre": free_centre, "position_margin": position_margin,
                      "velocity_fraction": velocity_fraction, "input_fraction": input_fraction,
                      "acceleration_limit": None if acc is None else acc.tolist(), "samples": N,
                      "constraint_samples": con.maps.N, "starts": starts, "seed": seed, "ramp": ramp,
                      "scale_columns": scale_columns, "row_weighting": row_weighting,
                      "robot": robot.name})
    return traj, report


def _column_scale(robot: RobotModel, layout: RegressorLayout, base: BaseParameters, beta_cad: np.ndarray) -> np.ndarray:
    """(r,) typical size of each base parameter: its CAD value, floored per kind of parameter.

    The floor keeps parameters that are zero in CAD (a product of inertia, an absent
    friction) from getting an infinite weight: it is a small fraction of the largest
    value of the same physical kind (mass, first moment, inertia, friction).
    """
    kinds = []
    for i in base.independent:
        name = layout.names[i].split(".")[-1]
        kinds.append("m" if name == "m" else "moment" if name in ("mx", "my", "mz") else
                     "inertia" if name.startswith("I") or name == "armature" else name)
    kinds_arr = np.array(kinds)
    scale = np.abs(beta_cad).copy()
    for kind in set(kinds):
        sel = kinds_arr == kind
        top = np.max(np.abs(beta_cad[sel]))
        floor = 0.05 * top if top > 0 else 1.0
        scale[sel] = np.maximum(scale[sel], floor)
    return scale


def _grid_maps(xl: _Layout, period: float, per_period: int) -> tuple[_Maps, list[tuple[int, int, bool]]]:
    """Linear maps on ``per_period`` points of one steady period, then the ramp ``[0, ramp]``
    at no coarser a spacing; and the two segments ``(start, stop, periodic)``."""
    dt = period / per_period
    steady = xl.maps(np.arange(per_period) * dt, 0.0)
    # t = 0 included: the arm is at rest at q0 there, holding only gravity
    n_ramp = int(np.ceil(xl.ramp / dt))
    ramp = xl.maps(np.linspace(0.0, xl.ramp, n_ramp + 1), xl.ramp)
    maps = _Maps(np.concatenate([steady.t, ramp.t]), np.vstack([steady.Aq, ramp.Aq]),
                 np.concatenate([steady.cq, ramp.cq]), np.vstack([steady.Av, ramp.Av]),
                 np.vstack([steady.Aa, ramp.Aa]))
    return maps, [(0, per_period, True), (per_period, per_period + n_ramp + 1, False)]


class _Constraints:
    """Every limit on one grid: ``lower <= A x <= upper`` (positions, velocities,
    accelerations) and ``|input(x)| <= 1``.

    :meth:`violation` can also bound what happens *between* the grid points: a smooth
    ``y(t)`` sampled every ``dt`` overshoots its largest sample by at most
    ``dt^2 max|y''| / 8``, and ``dt^2 y''`` is the second difference of the samples; so each
    quantity is padded by an eighth of its largest second difference.
    """

    def __init__(self, robot: RobotModel, xl: _Layout, grid: tuple[_Maps, list[tuple[int, int, bool]]],
                 lo: np.ndarray, hi: np.ndarray, vmax: np.ndarray, acc: np.ndarray | None,
                 input_bound: np.ndarray):
        maps, self.segments = grid
        self.xl, self.maps, self.n = xl, maps, robot.n
        reps = maps.N
        self.blocks = [(maps.Aq, maps.cq, lo, hi), (maps.Av, 0.0, -vmax, vmax)]
        if acc is not None:
            self.blocks.append((maps.Aa, 0.0, -acc, acc))
        self.A = np.vstack([b[0] for b in self.blocks])
        self.lower = np.concatenate([np.tile(b[2], reps) - b[1] for b in self.blocks])
        self.upper = np.concatenate([np.tile(b[3], reps) - b[1] for b in self.blocks])
        self.input = _Input(robot, maps, input_bound)

    def _pad(self, y: np.ndarray) -> np.ndarray:
        """(N, n) an eighth of the largest second difference of ``y`` (N, n), per segment and joint."""
        pad = np.zeros_like(y)
        for start, stop, periodic in self.segments:
            seg = y[start:stop]
            if seg.shape[0] < 3:
                continue
            if periodic:
                d2 = np.roll(seg, -1, 0) - 2 * seg + np.roll(seg, 1, 0)
            else:
                d2 = seg[2:] - 2 * seg[1:-1] + seg[:-2]
            pad[start:stop] = np.abs(d2).max(axis=0) / 8.0
        return pad

    def violation(self, x: np.ndarray, between: bool = False) -> float:
        """Largest violation (0 when feasible) in rad, rad/s, rad/s^2 or input over its bound;
        ``between``: of the padded samples (see the class docstring)."""
        N, n = self.maps.N, self.n
        worst = 0.0
        values = [((A @ x + c).reshape(N, n), lo, hi) for A, c, lo, hi in self.blocks]
        values.append((self.input.value(x).reshape(N, n), -1.0, 1.0))
        for y, lo, hi in values:
            p = self._pad(y) if between else 0.0
            worst = max(worst, float(np.max(lo - (y - p))), float(np.max(y + p - hi)))
        return worst

    def _shrunk(self, x: np.ndarray, c: float) -> np.ndarray:
        """Coefficients times ``c``, centre kept."""
        out = x.copy()
        out[:self.xl.nc] *= c
        return out

    def feasible_start(self, traj: FourierTrajectory) -> np.ndarray:
        """A random start scaled into every limit (linear ones exactly, the input by bisection)."""
        xl = self.xl
        x = xl.pack(traj)
        # the amplitude part scales, the centre (inside the bounds) does not
        fixed = self.A[:, xl.nc:] @ x[xl.nc:] if xl.free_centre else np.zeros(self.A.shape[0])
        dev = self.A[:, :xl.nc] @ x[:xl.nc]
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(dev > 0, (self.upper - fixed) / dev, np.where(dev < 0, (self.lower - fixed) / dev, np.inf))
        return self.into_margins(self._shrunk(x, 0.98 * float(min(np.min(room), 1e3))))

    def into_margins(self, x: np.ndarray, tol: float = 1e-12) -> np.ndarray:
        """``x`` if it keeps every limit between the grid points too, else its amplitudes
        shrunk by bisection until it does."""
        if self.violation(x, between=True) <= tol:
            return x
        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.violation(self._shrunk(x, mid), between=True) <= tol else (lo, mid)
        if lo == 0.0:
            raise ConfigError("no exciting motion fits the limits from this centre: gravity alone exceeds the input "
                              "allowance there; move the centre or raise input_fraction")
        return self._shrunk(x, lo)


def _cond(W: np.ndarray) -> float:
    s = np.linalg.svd(W, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def _report(robot: RobotModel, traj: FourierTrajectory, info: _Information, x: np.ndarray, base: BaseParameters,
            criterion: str, value: float, start: StartResult, results, seconds: float,
            settings: dict[str, Any]) -> ExcitationReport:
    """Usage of every limit checked on a fine grid with the plant's full feedforward input."""
    from sim.excitation import feedforward_input
    from sim.plant import RigidBodyPlant

    period = 2 * np.pi / traj.base_frequency
    t = np.linspace(0.0, traj.ramp + period, int(400 * (traj.ramp + period) / period) + 1)
    q, dq, ddq = traj.sample(t)
    u = feedforward_input(RigidBodyPlant(robot), q, dq, ddq)
    raw = info.matrix(x) / info.column_scale * info.row_scale[np.tile(np.arange(robot.n), info.maps.N)][:, None]
    return ExcitationReport(
        criterion=criterion, value=float(value), condition=_cond(info.matrix(x)), raw_condition=_cond(raw),
        start_condition=start.start_condition, starts=tuple(r[2] for r in results),
        position_range=np.stack([q.min(axis=0), q.max(axis=0)], axis=1), lower=robot.lower_limits,
        upper=robot.upper_limits, velocity_usage=np.abs(dq).max(axis=0) / robot.velocity_limits,
        input_usage=np.abs(u).max(axis=0) / robot.actuators.input_limit, acceleration_peak=np.abs(ddq).max(axis=0),
        seconds=seconds, base_names=base.names, settings=settings)
