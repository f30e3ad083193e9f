"""Exciting trajectories (a Fourier series per joint) and the controller that tracks them.

The trajectory is the usual finite Fourier series of identification (Swevers et al., 1997)::

    q_i(t) = q0_i + w(t) sum_l [ a_il / (l wf) sin(l wf t) - b_il / (l wf) cos(l wf t) - c_i ]

with ``c_i`` chosen so the sum is zero at ``t = 0``, and ``w(t)`` a smooth ramp from 0 to 1
over ``ramp`` seconds, so the arm starts at rest at ``q0``. It is stored as JSON (the file
``excite`` writes and ``simulate --trajectory`` plays).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from atomic_io import read_json
from errors import ConfigError
from sim.plant import Plant

TRAJECTORY_SCHEMA = "fourier-trajectory/1"


def _ramp(t: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smooth step 0 -> 1 over ``[0, T]`` and its first two derivatives."""
    if T <= 0:
        one = np.ones_like(t)
        return one, 0 * one, 0 * one
    s = np.clip(t / T, 0.0, 1.0)
    inside = (t > 0) & (t < T)
    w = 10 * s**3 - 15 * s**4 + 6 * s**5
    dw = np.where(inside, (30 * s**2 - 60 * s**3 + 30 * s**4) / T, 0.0)
    ddw = np.where(inside, (60 * s - 180 * s**2 + 120 * s**3) / T**2, 0.0)
    return w, dw, ddw


@dataclass(frozen=True)
class FourierTrajectory:
    """A Fourier-series joint trajectory.

    Attributes:
        q0: (n,) rad, the centre (and the start: the arm starts at rest there).
        a, b: (n, L) rad/s, sine and cosine coefficients of the velocity.
        base_frequency: rad/s, ``wf``; the period is ``2 pi / wf``.
        ramp: s, fade-in time.
    """

    q0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    base_frequency: float
    ramp: float = 1.0

    @property
    def n(self) -> int:
        return int(self.q0.shape[0])

    def _series(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        L = self.a.shape[1]
        lw = self.base_frequency * np.arange(1, L + 1)            # (L,)
        ph = np.outer(t, lw)                                      # (N, L)
        s, c = np.sin(ph), np.cos(ph)
        pos = s @ (self.a / lw).T - c @ (self.b / lw).T + (self.b / lw).sum(axis=1)
        vel = c @ self.a.T + s @ self.b.T
        acc = -s @ (self.a * lw).T + c @ (self.b * lw).T
        return pos, vel, acc

    def sample(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations: each (N, n) for t (N,) s, or (n,) for a scalar."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, float))
        p, v, a = self._series(tt)
        w, dw, ddw = (x[:, None] for x in _ramp(tt, self.ramp))
        q = self.q0 + w * p
        dq = dw * p + w * v
        ddq = ddw * p + 2 * dw * v + w * a
        return (q[0], dq[0], ddq[0]) if scalar else (q, dq, ddq)

    def scaled(self, factor: float | np.ndarray) -> "FourierTrajectory":
        """The same shape with amplitudes times ``factor`` (scalar or per joint (n,))."""
        f = np.broadcast_to(np.asarray(factor, float), (self.n,))[:, None]
        return FourierTrajectory(self.q0, self.a * f, self.b * f, self.base_frequency, self.ramp)

    def to_dict(self) -> dict[str, Any]:
        return {"schema": TRAJECTORY_SCHEMA, "q0": self.q0.tolist(), "a": self.a.tolist(),
                "b": self.b.tolist(), "base_frequency": self.base_frequency, "ramp": self.ramp,
                "units": {"q0": "rad", "a": "rad/s", "b": "rad/s", "base_frequency": "rad/s", "ramp": "s"}}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> "FourierTrajectory":
        if doc.get("schema") != TRAJECTORY_SCHEMA:
            raise ConfigError(f"trajectory: 'schema' must be {TRAJECTORY_SCHEMA!r}, found {doc.get('schema')!r}")
        try:
            traj = cls(np.array(doc["q0"], float), np.array(doc["a"], float), np.array(doc["b"], float),
                       float(doc["base_frequency"]), float(doc.get("ramp", 1.0)))
        except (KeyError, ValueError, TypeError) as exc:
            raise ConfigError(f"trajectory: missing or bad field ({exc!r})") from exc
        if traj.a.shape != traj.b.shape or traj.a.shape[0] != traj.n or traj.base_frequency <= 0:
            raise ConfigError(f"trajectory: a {traj.a.shape}, b {traj.b.shape} must be (n, L) with n = "
                              f"{traj.n}, and base_frequency > 0")
        return traj

    @classmethod
    def load(cls, path: str | Path) -> "FourierTrajectory":
        return cls.from_dict(read_json(path, "trajectory", "write one with `pipeline.py excite`"))


@dataclass(frozen=True)
class TrajectoryLimits:
    """Bounds an exciting trajectory must respect, per joint (n,)."""

    lower: np.ndarray        # rad
    upper: np.ndarray        # rad
    velocity: np.ndarray     # rad/s
    input: np.ndarray        # input units (peak of the feedforward input)


def feedforward_input(plant: Plant, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                      gravity_compensation: float = 1.0) -> np.ndarray:
    """Input (N, n) that drives ``plant`` along the samples (N, n), eq. 15 solved for ``u``.

    Includes the gravity-cancellation part (``gravity_compensation`` of ``g``), as the
    amplifier sees it; Coulomb friction by ``sgn(dq)``.
    """
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        tau = plant.inverse_dynamics(q[k], dq[k], ddq[k]) - (1.0 - gravity_compensation) * plant.gravity(q[k])
        out[k] = tau + plant.viscous * dq[k] + plant.coulomb * np.sign(dq[k])
    return out / plant.input_gain


def fit_to_limits(traj: FourierTrajectory, plant: Plant, limits: TrajectoryLimits,
                  duration: float, margin: float = 0.9) -> FourierTrajectory:
    """Scale ``traj`` per joint so positions, velocities and the input stay within ``margin`` of the limits.

    Positions and velocities are linear in the amplitude; the input is not (gravity,
    Coulomb), so its bound is met by bisection on a common factor afterwards.
    """
    t = np.linspace(0.0, duration, max(200, int(duration * 50)))
    q, dq, _ = traj.sample(t)
    dev = q - traj.q0
    with np.errstate(divide="ignore", invalid="ignore"):
        room_up = (limits.upper - traj.q0) * margin
        room_lo = (traj.q0 - limits.lower) * margin
        if np.any(room_up <= 0) or np.any(room_lo <= 0):
            raise ConfigError(f"trajectory centre {traj.q0.tolist()} is not inside the joint limits")
        f_pos = np.minimum(np.where(dev.max(0) > 0, room_up / dev.max(0), np.inf),
                           np.where(dev.min(0) < 0, room_lo / -dev.min(0), np.inf))
        f_vel = np.where(np.abs(dq).max(0) > 0, margin * limits.velocity / np.abs(dq).max(0), np.inf)
    factor = np.minimum(np.minimum(f_pos, f_vel), 1e6)
    out = traj.scaled(factor)
    t_in = t[:: max(1, len(t) // 400)]

    def peak_ratio(c: float) -> float:
        qq, vv, aa = out.scaled(c).sample(t_in)
        return float(np.max(np.abs(feedforward_input(plant, qq, vv, aa)) / limits.input))

    if peak_ratio(1.0) > margin:
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if peak_ratio(mid) <= margin else (lo, mid)
        if lo == 0.0:
            raise ConfigError("no exciting motion fits the input limit: gravity or friction alone exceed it")
        out = out.scaled(lo)
    return out


def random_fourier_trajectory(q0: np.ndarray, harmonics: int = 5, period: float = 10.0,
                              seed: int = 0, ramp: float = 1.0) -> FourierTrajectory:
    """A random Fourier trajectory around ``q0`` (scale it with :func:`fit_to_limits`).

    Coefficients fall off as ``1/l`` so the motion is smooth but rich in ``ddq``.
    """
    rng = np.random.default_rng(seed)
    n = len(q0)
    fall = 1.0 / np.arange(1, harmonics + 1)
    a = rng.normal(size=(n, harmonics)) * fall
    b = rng.normal(size=(n, harmonics)) * fall
    return FourierTrajectory(np.asarray(q0, float), a, b, 2 * np.pi / period, ramp)


@dataclass
class TrajectoryTracker:
    """A simple joint-space tracker for recording excitation logs (not an MFCS).

    ``u = u_ff + D^-1 [ M(q_d) w^2 (q_d - q) + Kd (dq_d_hat - dq_hat) ]``, where

    * ``u_ff`` is the model feedforward of eq. 15 (without ``g``, which eq. 16 cancels)
      evaluated at the middle of the hold interval ``t_k + Ts / 2``: the held input
      stands for the average of the torque over ``[t_k, t_{k+1})``;
    * the feedback is computed-torque-like: scheduled on the full inertia ``M(q_d)`` of the
      reference (smooth, noise-free), every joint's error then obeys the same
      ``e'' + 2 zeta w e' + w^2 e = 0`` whatever the coupling. A diagonal gain on
      ``diag M(q0)`` does not: on an arm with strong inertial coupling or a large change of
      inertia over the motion (the UR5: ``M23 = 1.5`` against ``M33 = 0.84`` at home) the
      stiffness seen along some direction is several times the design's, ``w Ts`` leaves the
      sampled loop's stable range: at 16 ms the UR5's loop oscillated and saturated on 22-63 %
      of samples (10 seeds), and its logs identified the base parameters only within 32-76 %;
    * ``Kd = 2 zeta w M(q_d) - K`` (the plant's viscous damping already provides ``K``),
      projected onto the positive semidefinite matrices;
    * ``dq_hat`` is the backward difference of the measured angles through a first-order
      low-pass at ``3 w`` (a raw difference of potentiometer angles would put their noise
      into the input), and ``dq_d_hat`` the *same* estimator applied to the reference
      angles: comparing the lagged estimate with the exact reference velocity turns the
      estimator's lag (about ``Ts / 2 + 1 / (3 w)``, 44 ms at 16 ms) into a spurious error
      ``Kd ddq_d lag`` that, at 16 ms, was most of the tracking error (UR5: 10 mrad rms, 1-2
      without it; the paper's arm on its designed excitation: 3.9 mrad, 0.2 without it).

    The bandwidth is ``w = min(10, 0.15 / Ts)`` rad/s: ``w Ts`` small enough that the sampled
    loop (zero-order hold, differenced velocity, its filter) stays well damped; the
    trajectory's feedforward is kept within a margin of the input limit
    (:func:`fit_to_limits`), which leaves the feedback the rest.
    """

    plant: Plant
    trajectory: FourierTrajectory
    sample_period: float
    bandwidth: float | None = None
    damping_ratio: float = 0.9

    def reset(self, q0: np.ndarray) -> None:
        Ts = self.sample_period
        self.w = self.bandwidth or min(10.0, 0.15 / Ts)  # keep w Ts small: the loop is sampled
        self._q_prev = np.asarray(q0, float).copy()
        self._dq_hat = np.zeros_like(self._q_prev)
        self._qd_prev = self.trajectory.sample(0.0)[0]
        self._dqd_hat = np.zeros_like(self._q_prev)
        self._alpha = Ts / (Ts + 1.0 / (3.0 * self.w))

    def gains(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Kp, Kd)`` (n, n) in input units per rad and per rad/s at configuration ``q``."""
        p, w = self.plant, self.w
        M = p.mass_matrix(q)
        Kd = 2.0 * self.damping_ratio * w * M - np.diag(p.viscous)
        ev, V = np.linalg.eigh(0.5 * (Kd + Kd.T))
        Kd = (V * np.maximum(ev, 0.0)) @ V.T
        D = p.input_gain[:, None]
        return w**2 * M / D, Kd / D

    def step(self, k: int, t: float, q_meas: np.ndarray) -> np.ndarray:
        Ts = self.sample_period
        qd = self.trajectory.sample(t)[0]
        if k > 0:
            self._dq_hat = self._dq_hat + self._alpha * ((q_meas - self._q_prev) / Ts - self._dq_hat)
            self._dqd_hat = self._dqd_hat + self._alpha * ((qd - self._qd_prev) / Ts - self._dqd_hat)
        self._q_prev, self._qd_prev = q_meas.copy(), qd.copy()
        p = self.plant
        qm, dqm, ddqm = self.trajectory.sample(t + 0.5 * Ts)
        tau_ff = p.inverse_dynamics(qm, dqm, ddqm) - p.gravity(qm)
        tau_ff += p.viscous * dqm + p.coulomb * np.tanh(dqm / 1e-2)
        kp, kd = self.gains(qd)
        return tau_ff / p.input_gain + kp @ (qd - q_meas) + kd @ (self._dqd_hat - self._dq_hat)
