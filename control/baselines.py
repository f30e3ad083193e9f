"""Baselines for the tracking experiment: joint-space PID and computed torque.

The other comparisons of issue 5 already run in ``control.runtime``: no MFCS (``v = u``), the
paper's eq. 23, the ``exact`` variant and the disturbance observer (``dob``). This module adds
what a practitioner would otherwise use on the same arm, sampled exactly like MFCS (16 ms,
angles only, velocity ``w_k = (q_k - q_k-1) / Ts`` from the sampled angles, the same
``+-v_limit`` clip, conditional-integration anti-windup):

* :class:`JointPID` -- per joint, on the joint reference ``q_ref(t)`` (inverse kinematics of
  the circle)::

      v_k = K qdot_ref + Kp e_k + Ki I_k + Kd (qdot_ref - w_k),   e_k = q_ref - q_k,
      I_k = I_k-1 + Ts e_k

  with eq. 20's ``K qdot_ref`` as the feed-forward, the same model information eq. 22 gives
  MFCS. Gains by pole placement on the identified joint model ``A s^2 + B s`` (eq. 19's
  inertia and viscous terms): ``A s^3 + (B + Kd) s^2 + Kp s + Ki = A (s + wn)^3``, so
  ``Kd = 3 A wn - B``, ``Kp = 3 A wn^2``, ``Ki = A wn^3``; where the joint's own damping is
  faster (``B/A >= 3 wn``, joint 3) ``Kd = 0`` and the poles go to ``A (s + wn)^2 (s + p)``,
  ``p = B/A - 2 wn``: ``Kp = A (wn^2 + 2 wn p)``, ``Ki = A wn^2 p``.
* :class:`ComputedTorque` -- the identified model's inverse dynamics (Pinocchio ``rnea`` on
  model.json's rigid body, or eq. 19's compact model on the eq. 19 plant)::

      a   = qddot_ref + Kd (qdot_ref - w) + Kp e + Ki I                       (1/s^2)
      tau = M(q) a + C(q, qdot_ref) qdot_ref + K qdot_ref + F sgn(qdot_ref),  v = D^-1 tau

  i.e. ``rnea(q, qdot_ref, a) - g(q)`` plus the model's friction. Gravity is left to eq. 16,
  the cancellation block ``sim.loop`` adds for every controller alike (so an imperfect
  cancellation hits every controller the same way). Friction is fed forward on the
  *reference* velocity: cancelling ``K qdot`` with the 16 ms velocity difference (the
  textbook form) acts half a sample late and leaves joint 1's sampled loop with ``|S| > 2``
  already at ``wn = 0.5 rad/s``. The joint error then obeys
  ``A s^3 + (B + A Kd) s^2 + A Kp s + A Ki`` per joint: the PID's polynomial, so the same
  tuning serves, with the gains divided by ``A``.

**Tuning, the MFCS certificate's criteria.** Each joint's ``wn`` is the largest on a x1.05
grid (0.5 to 300 rad/s, every smaller one passing too) for which the *sampled* loop of that
joint's nominal model -- ``1/(A s^2 + B s)`` under zero-order hold, the PID above with the
differenced velocity, and the one-sample delay when there is one -- passes criteria 1-4 of
``synthesize`` (docs/control.md section 6): stable, ``|S(e^jwTs)| <= 2``, ``||Gn||_2 <= 1``,
and 3 x the RMS input the sensor noise drives within what the input limit leaves once the
task is paid (:func:`tune_joint`). The check is nominal and per joint
(:func:`sampled_joint_loop`); the MFCS certificate covers the whole plant family, so the
baselines are tuned *less* conservatively than MFCS.

Both baselines have the same nominal joint loop (computed torque adds the model's
feed-forward: inertia, coupling, Coriolis, Coulomb). MFCS is a PID in that loop too: eq. 23
with linearised eq. 22 is exactly ``Kp = K (T - U)``, ``Ki = -K U T``, ``Kd = K`` in the
sampled loop (docs/tracking.md). What differs is where the gains come from, the
feed-forward, and whether the outer loop runs in task space.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.signal as sig

from control.tracking import ArmKinematics, CircleTask
from errors import ConfigError

#: the wn grid of the tuning search: rad/s.
WN_MIN, WN_MAX, WN_FACTOR = 0.5, 300.0, 1.05
#: sensitivity bound of the tuning (the MFCS certificate's default ``Ms_max``).
MS_MAX = 2.0


def joint_reference(kin: ArmKinematics, task: CircleTask, t: float | np.ndarray,
                    h: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The circle in joint space at time(s) ``t`` (s).

    Returns:
        ``q_ref`` rad (inverse kinematics, the task's elbow branch), ``qdot_ref`` rad/s and
        ``qddot_ref`` rad/s^2 by central differences of ``q_ref`` over ``t +- h`` (errors
        ``O(h^2)``: below 1e-8 of their size on the paper's circle); each (3,) for a scalar
        ``t``, else (N, 3).
    """
    t = np.asarray(t, float)
    stacked = np.concatenate([t - h, t, t + h], axis=None)
    q = kin.inverse(task.reference(stacked)[0], task.elbow)
    qm, q0, qp = np.split(q, 3)
    qd, qdd = (qp - qm) / (2.0 * h), (qp - 2.0 * q0 + qm) / h**2
    if t.ndim == 0:
        return q0[0], qd[0], qdd[0]
    return q0, qd, qdd


class _ReferenceCache:
    """``joint_reference`` at the sample times ``k Ts``, computed 256 samples at a time."""

    CHUNK = 256

    def __init__(self, kin: ArmKinematics, task: CircleTask, Ts: float):
        self.kin, self.task, self.Ts = kin, task, Ts
        self.start = -1
        self.q = self.qd = self.qdd = np.empty((0, 3))

    def at(self, k: int, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if abs(t - k * self.Ts) > 1e-9 * max(1.0, abs(t)):      # not on the sample grid: compute it
            return joint_reference(self.kin, self.task, t)
        if not self.start <= k < self.start + self.q.shape[0]:
            self.start = k
            self.q, self.qd, self.qdd = joint_reference(self.kin, self.task, (k + np.arange(self.CHUNK)) * self.Ts)
        i = k - self.start
        return self.q[i], self.qd[i], self.qdd[i]


@dataclass(frozen=True)
class SampledJointLoop:
    """One joint's sampled loop, checked like the MFCS certificate checks its own (nominal only).

    Attributes:
        stable: every closed-loop pole inside the unit circle.
        Ms: ``max |S(e^jwTs)|``, ``S = 1/(1 + C P)`` (``inf`` when unstable); Ms_omega: rad/s.
        noise_gain: ``||Gn||_2``, the H2 norm of ``Gn = C P/(1 + C P)`` for white noise per
            sample: the RMS angle per RMS of sensor noise (rad/rad).
        noise_input: ``||C S||_2``: the RMS input per RMS of sensor noise (V/rad).
    """

    stable: bool
    Ms: float
    Ms_omega: float
    noise_gain: float
    noise_input: float


def sampled_joint_loop(A: float, B: float, Kp: float, Ki: float, Kd: float, Ts: float,
                       delay_samples: int = 0, points: int = 800) -> SampledJointLoop:
    """One joint's sampled loop: plant ``1/(A s^2 + B s)`` (V -> rad) under ZOH, controller
    ``v = -(Kp + Ki Ts z/(z - 1) + Kd (z - 1)/(Ts z)) q`` (the PID form of the module
    docstring: velocity differenced over ``Ts``, integral ``I_k = I_k-1 + Ts e_k``).

    Args:
        A: V s^2/rad (> 0), B: V s/rad, Kp: V/rad, Ki: V/(rad s), Kd: V s/rad, Ts: s.
        delay_samples: 0 or 1 (the output held one sample later).
        points: frequencies: ``Ms`` on a log grid from 1e-3 rad/s to ``pi/Ts``, the H2 norms
            on a uniform grid of ``[0, pi/Ts]`` (``||H||_2^2 = (1/pi) int_0^pi |H(e^jt)|^2 dt``).
    """
    if not A > 0:
        raise ConfigError(f"joint model inertia A = {A} must be > 0 for the sampled loop")
    num_p, den_p, _ = sig.cont2discrete(([1.0], [A, B, 0.0]), Ts, method="zoh")
    num_p = np.trim_zeros(np.atleast_1d(np.squeeze(num_p)), "f")
    den_p = np.asarray(den_p, float)
    if delay_samples:
        den_p = np.polymul(den_p, [1.0, 0.0])
    num_c = np.array([Kp * Ts + Ki * Ts**2 + Kd, -Kp * Ts - 2.0 * Kd, Kd])
    den_c = np.array([Ts, -Ts, 0.0])
    open_den = np.polymul(den_p, den_c)
    open_num = np.polymul(num_p, num_c)
    char = np.polyadd(open_den, open_num)
    if np.max(np.abs(np.roots(char))) >= 1.0 - 1e-9:
        return SampledJointLoop(False, float("inf"), float("nan"), float("inf"), float("inf"))
    w = np.logspace(-3, np.log10(np.pi / Ts), points)
    z = np.exp(1j * w * Ts)
    S = np.abs(np.polyval(open_den, z) / np.polyval(char, z))
    k = int(np.argmax(S))
    # H2 norms; both transfers are proper and stable here, and C S has no pole at z = 1
    theta = np.linspace(0.0, np.pi, 3 * points)
    zt = np.exp(1j * theta)
    ch = np.polyval(char, zt)
    Gn = np.abs(np.polyval(open_num, zt) / ch)
    CS = np.abs(np.polyval(np.polymul(num_c, den_p), zt) / ch)
    h2 = lambda H: float(np.sqrt(np.trapezoid(H**2, theta) / np.pi))  # noqa: E731
    return SampledJointLoop(True, float(S[k]), float(w[k]), h2(Gn), h2(CS))


@dataclass(frozen=True)
class JointTuning:
    """One joint's tuned PID gains (computed torque divides them by ``A``).

    Attributes:
        wn: rad/s, the closed-loop pole of the design (triple, or double with ``Kd = 0``).
        Kp, Ki, Kd: V/rad, V/(rad s), V s/rad.
        A, B: the joint model it was tuned on (V s^2/rad, V s/rad).
        loop: the nominal sampled loop at ``wn``.
        bound: the criterion that fails just above ``wn`` (text).
    """

    wn: float
    Kp: float
    Ki: float
    Kd: float
    A: float
    B: float
    loop: SampledJointLoop
    bound: str

    def to_dict(self) -> dict[str, Any]:
        return {"wn": self.wn, "Kp": self.Kp, "Ki": self.Ki, "Kd": self.Kd, "A": self.A, "B": self.B,
                "Ms": self.loop.Ms, "Ms_omega_rad_s": self.loop.Ms_omega, "noise_gain": self.loop.noise_gain,
                "noise_input_V_per_rad": self.loop.noise_input, "bound": self.bound,
                "units": {"wn": "rad/s", "Kp": "V/rad", "Ki": "V/(rad s)", "Kd": "V s/rad"}}


def pid_gains(A: float, B: float, wn: float) -> tuple[float, float, float]:
    """``(Kp, Ki, Kd)`` placing the poles of ``A s^3 + (B + Kd) s^2 + Kp s + Ki`` (module docstring)."""
    if B >= 3.0 * A * wn:
        # the joint's own damping is already faster than wn: no derivative, the third pole at
        # p = B/A - 2 wn >= wn, the other two at wn: A (s + wn)^2 (s + p)
        p = B / A - 2.0 * wn
        return A * (wn**2 + 2.0 * wn * p), A * wn**2 * p, 0.0
    return 3.0 * A * wn**2, A * wn**3, 3.0 * A * wn - B


def _failure(loop: SampledJointLoop, Ms_max: float, noise_rms: float, v_budget: float) -> str | None:
    """The first criterion ``loop`` violates, as text, or None."""
    if not loop.stable:
        return "sampled loop unstable"
    if loop.Ms > Ms_max:
        return f"|S| = {loop.Ms:.2f} > {Ms_max:g} at {loop.Ms_omega:.3g} rad/s"
    if loop.noise_gain > 1.0:
        return f"||Gn||_2 = {loop.noise_gain:.2f} > 1"
    if 3.0 * noise_rms * loop.noise_input > v_budget:
        return f"3 x noise input {3.0 * noise_rms * loop.noise_input:.2f} V > {v_budget:.2f} V left by the task"
    return None


@functools.lru_cache(maxsize=256)
def tune_joint(A: float, B: float, Ts: float, delay_samples: int = 0, Ms_max: float = MS_MAX,
               noise_rms: float = 0.0, v_budget: float = np.inf) -> JointTuning:
    """The largest ``wn`` on the grid (every smaller one passing too) whose nominal sampled loop
    meets the MFCS certificate's criteria 1-4 on this joint: stable, ``|S| <= Ms_max``,
    ``||Gn||_2 <= 1``, and ``3 noise_rms ||C S||_2 <= v_budget``.

    Args:
        A, B: the joint's model, V s^2/rad and V s/rad (``M_ii / D_i`` and ``K_i / D_i`` for
            the rigid body).
        Ts: s; delay_samples: 0 or 1.
        Ms_max: the sensitivity bound (2).
        noise_rms: rad, the sensor noise (``control.design.sensor_noise_rms``; 0: no noise check).
        v_budget: V, what the input limit leaves for noise once the task's own input is paid.

    Raises:
        ConfigError: even ``wn = 0.5 rad/s`` fails (the joint cannot be tuned this way).
    """
    best: tuple[float, tuple[float, float, float], SampledJointLoop] | None = None
    wn = WN_MIN
    bound = f"grid end {WN_MAX:g} rad/s"
    while wn <= WN_MAX:
        gains = pid_gains(A, B, wn)
        loop = sampled_joint_loop(A, B, *gains, Ts, delay_samples)
        why = _failure(loop, Ms_max, noise_rms, v_budget)
        if why:
            bound = f"{why} at wn = {wn:.3g} rad/s"
            break
        best = (wn, gains, loop)
        wn *= WN_FACTOR
    if best is None:
        raise ConfigError(f"baseline tuning: the joint model A = {A:.4g}, B = {B:.4g} fails the sampled-loop check "
                          f"already at wn = {WN_MIN} rad/s ({bound})")
    wn, (Kp, Ki, Kd), loop = best
    return JointTuning(wn, Kp, Ki, Kd, A, B, loop, bound)


class _JointLoop(ABC):
    """What PID and computed torque share: reference, differenced velocity, clipped integral, faults.

    ``Kp, Ki, Kd`` are the PID gains of :func:`tune_joint` divided by ``gain_scale``
    (1 for PID; the joint inertias ``A`` for computed torque, whose law multiplies by ``M(q)``).
    """

    def __init__(self, kin: ArmKinematics, task: CircleTask, Ts: float, v_limit: np.ndarray,
                 tuning: tuple[JointTuning, ...], gain_scale: np.ndarray | float = 1.0):
        self.kin, self.task, self.Ts = kin, task, float(Ts)
        self.reference = _ReferenceCache(kin, task, self.Ts)
        self.v_limit = np.asarray(v_limit, float)
        self.tuning = tuning
        scale = np.broadcast_to(np.asarray(gain_scale, float), (len(tuning),))
        self.Kp = np.array([g.Kp for g in tuning]) / scale
        self.Ki = np.array([g.Ki for g in tuning]) / scale
        self.Kd = np.array([g.Kd for g in tuning]) / scale
        self.fault = False
        self.faults = 0
        self.last_u: np.ndarray | None = None

    def reset(self, q0: np.ndarray) -> None:
        self.q_prev = np.asarray(q0, float).copy()
        self.integ = np.zeros(len(self.tuning))
        self.v_safe = np.zeros(len(self.tuning))
        self.gap = 1
        self.fault = False
        self.faults = 0
        self.last_u = None

    @abstractmethod
    def _law(self, q: np.ndarray, w: np.ndarray, e: np.ndarray, integ: np.ndarray, qdr: np.ndarray,
             qddr: np.ndarray) -> np.ndarray:
        """The unclipped output (V) from the measured angles, velocity, error, integral and reference."""

    def step(self, k: int, t: float, q_meas: np.ndarray) -> np.ndarray:
        """Sample ``k`` at ``t`` s from the measured angles (3,) rad -> the voltage (3,) V."""
        q = np.asarray(q_meas, float)
        if not np.all(np.isfinite(q)):
            return self._hold()
        w = (q - self.q_prev) / (self.Ts * self.gap)
        qr, qdr, qddr = self.reference.at(k, t)
        e = qr - q
        integ = self.integ + self.Ts * e
        v_raw = self._law(q, w, e, integ, qdr, qddr)
        # conditional integration: no integrating while the output is clipped in e's direction
        push = (np.abs(v_raw) > self.v_limit) & (np.sign(e) == np.sign(v_raw))
        if np.any(push):
            integ = np.where(push, self.integ, integ)
            v_raw = self._law(q, w, e, integ, qdr, qddr)
        v = np.clip(v_raw, -self.v_limit, self.v_limit)
        if not np.all(np.isfinite(v)):
            return self._hold()
        self.q_prev, self.integ, self.v_safe, self.gap = q.copy(), integ, v, 1
        self.last_u = v_raw
        return v.copy()

    def _hold(self) -> np.ndarray:
        """A non-finite sample: hold the last safe output, latch the fault, widen the next difference."""
        self.fault = True
        self.faults += 1
        self.gap += 1
        return self.v_safe.copy()


class JointPID(_JointLoop):
    """Joint-space PID with eq. 20's velocity feed-forward (module docstring), a ``sim.loop`` Controller.

    Args:
        kin, task: the arm and the circle (the joint reference is its inverse kinematics).
        K: (3,) V s/rad, eq. 20's nominal ``K`` (feed-forward ``K qdot_ref``).
        tuning: per joint, from :func:`tune_joint`.
        Ts: s; v_limit: (3,) V.
    """

    def __init__(self, kin: ArmKinematics, task: CircleTask, K: np.ndarray, tuning: tuple[JointTuning, ...],
                 Ts: float, v_limit: np.ndarray):
        super().__init__(kin, task, Ts, v_limit, tuning)
        self.K = np.asarray(K, float)

    def _law(self, q, w, e, integ, qdr, qddr):  # noqa: ANN001, ANN202 - typed in _JointLoop
        return self.K * qdr + self.Kp * e + self.Ki * integ + self.Kd * (qdr - w)


class ComputedTorque(_JointLoop):
    """Computed torque on an identified model (module docstring), a ``sim.loop`` Controller.

    Args:
        model: a ``sim.plant`` plant built from the *identified* model (``RigidBodyPlant`` of
            model.json's ``rigid_robot()``, or ``CompactPlant`` of its eq. 19 part): its
            ``inverse_dynamics``, ``gravity``, ``viscous``, ``coulomb``, ``input_gain``.
        tuning: per joint, from :func:`tune_joint` on ``A = M_ii/D`` of that model; the
            gains are divided by ``A`` (the law multiplies by ``M(q)``).
    """

    def __init__(self, kin: ArmKinematics, task: CircleTask, model: Any, tuning: tuple[JointTuning, ...],
                 Ts: float, v_limit: np.ndarray):
        super().__init__(kin, task, Ts, v_limit, tuning, np.array([g.A for g in tuning]))
        self.model = model

    def _law(self, q, w, e, integ, qdr, qddr):  # noqa: ANN001, ANN202 - typed in _JointLoop
        m = self.model
        a = qddr + self.Kd * (qdr - w) + self.Kp * e + self.Ki * integ
        # M(q) a + C(q, qdot_ref) qdot_ref: rnea with the reference velocity, gravity left to eq. 16
        tau = m.inverse_dynamics(q, qdr, a) - m.gravity(q) + m.viscous * qdr + m.coulomb * np.sign(qdr)
        return tau / m.input_gain


def joint_models(model: Any, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint ``A = M_ii(q) / D_i`` (V s^2/rad) and ``B = K_i / D_i`` (V s/rad) of a plant-like model."""
    M = np.asarray(model.mass_matrix(q), float)
    return np.diag(M) / model.input_gain, np.asarray(model.viscous, float) / model.input_gain


def tune(A: np.ndarray, B: np.ndarray, Ts: float, delay_samples: int = 0, Ms_max: float = MS_MAX,
         noise_rms: float = 0.0, v_budget: np.ndarray | float = np.inf) -> tuple[JointTuning, ...]:
    """:func:`tune_joint` on every joint (``v_budget`` per joint or one for all)."""
    budget = np.broadcast_to(np.asarray(v_budget, float), np.shape(A))
    return tuple(tune_joint(float(a), float(b), Ts, delay_samples, Ms_max, noise_rms, float(vb))
                 for a, b, vb in zip(A, B, budget))
