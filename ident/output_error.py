"""Output-error identification: simulate the model under the logged, held inputs and match
the measured angles (issue 7).

The least-squares fit of :mod:`ident.rigid_fit` / :mod:`ident.compact_fit` writes the
dynamics on angles differentiated twice; at 16 ms with potentiometer noise that is where it
loses its accuracy. Here nothing is differentiated: the parameters are those for which the
model, driven by the logged input held over each sample (zero-order hold), reproduces the
measured angles::

    min_{p, x}  sum_k || q_k(x) - y_k ||^2
    s.t.        x_{k+1} = Phi(x_k, u_k, p)      (every sample of every window)

with ``x = (q, dq)`` and ``Phi`` a fixed-step exponential RK4 over one sample period
(``substeps`` steps inside it; :func:`_step_function`: the mean velocity feedback, viscous
damping through the inverse inertia, is integrated exactly, so a heavily damped joint costs
no extra steps) of (``sgn`` the Coulomb direction, below)

* ``form="rigid"``: eq. 15, ``(Jo + M(q)) ddq + h + g + K dq + F sgn = D u`` with
  the rigid-body base parameters ``beta`` (:mod:`ident.base_parameters`) as unknowns, the
  dynamics written symbolically by :mod:`ident.casadi_dynamics` (the same model as
  Pinocchio's ``aba``, tested);
* ``form="compact"``: eq. 19, ``A ddq + B dq + c(q) + C sgn = u``.

This is *full multiple shooting*: every sample is a shooting node, so the problem stays well
conditioned however long the windows are (an unstable or stiff model never has to be
integrated over more than one sample), IPOPT sees exact sparse derivatives from CasADi, and
the logs are cut into windows (each with its own free initial state) so a gap, a log
boundary or a long recording costs nothing special. The warm start is the least-squares
estimate (parameters) and the smoothed measured angles (states).

Closed loop: the model is driven by the *applied* input, which the feedback computed from
past measurements only; the residual at sample ``k`` is the sensor noise at ``k``, which no
earlier input has seen, so feedback does not bias the estimate (a test shows it on the
simulator's closed-loop logs).

Long logs: the windows are grouped into batches (``batch`` s of log per NLP); each batch's
NLP carries the earlier ones as the Gaussian prior ``0.5 (delta - d)' I (delta - d)`` (their
estimate and Gauss-Newton information), the exact recursive form of one big fit for a
locally linear problem, so memory is that of one batch whatever the log's length (a test
compares the two). The rigid form's estimate and covariance then go through the same
physically consistent stage as least squares (:func:`ident.rigid_fit.refit_from_estimate`).

Coulomb friction enters in one of two ways (:func:`choose_friction`):

* ``friction="smooth"``: ``F tanh(dq / eps)`` (``friction_smoothing = eps``, rad/s), smooth
  for IPOPT, steep enough that its effect on the estimates is small (tested by changing
  ``eps``); it follows the friction through reversals and stops, where on the paper's arm
  most of the Coulomb information is. Near rest it acts with the time constant
  ``eps inertia / F``, which the explicit stages must stay stable on.
* ``friction="scheduled"``: ``F s`` with ``s = +-1`` the sign of the warm-start velocity,
  constant over a sample where the speed is beyond ``sign_margin`` at both ends; the
  intervals where it is not sure (reversals, stops) are cut out of the shooting chain (the
  window restarts with a free state). Inside the kept intervals the model is the plant's
  own, with no smoothing and no stiffness, so a light link with large friction (the UR5's
  wrist, 0.1 ms near rest) costs nothing special; the cut intervals' information is lost
  (on the paper's arm, where reversals carry the Coulomb terms, their std grows 5x).

``"auto"`` (the default) takes the smooth model wherever the step can integrate it within
:func:`auto_substeps`' limit and no joint dwells near rest, else the scheduled one.

Standard deviations come from the constrained Gauss-Newton covariance at the optimum: the
parameter block of the inverse KKT matrix ``[[C'C, G'], [G, 0]]`` (``G`` the Jacobian of the
shooting constraints), times the residual variance.
"""

from __future__ import annotations

import itertools
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

from errors import ConfigError
from ident.casadi_dynamics import SymbolicArm, compact_config_torque
from ident.conditioning import _lowpass, auto_cutoff, sample_period
from ident.log import JointLog
from robot.compact import CompactModel, ConfigTerm
from robot.model import RobotModel

#: rad; the objective is ``sum (residual / ANGLE_SCALE)^2`` (a potentiometer count's order).
ANGLE_SCALE = 1e-3


class ExcitationWarning(UserWarning):
    """The log determines some parameters poorly (relative standard deviation > 0.5)."""


@dataclass(frozen=True)
class OutputErrorResult:
    """What :func:`identify_output_error` found.

    Attributes:
        form: ``"rigid"`` or ``"compact"``.
        names: (np,) parameter names (base-parameter names, or ``joint1.inertia``...).
        values: (np,) the estimate.
        std: (np,) 1-sigma standard deviations (Gauss-Newton covariance at the optimum).
        start: (np,) the warm start (least-squares estimate).
        cov: (np, np) covariance of ``values``.
        theta: (p,) rigid form: full parameter set (layout order), the start's set moved
            along the base map onto ``values``; None for the compact form.
        compact: compact form: the fitted :class:`CompactModel` (``std`` filled); else None.
        rms: (n,) rad, angle residual per joint at the optimum.
        rms_start: (n,) rad, the same for the warm start (one-sample-ahead, same NLP).
        ipopt: IPOPT status, iterations, success.
        windows: (log index, first sample, sample count) per window.
        friction_smoothing: the ``eps`` (rad/s) of ``tanh(dq / eps)``.
        substeps: exponential RK4 steps per sample period.
        seconds: wall time of the fit.
        weak: parameters the data determine poorly (relative std > 0.5).
        measurements: angle samples fitted (samples times joints).
        information: (np, np) the Gauss-Newton information, ``cov``'s inverse (as computed,
            not by inverting ``cov``).
        friction: ``"smooth"`` or ``"scheduled"`` (:func:`choose_friction`).
        cut_fraction: the share of sample intervals left out of the shooting chain
            (scheduled friction: the Coulomb direction not sure there).
        sign_violations: scheduled friction: intervals whose fitted velocity ended up
            against their scheduled sign (0 when the schedule held).
    """

    form: str
    names: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    start: np.ndarray
    cov: np.ndarray
    theta: np.ndarray | None
    compact: CompactModel | None
    rms: np.ndarray
    rms_start: np.ndarray
    ipopt: dict[str, Any]
    windows: list[tuple[int, int, int]]
    friction_smoothing: float
    substeps: int
    seconds: float
    weak: tuple[str, ...] = field(default_factory=tuple)
    measurements: int = 0
    information: np.ndarray | None = None
    friction: str = "smooth"
    cut_fraction: float = 0.0
    sign_violations: int = 0

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (for ``model.json``'s ``source`` / ``output_error`` section)."""
        return {"form": self.form, "names": list(self.names), "values": self.values.tolist(),
                "std": self.std.tolist(), "start": self.start.tolist(), "rms_rad": self.rms.tolist(),
                "ipopt": self.ipopt, "windows": [list(w) for w in self.windows],
                "friction_smoothing": self.friction_smoothing, "substeps": self.substeps,
                "friction": self.friction, "cut_fraction": self.cut_fraction,
                "sign_violations": self.sign_violations,
                "seconds": self.seconds, "weak": list(self.weak),
                "measurements": self.measurements}


# ----------------------------------------------------------------------------- models
@dataclass
class _Model:
    """A parametrised ``ddq = accel(q, dq, u, sgn, p)`` and how its parameters are reported
    (``sgn``: (n,) the Coulomb friction's direction, ``tanh(dq / eps)`` or a scheduled sign)."""

    names: tuple[str, ...]
    start: np.ndarray
    scale: np.ndarray
    lower: np.ndarray
    accel: Callable[[Any, Any, Any, Any, Any], Any]
    #: the parameters ``accel`` takes, from the fitted ones (once per step: in the stages
    #: it would be repeated, derivatives included, 4 times per step and substep)
    expand: Callable[[Any], Any] = lambda p: p
    #: s, how fast the velocity settles beyond the linear part the integrator takes exactly
    #: (:func:`velocity_feedback`; inf: nothing left, or not yet measured on the warm start)
    time_constants: np.ndarray = field(default_factory=lambda: np.array([np.inf]))
    #: (n,) s, ``eps inertia / coulomb``: how fast ``tanh(dq / eps)`` acts near rest
    friction_time_constants: np.ndarray = field(default_factory=lambda: np.array([np.inf]))


def _rigid_model(robot: RobotModel, start: Any, input_gain: np.ndarray, eps: float) -> _Model:
    """Eq. 15 in the base parameters ``beta`` of the least-squares fit ``start`` (a RigidFit)."""
    layout, base = start.layout, start.base
    arm = SymbolicArm(robot.model)
    n = robot.n
    K = np.asarray(base.K, float)
    theta0 = np.asarray(start.theta, float)
    beta_theta0 = K @ theta0
    independent = np.asarray(base.independent, int)
    beta0 = np.asarray(start.beta, float).copy()
    names = tuple(base.names)
    # no bounds: like least squares, output error gives the unconstrained estimate and its
    # covariance, and the physically consistent stage after it keeps friction and armature
    # >= 0 (refit_from_estimate). A bound where the truth is 0 (the stock UR5's friction)
    # held IPOPT's barrier at a degenerate point: 12 iterations instead of 5, and a worse fit
    # (median base 0.007 against 0.002 %). Where it helped (the UR5's zero armature, 30 s
    # with friction: 0.16 against 0.20 %), the consistent stage gives 0.16 % either way
    lower = np.full(beta0.size, -np.inf)
    std = np.asarray(getattr(start.ls, "std", np.zeros_like(beta0)), float)
    scale = np.maximum(np.maximum(np.abs(beta0), 3 * std), 1e-3 * max(np.abs(beta0).max(), 1e-9))
    inertial, arma = layout.blocks["inertial"], layout.blocks["armature"]
    visc, coul = layout.blocks["viscous"], layout.blocks["coulomb"]
    off = layout.blocks.get("offset")
    D = ca.DM(np.asarray(input_gain, float))

    def expand(beta):
        # the dynamics depend on theta through K theta = beta alone, so any right inverse of
        # K serves; moving only the independent columns (K = [I | B], permuted) is a sparse
        # one, where the least-norm pinv(K) would cost a dense (p x r) product per step
        # and per adjoint sweep of its Jacobian (a third of the UR5's instructions)
        theta = ca.SX(ca.DM(theta0))
        theta[independent.tolist()] = ca.DM(theta0[independent]) + beta - ca.DM(beta_theta0)
        return theta

    def accel(q, dq, u, sgn, theta):
        tau = D * u - theta[visc] * dq - theta[coul] * sgn
        if off is not None:
            tau = tau - theta[off]
        return arm.forward_dynamics(q, dq, tau, theta[inertial], theta[arma])

    from ident.rigid_fit import robot_with

    q_mid = np.zeros(n) if not np.all(np.isfinite(robot.lower_limits)) else 0.5 * (robot.lower_limits + robot.upper_limits)
    inertia = np.diag(robot_with(robot, layout, theta0).mass_matrix(q_mid))
    return _Model(names, beta0, scale, lower, accel, expand,
                  friction_time_constants=_time_constants(eps * inertia, theta0[coul]))


def _compact_model(model: CompactModel, eps: float) -> _Model:
    """Eq. 19 in ``[A_i, B_i, C_i for each joint] + [term weights]`` (input units)."""
    n = model.n
    names = [f"{j}.{k}" for j in model.joint_names for k in ("inertia", "viscous", "coulomb")]
    names += [f"{model.joint_names[t.joint]}.w[{t.expr}]" for t in model.terms]
    start = np.concatenate([np.column_stack([model.inertia, model.viscous, model.coulomb]).ravel(),
                            [t.weight for t in model.terms]])
    lower = np.concatenate([np.tile([1e-6, 0.0, 0.0], n), np.full(len(model.terms), -np.inf)])
    start = np.maximum(start, np.where(np.isfinite(lower), lower, -np.inf))
    start[0:3 * n:3] = np.maximum(start[0:3 * n:3], 1e-3)  # a positive inertia to integrate
    big = max(np.abs(start).max(), 1e-9)
    scale = np.maximum(np.abs(start), 1e-2 * big)
    terms = model.terms

    def accel(q, dq, u, sgn, p):
        A, B, C = p[0:3 * n:3], p[1:3 * n:3], p[2:3 * n:3]
        c = compact_config_torque([(t.joint, t.expr, p[3 * n + k]) for k, t in enumerate(terms)], n, q) \
            if terms else ca.DM.zeros(n)
        return (u - B * dq - C * sgn - c) / A

    return _Model(tuple(names), start, scale, lower, accel,
                  friction_time_constants=_time_constants(eps * start[0:3 * n:3], start[2:3 * n:3]))


def _time_constants(inertia: np.ndarray, viscous: np.ndarray) -> np.ndarray:
    viscous = np.asarray(viscous, float)
    return np.where(viscous > 0, np.asarray(inertia, float) / np.where(viscous > 0, viscous, 1.0), np.inf)


class StiffModelError(ConfigError):
    """The model is too stiff for the fixed-step integrator at this sample rate (output error)."""


def auto_substeps(time_constants: np.ndarray, Ts: float, max_substeps: int = 8,
                  friction_time_constants: np.ndarray | None = None) -> int:
    """Integrator steps per sample, from the model's fastest time constants.

    * ``time_constants``: how fast the velocity settles beyond the linear part the
      exponential step takes exactly (:func:`velocity_feedback`); the explicit stages follow
      such a decay to 1e-4 per step at ``h = 0.4 tau``. Plain RK4 would take the whole
      ``inertia / viscous`` here (the paper's joint 3: 10 ms, 4 steps per 16 ms sample);
      what the mean feedback leaves of it is 1.8 s (1 step). An undamped arm needs only the
      motion's own time scale (1 step).
    * ``eps inertia / coulomb`` is the time constant of the smooth friction near rest; it
      acts only within ``|dq| < eps``, so it needs stability there, not accuracy:
      ``h <= 1.5 tau`` (RK4 is stable to 2.8).

    Raises:
        StiffModelError: more than ``max_substeps`` would be needed (a joint with large
            Coulomb friction on a light link: the UR5's wrist at 16 ms needs ~100).
    """
    def need(tau: np.ndarray | None, fraction: float) -> int:
        t = float(np.min(tau)) if tau is not None and len(tau) else np.inf
        return 1 if not np.isfinite(t) or t <= 0 else int(np.ceil(Ts / (fraction * t) - 1e-9))

    viscous = need(time_constants, 0.4)
    friction = need(friction_time_constants, 1.5)
    n = max(viscous, friction, 1)
    if n > max_substeps:
        which = ("the smooth Coulomb friction near rest" if friction >= viscous
                 else "the viscous damping (what the mean velocity feedback leaves of it)")
        tau = np.min(friction_time_constants if friction >= viscous else time_constants)
        raise StiffModelError(f"output error would need {n} integrator steps per {1e3 * Ts:g} ms sample (at most "
                              f"{max_substeps}): {which} has a {1e3 * tau:.3g} ms time constant; use least squares"
                              + (", friction='scheduled', a larger friction_smoothing" if friction >= viscous else "")
                              + " or a faster log")
    return n


#: how Coulomb friction enters the output-error model (:func:`choose_friction`)
FRICTION_MODELS = ("smooth", "scheduled")
#: rad/s: a scheduled Coulomb sign needs the warm-start speed beyond this at both ends of
#: its interval (the smoothed 16 ms potentiometer velocity is off by 0.002-0.03 rad/s rms)
SIGN_MARGIN = 0.05
#: the largest share of a log a joint may spend below :data:`SIGN_MARGIN` for ``auto`` to
#: pick the smooth friction (:func:`choose_friction`)
SLOW_FRACTION_LIMIT = 0.15


def choose_friction(model: _Model, Ts: float, friction: str = "auto", substeps: int | None = None,
                    slow_fraction: float = 0.0) -> tuple[str, int]:
    """The friction model and integrator steps per sample.

    ``"smooth"`` (``tanh(dq / eps)``) follows the friction through reversals and stops, but
    near rest it is as fast as ``eps inertia / coulomb``, which the step must stay stable on: a
    light link with large Coulomb friction (the UR5's wrist: 0.1 ms) would need a hundred
    steps per 16 ms sample. ``"scheduled"`` takes the Coulomb direction from the measured
    velocity where it is sure, constant over the sample, and cuts the uncertain intervals
    (reversals, stops) out of the shooting chain: exact sticking-free dynamics, no
    smoothing, only the viscous decay sets the steps; it loses those intervals' information.
    ``"auto"``: smooth where the step can integrate it within :func:`auto_substeps`' limit and no
    joint spends more than :data:`SLOW_FRACTION_LIMIT` of the log below ``sign_margin``
    (``slow_fraction``: the largest such share over the joints), else scheduled. Near rest
    ``tanh`` makes a stuck joint creep and a slow one feel less than its friction: on
    ``simulate``'s random trajectory (joint 3 under 0.05 rad/s 83 % of the time, stuck 9 %)
    the smooth fit of a noise-free log is 9.8 % off (median base), least squares 0.12 %,
    the scheduled one exact; on the designed excitation (at most 9 % slow) the smooth fit
    is unbiased.

    Raises:
        ConfigError: an unknown ``friction``.
        StiffModelError: ``"smooth"`` without ``substeps`` and too stiff; or the viscous decay
            alone too fast.
    """
    if friction not in ("auto",) + FRICTION_MODELS:
        raise ConfigError(f"unknown friction model {friction!r}; choose auto, {', '.join(FRICTION_MODELS)}")

    def smooth_steps() -> int:
        return auto_substeps(model.time_constants, Ts, friction_time_constants=model.friction_time_constants)

    if friction == "smooth":
        return "smooth", int(substeps) if substeps is not None else smooth_steps()
    if friction == "auto" and slow_fraction <= SLOW_FRACTION_LIMIT:
        try:
            n = smooth_steps()
            return "smooth", int(substeps) if substeps is not None else n
        except StiffModelError:
            pass
    return "scheduled", int(substeps) if substeps is not None else auto_substeps(model.time_constants, Ts)


def _sign_violations(windows, signs, X, n) -> int:
    """Intervals whose fitted end velocities oppose their scheduled Coulomb sign."""
    count, col = 0, 0
    for a, s, L in windows:
        v = X[n:, col:col + L]
        sg = signs[a][s:s + L - 1].T
        bad = (sg != 0) & ((np.sign(v[:, :-1]) != sg) | (np.sign(v[:, 1:]) != sg))
        count += int(np.any(bad, axis=0).sum())
        col += L
    return count


# ------------------------------------------------------------------------------- NLP
def velocity_feedback(model: _Model, states: np.ndarray) -> tuple[np.ndarray, float]:
    """The linear part the integrator takes exactly, and how far the model strays from it.

    Args:
        model: the parametrised dynamics, at its start.
        states: (K, 2n) warm-start states ``(q, dq)``, rad and rad/s.

    Returns:
        ``(A, tau)``: ``A`` (n, n) 1/s, the mean over ``states`` of ``d ddq / d dq`` with the
        Coulomb direction held (the viscous damping through the inverse inertia, and the
        Coriolis terms); ``tau`` s, ``1 / max_k ||d ddq / d dq (x_k) - A||_2``: the time
        constant of what is left to the explicit stages (inf if nothing).
    """
    n = states.shape[1] // 2
    q, dq, u, sgn = (ca.SX.sym(nm, n) for nm in ("q", "dq", "u", "s"))
    p = model.expand(ca.DM(model.start))
    jac = ca.Function("dacc_ddq", [q, dq], [ca.jacobian(model.accel(q, dq, u, sgn, p), dq)])
    K = states.shape[0]
    A = np.asarray(jac.map(K)(states[:, :n].T, states[:, n:].T)).reshape(n, K, n).transpose(1, 0, 2)
    mean = A.mean(axis=0)
    spread = float(np.max(np.linalg.norm(A - mean, ord=2, axis=(1, 2)))) if K else 0.0
    return mean, (1.0 / spread if spread > 0 else np.inf)


def _phi_functions(Z: np.ndarray) -> list[np.ndarray]:
    """``[phi_0(Z) .. phi_3(Z)]``, ``phi_0 = exp``, ``phi_{k+1}(Z) = Z^-1 (phi_k(Z) - I / k!)``,
    from one exponential of the augmented matrix (no inverse of ``Z``: it is singular here)."""
    from scipy.linalg import expm

    m = Z.shape[0]
    big = np.zeros((4 * m, 4 * m))
    big[:m, :m] = Z
    for j in range(3):
        big[j * m:(j + 1) * m, (j + 1) * m:(j + 2) * m] = np.eye(m)
    E = expm(big)
    return [E[:m, j * m:(j + 1) * m] for j in range(4)]


def _step_function(m: _Model, n: int, Ts: float, substeps: int, friction: str = "smooth",
                   eps: float = 0.01, feedback: np.ndarray | None = None) -> ca.Function:
    """``Phi(x, w, delta)``: one sample period under a held input; ``p = p0 + s delta``.

    ``w = (u, s)``, (2n,): the input and the scheduled Coulomb direction ``s`` (``friction=
    "scheduled"``: ``+-1``, constant over the sample); ``friction="smooth"`` ignores ``s`` and
    uses ``tanh(dq / eps)`` at every stage.

    The integrator is ``substeps`` steps of exponential RK4 (ETDRK4, Cox & Matthews 2002)
    with the linear part ``L = [[0, I], [0, feedback]]`` (:func:`velocity_feedback`) taken
    exactly through the ``phi`` functions and the rest, ``ddq - feedback dq``, by the RK
    stages: the viscous decay, which would hold explicit RK4 to a step of ``0.4 inertia /
    viscous`` (the paper's joint 3: 4 steps per 16 ms sample), costs nothing, and a single
    step is seven times more accurate than those four (tested). It is of fourth order like
    RK4, and with ``feedback = None`` differs from it only in taking ``q' = dq`` exactly."""
    if friction not in FRICTION_MODELS:
        raise ConfigError(f"unknown friction model {friction!r}; choose one of {', '.join(FRICTION_MODELS)}")
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("w", 2 * n)
    delta = ca.SX.sym("delta", m.start.size)
    p = m.expand(ca.DM(m.start) + ca.DM(m.scale) * delta)
    p_sym = ca.SX.sym("p", p.shape[0])
    q_sym, dq_sym = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    sgn = ca.tanh(dq_sym / eps) if friction == "smooth" else u[n:]
    acc = ca.Function("acc", [q_sym, dq_sym, u, p_sym], [m.accel(q_sym, dq_sym, u[:n], sgn, p_sym)])
    h = Ts / substeps
    A = np.zeros((n, n)) if feedback is None else np.asarray(feedback, float)
    L = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), A]])
    half0, half1 = _phi_functions(0.5 * h * L)[:2]
    P0, P1, P2, P3 = _phi_functions(h * L)
    # the nonlinear part has no angle rows (q' = dq is in L): only the phi's velocity columns act
    half1, W1, W2, W3 = (ca.DM(M[:, n:]) for M in (half1, P1 - 3 * P2 + 4 * P3, 2 * P2 - 4 * P3, 4 * P3 - P2))
    half0, P0, A = ca.DM(half0), ca.DM(P0), ca.DM(A)

    def nonlinear(z):
        return acc(z[:n], z[n:], u, p) - ca.mtimes(A, z[n:])

    z = x
    for _ in range(substeps):
        Nz = nonlinear(z)
        a = ca.mtimes(half0, z) + 0.5 * h * ca.mtimes(half1, Nz)
        Na = nonlinear(a)
        b = ca.mtimes(half0, z) + 0.5 * h * ca.mtimes(half1, Na)
        Nb = nonlinear(b)
        c = ca.mtimes(half0, a) + 0.5 * h * ca.mtimes(half1, 2 * Nb - Nz)
        Nc = nonlinear(c)
        z = ca.mtimes(P0, z) + h * (ca.mtimes(W1, Nz) + ca.mtimes(W2, Na + Nb) + ca.mtimes(W3, Nc))
    # common subexpressions merged before the Jacobian is taken of it: 8 % fewer instructions there
    return ca.Function("Phi", [x, u, delta], [z], {"cse": True})


def _step_jacobian(step: ca.Function, n: int, npar: int) -> ca.Function:
    """``(x, w, delta) -> (Phi, dPhi/dx, dPhi/ddelta)``, symbolic (SX) once per problem.

    One Jacobian in ``(x, delta)`` together: CasADi then takes the ``2n`` reverse sweeps
    once for both blocks (a third fewer instructions than two Jacobians, each with its own)."""
    x, u, d = ca.SX.sym("x", 2 * n), ca.SX.sym("w", 2 * n), ca.SX.sym("d", npar)
    z = step(x, u, d)
    J = ca.densify(ca.jacobian(z, ca.vertcat(x, d)))
    return ca.Function("Phi_jac", [x, u, d], [z, J[:, :2 * n], J[:, 2 * n:]])


#: samples a window needs to say anything (2: its free initial state fits any two angles)
MIN_WINDOW_SAMPLES = 3


def _windows(logs: Sequence[JointLog], window: float | None, min_samples: int,
             cuts: dict[int, np.ndarray] | None = None) -> list[tuple[int, int, int]]:
    """(log, first sample, count) per window: each log cut at the intervals ``cuts[a]``
    marks (N - 1,) bool, then into ``window`` s pieces; pieces too short to inform are dropped."""
    out = []
    for a, log in enumerate(logs):
        N = log.n_samples
        Ts = float(np.median(np.diff(log.t)))
        L = N if not window else max(int(round(window / Ts)), min_samples)
        cut = np.flatnonzero(cuts[a]) if cuts is not None and a in cuts else np.zeros(0, int)
        bounds = np.concatenate([[0], cut + 1, [N]])
        for first, end in itertools.pairwise(bounds.tolist()):
            M = end - first
            if M < MIN_WINDOW_SAMPLES:
                continue
            starts = list(range(0, M, L))
            if len(starts) > 1 and M - starts[-1] < max(min_samples, L // 2):
                starts.pop()  # a short tail joins the window before it
            for k, s in enumerate(starts):
                stop = starts[k + 1] if k + 1 < len(starts) else M
                out.append((a, first + s, stop - s))
    return out


def coulomb_schedule(state: np.ndarray, margin: float) -> np.ndarray:
    """(N - 1, n) the Coulomb direction over each sample interval, from the warm-start
    states ``(N, 2n)``: ``+-1`` where the velocity is beyond ``margin`` rad/s with one sign at
    both ends, 0 where it is not sure (a reversal, a stop, a slow crawl)."""
    n = state.shape[1] // 2
    v = state[:, n:]
    sure = (np.abs(v[:-1]) > margin) & (np.abs(v[1:]) > margin) & (np.sign(v[:-1]) == np.sign(v[1:]))
    return np.where(sure, np.sign(v[:-1]), 0.0)


def _interval_inputs(log: JointLog, signs: np.ndarray, s: int, L: int) -> np.ndarray:
    """(2n, L - 1) the step functions' ``w = (u, s)`` over samples ``s .. s + L - 2``."""
    return np.vstack([np.asarray(log.input[s:s + L - 1], float).T, signs[s:s + L - 1].T])


def _initial_states(log: JointLog, Ts: float) -> np.ndarray:
    """(N, 2n) smoothed measured angles and their derivative: the states' warm start."""
    from scipy.interpolate import make_interp_spline

    fs = 1.0 / Ts
    q = _lowpass(log.q, fs, auto_cutoff(log.q, fs)) if log.n_samples > 64 else log.q.copy()
    dq = make_interp_spline(log.t - log.t[0], q, k=3).derivative(1)(log.t - log.t[0])
    if log.dq is not None:
        dq = _lowpass(log.dq, fs, auto_cutoff(log.q, fs)) if log.n_samples > 64 else log.dq
    return np.hstack([q, dq])


def _check_logs(logs: Sequence[JointLog], n: int, n_params: int) -> list[float]:
    if not logs:
        raise ConfigError("output-error identification needs at least one log")
    periods = []
    for a, log in enumerate(logs):
        src = log.metadata.get("path", f"log {a + 1}")
        if log.input is None:
            raise ConfigError(f"{src}: the log has no input column (tau1.. or v1..)")
        if log.n_joints != n:
            raise ConfigError(f"{src}: {log.n_joints} joints, the model has {n}")
        hold = log.metadata.get("input_hold", "zoh")
        if hold != "zoh":
            raise ConfigError(f"{src}: input_hold is {hold!r}; output error assumes a zero-order hold")
        periods.append(sample_period(log, src))
    samples = sum(log.n_samples for log in logs)
    need = max(10 * n_params, int(np.ceil(2.0 / min(periods))))
    if samples < need:
        raise ConfigError(f"the logs hold {samples} samples; output-error identification of {n_params} "
                          f"parameters needs at least {need} (and 2 s of motion): record a longer log")
    ptp = np.max([np.ptp(log.q, axis=0) for log in logs], axis=0)
    still = [i + 1 for i in range(n) if ptp[i] < 0.02]
    if still:
        raise ConfigError(f"joints {still} move less than 0.02 rad in every log: the log does not excite them; "
                          f"record a richer motion (pipeline.py excite)")
    return periods


def identify_output_error(robot: RobotModel, logs: Sequence[JointLog], start: Any, *, form: str = "rigid",
                          input_gain: np.ndarray | None = None, window: float | None = 10.0,
                          batch: float | None = 120.0, substeps: int | None = None,
                          friction: str = "auto", friction_smoothing: float = 0.01,
                          sign_margin: float = SIGN_MARGIN,
                          max_iter: int = 100, tol: float = 1e-8, threads: int = 2, jit: bool = False,
                          progress: Callable[[str, int, int], None] | None = None) -> OutputErrorResult:
    """Fit by output error (see the module docstring).

    Args:
        robot: the arm (its Pinocchio model gives the kinematics of the rigid form).
        logs: joint logs with angles and the applied input (rows held over ``[t_k, t_{k+1})``);
            a velocity column, if present, only warms the start.
        start: the least-squares estimate: a :class:`ident.rigid_fit.RigidFit` for
            ``form="rigid"``; a :class:`ident.compact_fit.CompactFit` or
            :class:`robot.compact.CompactModel` for ``form="compact"``.
        form: ``"rigid"`` (eq. 15, base parameters) or ``"compact"`` (eq. 19).
        input_gain: (n,) ``D`` (rigid form; default the robot's, ones for torque logs).
        window: s per window (each has its own free initial state); None: one per log.
        batch: s of log per NLP. Longer recordings are fitted batch after batch, each
            NLP carrying what the earlier ones found as a Gaussian prior (their estimate and
            Gauss-Newton information), so memory is bounded by one batch whatever the
            length; None: one NLP for everything.
        substeps: exponential RK4 steps per sample period; None: :func:`auto_substeps`.
        friction: how Coulomb friction enters the model (:func:`choose_friction`):
            ``"smooth"`` ``tanh(dq / eps)``; ``"scheduled"`` the sign of the measured
            velocity, constant over each sample, the intervals where it is not sure cut out
            of the shooting chain; ``"auto"``: smooth where the step can integrate it and no joint
            dwells near rest.
        friction_smoothing: ``eps`` in ``tanh(dq / eps)``, rad/s.
        sign_margin: rad/s, the warm-start speed beyond which a scheduled sign is sure.
        max_iter, tol: IPOPT's (per batch).
        threads: CPU threads for the shooting constraints.
        progress: ``progress(stage, done, total)``; stage ``"batch"`` counts the NLPs.

    Raises:
        ConfigError: no input, uneven sampling, a log too short or a joint that does not move.
        StiffModelError: ``substeps=None`` and the model needs too many (:func:`auto_substeps`).

    Warns:
        ExcitationWarning: parameters whose relative standard deviation exceeds 0.5.
    """
    t_start = time.perf_counter()
    n = robot.n
    eps = float(friction_smoothing)
    if eps <= 0:
        raise ConfigError(f"friction_smoothing = {eps}: must be > 0 rad/s")
    if batch is not None and window is not None and batch < window:
        raise ConfigError(f"batch = {batch} s is shorter than window = {window} s")
    if form == "rigid":
        if input_gain is None:
            input_gain = np.ones(n) if logs and logs[0].input_kind == "torque" else robot.actuators.input_gain
        model = _rigid_model(robot, start, np.asarray(input_gain, float), eps)
    elif form == "compact":
        cm = start.model if hasattr(start, "model") and isinstance(start.model, CompactModel) else start
        if not isinstance(cm, CompactModel):
            raise ConfigError("form='compact' needs a CompactFit or CompactModel as start")
        model = _compact_model(cm, eps)
    else:
        raise ConfigError(f"unknown form {form!r}; choose 'rigid' or 'compact'")
    periods = _check_logs(logs, n, model.start.size)
    init = {a: _initial_states(log, periods[a]) for a, log in enumerate(logs)}
    feedback, settle = velocity_feedback(model, np.vstack(list(init.values())))
    model = replace(model, time_constants=np.array([settle]))
    speeds = np.abs(np.vstack([x[:, n:] for x in init.values()]))
    slow_fraction = float(np.max(np.mean(speeds < sign_margin, axis=0)))
    friction, substeps = choose_friction(model, min(periods), friction, substeps, slow_fraction)
    if friction == "scheduled":
        signs = {a: coulomb_schedule(init[a], sign_margin) for a in init}
        cuts = {a: np.any(sg == 0, axis=1) for a, sg in signs.items()}
    else:
        signs = {a: np.zeros((log.n_samples - 1, n)) for a, log in enumerate(logs)}
        cuts = None
    windows = _windows(logs, window, min_samples=max(20, 2 * model.start.size), cuts=cuts)
    if not windows:
        raise ConfigError("no stretch of the logs keeps every joint's direction of motion for 3 samples: "
                          "the scheduled Coulomb friction has nothing to fit; record a faster motion")
    intervals = sum(log.n_samples - 1 for log in logs)
    cut_fraction = 1.0 - sum(w[2] - 1 for w in windows) / max(intervals, 1)
    batches = _batches(windows, periods, batch)
    say = progress or (lambda stage, done, total: None)
    npar = model.start.size
    steps = {Ts: _step_function(model, n, Ts, substeps, friction, eps, feedback) for Ts in sorted(set(periods))}
    jacobians = {Ts: _step_jacobian(step, n, npar) for Ts, step in steps.items()}

    d = np.zeros(npar)
    info = np.zeros((npar, npar))  # sum over batches of the output sensitivities' S'S
    sq_res, n_res, n_states = 0.0, 0, 0
    res_joint = np.zeros(n)
    statuses, iterations = [], 0
    violations = 0
    for k, group in enumerate(batches):
        say("batch", k, len(batches))
        sol = _solve_batch(model, steps, jacobians, group, logs, periods, init, signs, d, info, n, max_iter, tol,
                           threads, jit)
        d = sol["delta"]
        statuses.append(sol["status"])
        iterations += sol["iterations"]
        info = info + _information(jacobians, sol["windows"], logs, periods, signs, sol["X"], d, n, npar, threads)
        violations += _sign_violations(sol["windows"], signs, sol["X"], n)
        res = sol["residual"]
        sq_res += float(np.sum(res ** 2))
        res_joint += np.sum(res ** 2, axis=1)
        n_res += res.size
        n_states += 2 * n * len(group)
    say("batch", len(batches), len(batches))
    ok = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    status = next((s for s in statuses if s not in ok), statuses[-1])
    ipopt = {"status": status, "iterations": iterations, "success": all(s in ok for s in statuses),
             "batches": len(batches)}
    if not ipopt["success"]:
        warnings.warn(f"output-error IPOPT stopped with {status!r} ({iterations} iterations over "
                      f"{len(batches)} batch(es))", RuntimeWarning, stacklevel=2)
    values = np.maximum(model.start + model.scale * d, model.lower)  # IPOPT's interior may overshoot a bound by ~1e-9
    rms = np.sqrt(res_joint / max(n_res // n, 1))
    rms_start = _start_rms(steps, windows, logs, periods, init, signs, npar, n)
    if friction == "scheduled" and violations:
        warnings.warn(f"{violations} sample interval(s) end with a velocity against their scheduled Coulomb sign; "
                      f"a larger sign_margin (now {sign_margin} rad/s) cuts them out", RuntimeWarning, stacklevel=2)
    # Gauss-Newton covariance: residual variance over the information of every batch
    sigma2 = sq_res / max(n_res - npar - n_states, 1)
    cov = sigma2 * np.linalg.pinv(info) * np.outer(model.scale, model.scale)
    information = info / sigma2 / np.outer(model.scale, model.scale)  # inverse of cov, not inverted twice
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    weak = tuple(nm for nm, v, s in zip(model.names, values, std) if s > 0.5 * abs(v) and s > 1e-9)
    if weak:
        warnings.warn("the logs determine these parameters poorly (relative std > 0.5): " + ", ".join(weak)
                      + ". Record a longer or richer motion (pipeline.py excite)", ExcitationWarning, stacklevel=2)

    theta = None
    compact = None
    if form == "rigid":
        theta = start.base.lift(values, start.theta)
    else:
        cm = start.model if hasattr(start, "model") and isinstance(start.model, CompactModel) else start
        terms = tuple(ConfigTerm(t.joint, t.expr, float(values[3 * n + k])) for k, t in enumerate(cm.terms))
        std_doc = {"inertia": std[0:3 * n:3].tolist(), "viscous": std[1:3 * n:3].tolist(),
                   "coulomb": std[2:3 * n:3].tolist(),
                   "terms": [{"joint": cm.joint_names[t.joint], "expr": t.expr, "std": float(std[3 * n + k])}
                             for k, t in enumerate(cm.terms)],
                   "method": "output-error"}
        compact = CompactModel(cm.joint_names, values[0:3 * n:3].copy(), values[1:3 * n:3].copy(),
                               values[2:3 * n:3].copy(), terms, cm.input_kind, std_doc)
    say("done", 1, 1)
    return OutputErrorResult(form, model.names, values, std, model.start.copy(), cov, theta, compact, rms,
                             rms_start, ipopt, windows, eps, substeps, time.perf_counter() - t_start, weak,
                             measurements=n_res, information=information, friction=friction,
                             cut_fraction=cut_fraction, sign_violations=violations)


def _batches(windows: list[tuple[int, int, int]], periods: list[float],
             batch: float | None) -> list[list[tuple[int, int, int]]]:
    """Consecutive windows grouped into NLPs of about ``batch`` s of log each."""
    total = sum(w[2] * periods[w[0]] for w in windows)
    if batch is None or total <= batch * 1.05:
        return [windows]
    count = min(int(np.ceil(total / batch - 0.05)), len(windows))
    return [[windows[i] for i in c] for c in np.array_split(np.arange(len(windows)), count) if len(c)]


def _solve_batch(model: _Model, steps: dict[float, ca.Function], jacobians: dict[float, ca.Function],
                 windows: list[tuple[int, int, int]],
                 logs: Sequence[JointLog], periods: list[float], init: dict[int, np.ndarray],
                 signs: dict[int, np.ndarray], d_prior: np.ndarray,
                 info_prior: np.ndarray, n: int, max_iter: int, tol: float, threads: int,
                 jit: bool) -> dict[str, Any]:
    """One multiple-shooting NLP over ``windows``, with the Gaussian prior
    ``0.5 (delta - d_prior)' info_prior (delta - d_prior) / ANGLE_SCALE^2`` of earlier batches."""
    npar = model.start.size
    windows = sorted(windows, key=lambda w: periods[w[0]])  # the column order of X below
    Ntot = sum(w[2] for w in windows)
    delta = ca.MX.sym("delta", npar)
    X = ca.MX.sym("X", 2 * n, Ntot)
    Y = np.zeros((n, Ntot))
    X0 = np.zeros((2 * n, Ntot))
    g_parts, g_jac_parts, jac_parts, triplets = [], [], [], []
    n_g = 0
    col = 0
    for Ts, step in steps.items():
        cur, nxt, U = [], [], []
        for a, s, L in windows:
            if periods[a] != Ts:
                continue
            log = logs[a]
            Y[:, col:col + L] = log.q[s:s + L].T
            X0[:, col:col + L] = init[a][s:s + L].T
            cur += list(range(col, col + L - 1))
            nxt += list(range(col + 1, col + L))
            U.append(_interval_inputs(log, signs[a], s, L))
            col += L
        if not cur:
            continue
        mapped = jacobians[Ts].map(len(cur), "thread", max(1, threads))
        Uc = ca.DM(np.hstack(U))
        Phi, Jx, Jd = mapped(X[:, cur], Uc, delta)
        g_parts.append(ca.vec(step.map(len(cur), "thread", max(1, threads))(X[:, cur], Uc, delta) - X[:, nxt]))
        g_jac_parts.append(ca.vec(Phi - X[:, nxt]))
        jac_parts += [ca.vec(Jd), ca.vec(Jx)]
        triplets.append((n_g, np.asarray(cur), np.asarray(nxt)))
        n_g += 2 * n * len(cur)
    g = ca.vertcat(*g_parts)
    jac_g = _assemble_jacobian(jac_parts, triplets, n, npar, n_g, npar + 2 * n * Ntot)
    resid = (X[:n, :] - ca.DM(Y)) / ANGLE_SCALE
    P = info_prior / ANGLE_SCALE ** 2
    has_prior = bool(np.any(P))
    dd = delta - ca.DM(d_prior)
    f = 0.5 * ca.sumsqr(resid) + (0.5 * ca.mtimes([dd.T, ca.DM(P), dd]) if has_prior else 0)
    z = ca.vertcat(delta, ca.vec(X))
    lb_delta = np.where(np.isfinite(model.lower), (model.lower - model.start) / model.scale, -np.inf)
    lbx = np.concatenate([lb_delta, np.full(2 * n * Ntot, -np.inf)])
    d0 = np.maximum(d_prior, lb_delta)
    z0 = np.concatenate([d0, X0.T.ravel()])
    # Gauss-Newton converges linearly on a noisy log (the constraints' curvature times the
    # noise is left out of the Hessian below), and the last few of IPOPT's iterations to
    # ``tol`` move nothing a statistician would see: stop once the shooting defects are
    # below 1e-6 (a thousandth of a potentiometer count) and two steps in a row changed the objective by less than 1 % of one angle residual's
    # variance (a change of at most 0.1 std along any direction; against a full convergence
    # the estimates moved by under 0.001 std, for 1-2 of 6-7 iterations fewer on 60 s logs)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
            "ipopt.tol": tol, "ipopt.acceptable_tol": 1e-2, "ipopt.acceptable_iter": 2,
            "ipopt.acceptable_constr_viol_tol": 1e-6, "ipopt.acceptable_obj_change_tol": 0.01 / (n * Ntot),
            "ipopt.mu_strategy": "adaptive"}
    # Gauss-Newton Hessian: the objective's own (constant: the angles, and the prior)
    # without the constraints' curvature -- exact at a zero-residual optimum, and no second
    # derivatives of the dynamics to build or evaluate (the bulk of the cost otherwise)
    nz = npar + 2 * n * Ntot
    q_idx = npar + (np.arange(Ntot)[:, None] * 2 * n + np.arange(n)[None, :]).ravel()
    rows, cols, vals = q_idx.tolist(), q_idx.tolist(), [1.0 / ANGLE_SCALE ** 2] * q_idx.size
    if has_prior:
        r, c = np.triu_indices(npar)
        rows, cols, vals = r.tolist() + rows, c.tolist() + cols, P[r, c].tolist() + vals
    Hc = ca.DM.triplet(rows, cols, ca.DM(vals), nz, nz)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
    z_h, p_h = ca.MX.sym("z", nz), ca.MX.sym("p", 0)
    hess = ca.Function("hess_gn", [z_h, p_h, lam_f, lam_g], [lam_f * Hc],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    opts["hess_lag"] = hess
    opts["jac_g"] = ca.Function("jac_g_custom", [z, ca.MX.sym("p", 0)], [ca.vertcat(*g_jac_parts), jac_g],
                                ["x", "p"], ["g", "jac_g_x"])
    if jit:
        opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}})
    solver = ca.nlpsol("output_error", "ipopt", {"x": z, "f": f, "g": g}, opts)
    sol = solver(x0=z0, lbx=lbx, ubx=np.full(lbx.size, np.inf), lbg=0, ubg=0)
    stats = solver.stats()
    z_opt = np.asarray(sol["x"]).ravel()
    Xopt = z_opt[npar:].reshape(Ntot, 2 * n).T
    return {"delta": z_opt[:npar], "X": Xopt, "windows": windows, "residual": Xopt[:n] - Y, "status": stats.get("return_status"),
            "iterations": int(stats.get("iter_count", 0))}


def _start_rms(steps, windows, logs, periods, init, signs, npar, n) -> np.ndarray:
    """rad per joint: one-sample-ahead angle error of the warm start (a diagnostic)."""
    err = []
    for a, s, L in windows:
        x = init[a][s:s + L - 1].T
        u = _interval_inputs(logs[a], signs[a], s, L)
        pred = np.asarray(steps[periods[a]].map(L - 1)(x, u, np.zeros(npar)))
        err.append((pred[:n] - logs[a].q[s + 1:s + L].T))
    e = np.hstack(err)
    return np.sqrt(np.mean(e ** 2, axis=1))


def _assemble_jacobian(parts, blocks, n, npar, n_g, nz) -> ca.MX:
    """The sparse constraint Jacobian from the mapped step Jacobians (no AD through the map).

    Constraint block ``j`` (rows ``2n j ..``) is ``Phi(X_cur_j) - X_nxt_j``: ``dPhi/ddelta`` in the
    parameter columns, ``dPhi/dx`` in the columns of ``X_cur_j``, ``-I`` in those of ``X_nxt_j``.
    """
    m2 = 2 * n
    rows, cols, src = [], [], []
    offset = 0
    for (g0, cur, nxt) in blocks:
        J = cur.size
        jj = np.arange(J)
        # vec(Jd): (2n, npar*J) column-major -> entry (r, c) of block j at r + 2n (c + npar j)
        r, c = np.meshgrid(np.arange(m2), np.arange(npar), indexing="ij")
        rows.append((g0 + m2 * jj[:, None, None] + r[None]).ravel())
        cols.append(np.broadcast_to(c[None], (J, m2, npar)).ravel())
        src.append(offset + (r[None] + m2 * (c[None] + npar * jj[:, None, None])).ravel())
        offset += m2 * npar * J
        r, c = np.meshgrid(np.arange(m2), np.arange(m2), indexing="ij")
        rows.append((g0 + m2 * jj[:, None, None] + r[None]).ravel())
        cols.append((npar + m2 * cur[:, None, None] + c[None]).ravel())
        src.append(offset + (r[None] + m2 * (c[None] + m2 * jj[:, None, None])).ravel())
        offset += m2 * m2 * J
    n_var = offset
    for (g0, cur, nxt) in blocks:
        J = cur.size
        k = np.arange(m2 * J)
        rows.append(g0 + k)
        cols.append(npar + m2 * nxt[k // m2] + k % m2)
        src.append(n_var + (np.arange(m2 * J) * 0))  # all point at the one -1 entry
    rows, cols, src = (np.concatenate(a).astype(np.int64) for a in (rows, cols, src))
    order = np.lexsort((rows, cols))
    rows, cols, src = rows[order], cols[order], src[order]
    colind = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=nz))])
    sp = ca.Sparsity(n_g, nz, colind.tolist(), rows.tolist())
    values = ca.vertcat(*parts, ca.MX(-1.0))
    return ca.MX(sp, values[src.tolist()])


#: the sensitivity to the initial state at which the propagation restarts (see _information)
RESTART_GROWTH = 1e3


def _information(jacobians, windows, logs, periods, signs, Xopt, d_opt, n, npar, threads: int = 1) -> np.ndarray:
    """(npar, npar) Gauss-Newton information ``sum S'S`` of ``delta`` over ``windows``: output
    sensitivities to (delta, initial state) propagated through the step Jacobians at the
    optimum, the initial state eliminated (Schur complement, by QR), so the cost is linear
    in the log's length. Times ``1 / sigma^2`` it is the inverse covariance.

    On an arm that is unstable open loop (undamped, under gravity: the UR5) the
    sensitivities grow exponentially over a window, and eliminating those in floating point
    gives garbage; so the propagation restarts with a free state wherever the sensitivity
    to the initial state exceeds :data:`RESTART_GROWTH`. That discards a little information
    (the std comes out slightly conservative there), never adds any; a damped arm (the
    paper's) never restarts, and gets the exact information of its windows."""
    info = np.zeros((npar, npar))
    col = 0
    m = 2 * n

    def eliminate(rows: list[np.ndarray]) -> np.ndarray:
        R = np.linalg.qr(np.vstack(rows), mode="r")
        R22 = R[m:, m:] if R.shape[0] > m else np.zeros((0, npar))
        return R22.T @ R22

    for a, s, L in windows:
        x = Xopt[:, col:col + L - 1]
        u = _interval_inputs(logs[a], signs[a], s, L)
        _, Jx, Jd = jacobians[periods[a]].map(L - 1, "thread", max(1, threads))(x, u, d_opt)
        Jx = np.asarray(Jx).reshape(m, L - 1, m).transpose(1, 0, 2)
        Jd = np.asarray(Jd).reshape(m, L - 1, npar).transpose(1, 0, 2)
        S = np.hstack([np.eye(m), np.zeros((m, npar))])  # d x_k / d [x0, delta]
        rows: list[np.ndarray] = []
        for k in range(L):
            rows.append(S[:n].copy())
            if k == L - 1:
                break
            S = Jx[k] @ S
            S[:, m:] += Jd[k]
            if np.abs(S[:, :m]).max() > RESTART_GROWTH and len(rows) > m:
                info += eliminate(rows)
                rows, S = [], np.hstack([np.eye(m), np.zeros((m, npar))])
        if len(rows) > 1:
            info += eliminate(rows)
        col += L
    return info
