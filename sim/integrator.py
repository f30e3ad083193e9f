"""Time stepping of a plant with Coulomb friction that truly sticks.

A smooth ``tanh`` friction never holds a joint still: it creeps under any torque. Here a
joint at rest stays at rest while the torque needed to hold it, ``|lambda_i| <= Fs_i``
(breakaway friction), and breaks away in the direction of ``lambda_i`` otherwise (the
"switch" model of Karnopp, extended to coupled joints by holding all stuck joints at
zero acceleration and releasing the most overloaded one until the rest hold).

Between friction events the modes are fixed and the smooth dynamics are integrated with
classical RK4 (4th order). The events themselves are *located* inside the step: a sliding
joint whose velocity reaches zero, or a stuck joint whose holding torque reaches its
breakaway level, splits the step at that instant (found by Illinois regula falsi on the
RK4 sub-step), the modes are decided again there, and the rest of the step continues in
the new modes. Without this, bringing a joint to rest only at the step's end costs up to
one step of lag at every reversal (a first-order error whose momentum loss persists for a
viscous time constant, and biases any friction identified from the result).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from sim.plant import Plant

#: events located per step at most; beyond that the rest of the step uses the end-of-step rule
MAX_EVENTS_PER_STEP = 8
#: regula falsi iterations per event, and the bracket width (fraction of the step) that ends them
_EVENT_ITERATIONS = 12
_EVENT_XTOL = 1e-7


@dataclass
class PlantState:
    """State of a plant: ``q: (n,) rad``, ``dq: (n,) rad/s``, ``stuck: (n,) bool``."""

    q: np.ndarray
    dq: np.ndarray
    stuck: np.ndarray

    @classmethod
    def at_rest(cls, q0: np.ndarray) -> "PlantState":
        q0 = np.asarray(q0, float).copy()
        return cls(q0, np.zeros_like(q0), np.ones(q0.shape, dtype=bool))

    def copy(self) -> "PlantState":
        return PlantState(self.q.copy(), self.dq.copy(), self.stuck.copy())


def _reduced_acceleration(M: np.ndarray, rhs: np.ndarray, free: np.ndarray) -> np.ndarray:
    """``ddq`` with stuck joints held (``ddq_S = 0``): solve ``M_FF ddq_F = rhs_F``."""
    ddq = np.zeros_like(rhs)
    if free.any():
        ddq[free] = np.linalg.solve(M[np.ix_(free, free)], rhs[free])
    return ddq


def _holding_torque(plant: Plant, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, stuck: np.ndarray,
                    direction: np.ndarray) -> np.ndarray:
    """(n,) N m: the friction torque that keeps the ``stuck`` joints at rest (0 on the others)."""
    base = tau - plant.bias(q, dq) - plant.viscous * dq - plant.coulomb * direction
    if getattr(plant, "decoupled", False):
        # diagonal inertia: holding one joint does not load the others
        return np.where(stuck, base, 0.0)
    M = plant.mass_matrix(q)
    return np.where(stuck, base - M @ _reduced_acceleration(M, base, ~stuck), 0.0)


def friction_modes(plant: Plant, q: np.ndarray, dq: np.ndarray, tau: np.ndarray,
                   stuck: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decide which joints at rest stay stuck, and the sliding direction of the others.

    Args:
        q, dq: state; stuck joints have ``dq_i == 0``.
        tau: (n,) torque applied by the actuators (``D u``).
        stuck: (n,) joints at rest on entry.

    Returns:
        ``(stuck, direction)``: the joints that stay stuck and, for the others, the sign
        in which they slide (the sign of their friction torque), 0 where there is none.
    """
    stuck = stuck & (plant.static_coulomb > 0)  # a joint without friction cannot stick
    direction = np.sign(dq)
    direction[stuck] = 0.0
    if not stuck.any():
        return stuck, direction
    if getattr(plant, "decoupled", False):
        hold = _holding_torque(plant, q, dq, tau, stuck, direction)
        release = stuck & (np.abs(hold) > plant.static_coulomb)
        direction[release] = np.sign(hold[release])
        return stuck & ~release, direction
    while stuck.any():
        hold = _holding_torque(plant, q, dq, tau, stuck, direction)
        ratio = np.where(stuck, np.abs(hold) / np.where(stuck, plant.static_coulomb, 1.0), 0.0)
        worst = int(np.argmax(ratio))
        if ratio[worst] <= 1.0:
            break
        stuck[worst] = False
        direction[worst] = np.sign(hold[worst])
    return stuck, direction


def _mode_dynamics(plant: Plant, tau: np.ndarray, stuck: np.ndarray,
                   direction: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``ddq = f(q, dq)`` with the friction modes fixed (stuck joints held at zero acceleration)."""
    drive = tau - plant.coulomb * direction
    viscous = plant.viscous
    if not stuck.any():
        return lambda qs, dqs: plant.free_acceleration(qs, dqs, drive - viscous * dqs)
    free = ~stuck
    if getattr(plant, "decoupled", False):
        return lambda qs, dqs: np.where(free, plant.free_acceleration(qs, dqs, drive - viscous * dqs), 0.0)
    return lambda qs, dqs: _reduced_acceleration(plant.mass_matrix(qs), drive - viscous * dqs - plant.bias(qs, dqs),
                                                 free)


def _rk4(f: Callable[[np.ndarray, np.ndarray], np.ndarray], q: np.ndarray, dq: np.ndarray,
         dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One classical RK4 step of ``(dq, f(q, dq))`` over ``dt`` s."""
    h = 0.5 * dt
    a1 = f(q, dq)
    v2 = dq + h * a1
    a2 = f(q + h * dq, v2)
    v3 = dq + h * a2
    a3 = f(q + h * v2, v3)
    v4 = dq + dt * a3
    a4 = f(q + dt * v3, v4)
    sixth = dt / 6.0
    return q + sixth * (dq + 2.0 * (v2 + v3) + v4), dq + sixth * (a1 + 2.0 * (a2 + a3) + a4)


def _event_margins(plant: Plant, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, stuck: np.ndarray,
                   direction: np.ndarray) -> np.ndarray:
    """(n,) > 0 while the modes hold: ``dq_i sgn`` for sliding joints, ``Fs_i - |hold_i|`` for
    stuck ones; +inf for joints without friction. A sign change is an event."""
    margin = np.full(q.shape, np.inf)
    sliding = (direction != 0) & (plant.static_coulomb > 0)
    margin[sliding] = dq[sliding] * direction[sliding]
    if stuck.any():
        hold = _holding_torque(plant, q, dq, tau, stuck, direction)
        margin[stuck] = plant.static_coulomb[stuck] - np.abs(hold[stuck])
    return margin


def step(plant: Plant, state: PlantState, u: np.ndarray, dt: float) -> PlantState:
    """Advance ``state`` by ``dt`` s under the input ``u`` (input units, held constant).

    Friction events inside the step are located and the step is split there (see the
    module docstring). Returns a new state; ``state`` is not changed.
    """
    tau = plant.input_gain * u
    q, dq, rest = state.q, state.dq, state.stuck.copy()
    has_friction = plant.static_coulomb > 0
    left = float(dt)
    for _ in range(MAX_EVENTS_PER_STEP):
        stuck, direction = friction_modes(plant, q, dq, tau, rest)
        f = _mode_dynamics(plant, tau, stuck, direction)
        q1, dq1 = _rk4(f, q, dq, left)
        if not stuck.any() and not np.any(has_friction & (direction != 0) & (dq1 * direction <= 0)):
            return PlantState(q1, dq1, np.zeros_like(rest))  # the common case: nothing happens
        m1 = _event_margins(plant, q1, dq1, tau, stuck, direction)
        if not np.any(m1 <= 0):
            break  # stuck joints stay held and sliding ones keep their direction: no event
        m0 = _event_margins(plant, q, dq, tau, stuck, direction)
        crossing = (m1 <= 0) & (m0 > 0)
        if not crossing.any():
            break
        # the joint whose margin crosses first (linear estimate), then its crossing refined
        frac = np.full(m0.shape, np.inf)
        frac[crossing] = m0[crossing] / (m0[crossing] - m1[crossing])
        j = int(np.argmin(frac))
        a, b, ga, gb = 0.0, left, m0[j], m1[j]
        qb, dqb = q1, dq1
        side = 0
        for _ in range(_EVENT_ITERATIONS):
            if b - a <= _EVENT_XTOL * dt:
                break
            h = (a * gb - b * ga) / (gb - ga)
            h = min(max(h, a + 1e-3 * (b - a)), b - 1e-3 * (b - a))
            qh, dqh = _rk4(f, q, dq, h)
            gh = _event_margins(plant, qh, dqh, tau, stuck, direction)[j]
            if gh > 0:
                a, ga = h, gh
                if side == 1:
                    gb *= 0.5  # Illinois: keep the stale end from slowing convergence
                side = 1
            else:
                b, gb, qb, dqb = h, gh, qh, dqh
                if side == -1:
                    ga *= 0.5
                side = -1
        # just past the event: a stopping joint is at rest there, a stuck one is overloaded
        q, dq = qb, dqb.copy()
        m = _event_margins(plant, q, dq, tau, stuck, direction)
        stopped = has_friction & (direction != 0) & (m <= 0)
        dq[stopped] = 0.0
        rest = stuck | stopped
        left -= b
        if left <= 0.0:
            return PlantState(q, dq, rest)
    else:
        # too many events in one step: finish it with the modes decided now
        stuck, direction = friction_modes(plant, q, dq, tau, rest)
        q1, dq1 = _rk4(_mode_dynamics(plant, tau, stuck, direction), q, dq, left)
    # a sliding joint whose velocity reached zero comes to rest; the next step decides
    reversed_ = has_friction & (direction != 0) & (dq1 * direction <= 0)
    dq1 = dq1.copy()
    dq1[stuck | reversed_] = 0.0
    return PlantState(q1, dq1, stuck | reversed_)
