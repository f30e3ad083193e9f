"""The controller as it runs on the arm's computer: eq. 22 (outer) and eq. 23 (inner) step by step.

Two small step functions with explicit state, called once per sample ``k``:

* :func:`task_step` -- eq. 22, ``u = [J K^-1]^-1 (U phi - Q)`` on the circle, from the
  measured angles (analytic Jacobian of the paper's arm);
* :func:`mfcs_step` -- the inner loop, one of ``paper`` (eq. 23 exactly as PAPER_NOTES
  section 5 states it), ``exact`` (``v = u + T int(u - K thd)``), ``dob`` (a disturbance
  observer, ``Q = T/(s + T)``) or ``none`` (``v = u``); ``control.discrete`` has the same
  loops as linear systems, and the tests hold the two to each other.

Safety, in both: the output is clipped to ``+-v_limit`` (``u_limit`` for eq. 22); the
integrator does not wind up (``clamp``: the integral is frozen while the output is
saturated and integrating would push it further; the observer of ``dob`` sees the clipped
input it really applied); a non-finite input or result holds the last safe output and
raises the fault flag (latched until :func:`mfcs_reset`), and the state is left as it was,
so the velocity after a dropout is differenced over the real gap.

:class:`MFCSController` wraps both in the ``sim.loop.Controller`` protocol.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from control.discrete import VARIANTS
from control.tracking import ArmKinematics, CircleTask
from errors import ConfigError

ANTI_WINDUP = ("clamp", "none")


@dataclass(frozen=True)
class MFCSParams:
    """Parameters of the inner loop.

    Attributes:
        K: (n,) V s/rad, nominal model ``K thd = u`` (eq. 20).
        T: (n,) 1/s, the filter ``f = T/(s + T)`` (eq. 21).
        Ts: s, sampling period.
        v_limit: (n,) V, output saturation.
        variant: ``paper``, ``exact``, ``dob`` or ``none``.
        anti_windup: ``clamp`` or ``none``.
        delay_samples: 0 or 1 (the ``dob`` observer compares with the input that was applied).
    """

    K: np.ndarray
    T: np.ndarray
    Ts: float
    v_limit: np.ndarray
    variant: str = "paper"
    anti_windup: str = "clamp"
    delay_samples: int = 0

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ConfigError(f"unknown inner-loop variant {self.variant!r}; choose one of {list(VARIANTS)}")
        if self.anti_windup not in ANTI_WINDUP:
            raise ConfigError(f"anti_windup must be one of {list(ANTI_WINDUP)}, got {self.anti_windup!r}")
        if not self.Ts > 0:
            raise ConfigError(f"Ts = {self.Ts} s must be > 0")
        if self.delay_samples not in (0, 1):
            raise ConfigError(f"delay_samples must be 0 or 1, got {self.delay_samples}")
        if np.any(np.asarray(self.K) <= 0) or np.any(np.asarray(self.T) < 0) or np.any(np.asarray(self.v_limit) <= 0):
            raise ConfigError("MFCS parameters: K and v_limit must be > 0 and T >= 0 on every joint")

    @property
    def n(self) -> int:
        return int(np.asarray(self.K).size)

    @property
    def dob_pole(self) -> np.ndarray:
        """(n,) ``a = exp(-T Ts)``: the observer's filter, exact for ZOH."""
        return np.exp(-np.asarray(self.T) * self.Ts)


@dataclass
class MFCSState:
    """State of the inner loop (mutated by :func:`mfcs_step`).

    Attributes:
        q_prev: (n,) rad, the last good measured angles.
        integ: (n,) V s for ``paper``/``exact`` (the integral ``I``), V for ``dob`` (``dhat``).
        v_prev, v_prev2: (n,) V, the clipped outputs of the last two samples.
        v_safe: (n,) V, the last safe output (held on a fault).
        gap: samples since ``q_prev`` was read (1 normally; more after a dropout).
        fault: latched when an input or result was not finite.
        faults: how many samples faulted.
        saturated: (n,) the last output was clipped.
    """

    q_prev: np.ndarray
    integ: np.ndarray
    v_prev: np.ndarray
    v_prev2: np.ndarray
    v_safe: np.ndarray
    gap: int = 1
    fault: bool = False
    faults: int = 0
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


def mfcs_reset(params: MFCSParams, q0: np.ndarray) -> MFCSState:
    """The state at rest at ``q0`` (rad): ``thd_0 = 0``, integral 0, output 0, no fault."""
    n = params.n
    q0 = np.asarray(q0, float)
    if q0.shape != (n,) or not np.all(np.isfinite(q0)):
        raise ConfigError(f"mfcs_reset: q0 must be {n} finite angles, got {q0}")
    z = np.zeros(n)
    return MFCSState(q0.copy(), z.copy(), z.copy(), z.copy(), z.copy(), 1, False, 0, np.zeros(n, bool))


def mfcs_step(params: MFCSParams, state: MFCSState, u: np.ndarray, q_meas: np.ndarray) -> np.ndarray:
    """One sample of the inner loop (the module docstring; PAPER_NOTES section 5 for ``paper``).

    Args:
        params: the loop.
        state: updated in place.
        u: (n,) V, the model input from the outer loop (eq. 22).
        q_meas: (n,) rad, the angles read at this sample.

    Returns:
        (n,) V, the voltage to apply (clipped to ``+-v_limit``).
    """
    u = np.asarray(u, float)
    q = np.asarray(q_meas, float)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(q))):
        return _fault(state)
    K, T, Ts, lim = params.K, params.T, params.Ts, params.v_limit
    w = (q - state.q_prev) / (Ts * state.gap)          # thd_k, rad/s
    if params.variant == "none":
        v_raw, integ = u, state.integ
    elif params.variant in ("paper", "exact"):
        e = u - K * w                                  # e_k = u_k - K thd_k
        integ = state.integ + Ts * e                   # I_k = I_k-1 + Ts e_k
        base = e if params.variant == "paper" else u
        v_raw = base + T * integ                       # v_k = e_k + T I_k   (exact: u_k + T I_k)
        if params.anti_windup == "clamp":
            # conditional integration: do not integrate while saturated in the direction of e
            push = (np.abs(v_raw) > lim) & (np.sign(e) == np.sign(v_raw))
            if np.any(push):
                integ = np.where(push, state.integ, integ)
                v_raw = base + T * integ
    else:  # dob
        a = params.dob_pole
        v_applied = state.v_prev if params.delay_samples == 0 else state.v_prev2
        integ = a * state.integ + (1.0 - a) * (K * w - v_applied)   # dhat_k
        v_raw = u - integ
    v = np.clip(v_raw, -lim, lim)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(integ))):
        return _fault(state)
    state.q_prev = q.copy()
    state.integ = integ
    state.v_prev2 = state.v_prev
    state.v_prev = v
    state.v_safe = v
    state.gap = 1
    state.saturated = v != v_raw
    return v.copy()


def _fault(state: MFCSState) -> np.ndarray:
    """Hold the last safe output; the skipped sample widens the velocity difference."""
    state.fault = True
    state.faults += 1
    state.gap += 1
    return state.v_safe.copy()


@dataclass(frozen=True)
class TaskParams:
    """Eq. 22 on the circle.

    Attributes:
        kin: the arm's kinematics (shoulder frame).
        task: the circle.
        K: (3,) V s/rad (eq. 20).
        U: 1/s, the outer-loop gain (< 0; the paper's -0.8).
        u_limit: (3,) V, clip on ``u``.
        min_det: m^3, ``|det J|`` below which the arm is called singular (fault, hold ``u``).
    """

    kin: ArmKinematics
    task: CircleTask
    K: np.ndarray
    U: float
    u_limit: np.ndarray
    min_det: float = 1e-4


@dataclass
class TaskState:
    """State of the outer loop: the last safe ``u`` (V) and the latched fault flag."""

    u_safe: np.ndarray
    fault: bool = False
    faults: int = 0


def task_reset(params: TaskParams) -> TaskState:
    """The outer loop's state before the first sample: ``u_safe = 0``, no fault."""
    return TaskState(np.zeros(3))


def task_step(params: TaskParams, state: TaskState, t: float, q_meas: np.ndarray) -> np.ndarray:
    """Eq. 22 at time ``t`` (s) from the measured angles (3,) rad -> ``u`` (3,) V."""
    q = np.asarray(q_meas, float)
    if not (np.isfinite(t) and np.all(np.isfinite(q))):
        return _task_fault(state)
    J = params.kin.jacobian(q)
    if abs(np.linalg.det(J)) < params.min_det:
        return _task_fault(state)
    x_d, xdot_d = params.task.reference(t)
    phi = params.kin.position(q) - x_d
    u = params.K * np.linalg.solve(J, params.U * phi + xdot_d)
    if not np.all(np.isfinite(u)):
        return _task_fault(state)
    u = np.clip(u, -params.u_limit, params.u_limit)
    state.u_safe = u
    return u.copy()


def _task_fault(state: TaskState) -> np.ndarray:
    state.fault = True
    state.faults += 1
    return state.u_safe.copy()


class MFCSController:
    """Eqs. 22 and 23 as a ``sim.loop.Controller`` (``reset(q0)``, ``step(k, t, q_meas) -> v``).

    Args:
        inner: the inner loop.
        outer: eq. 22 on the circle, or a function ``(k, t, q_meas) -> u`` (V) for other
            commands (a step, a stored sequence).
    """

    def __init__(self, inner: MFCSParams, outer: TaskParams | Callable[[int, float, np.ndarray], np.ndarray]):
        self.inner = inner
        self.outer = outer
        self.state: MFCSState | None = None
        self.task_state: TaskState | None = None
        self.last_u: np.ndarray | None = None    # the model input of the last sample (V)

    @property
    def fault(self) -> bool:
        """Either loop has latched a fault since the last reset."""
        return bool((self.state and self.state.fault) or (self.task_state and self.task_state.fault))

    def reset(self, q0: np.ndarray) -> None:
        self.state = mfcs_reset(self.inner, q0)
        self.task_state = task_reset(self.outer) if isinstance(self.outer, TaskParams) else None
        self.last_u = None

    def step(self, k: int, t: float, q_meas: np.ndarray) -> np.ndarray:
        if isinstance(self.outer, TaskParams):
            u = task_step(self.outer, self.task_state, t, q_meas)
        else:
            u = np.asarray(self.outer(k, t, q_meas), float)
        self.last_u = u
        return mfcs_step(self.inner, self.state, u, q_meas)
