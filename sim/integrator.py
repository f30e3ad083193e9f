"""Time stepping of a plant with Coulomb friction that truly sticks.

A smooth ``tanh`` friction never holds a joint still: it creeps under any torque. Here a
joint at rest stays at rest while the torque needed to hold it, ``|lambda_i| <= Fs_i``
(breakaway friction), and breaks away in the direction of ``lambda_i`` otherwise (the
"switch" model of Karnopp, extended to coupled joints by holding all stuck joints at
zero acceleration and releasing the most overloaded one until the rest hold).

Within one step the friction modes are fixed and the smooth dynamics are integrated with
classical RK4 (4th order). A sliding joint whose velocity changes sign during a step is
brought to rest at the step's end, and the next step decides whether it sticks or
reverses; this costs at most one step of lag at such an event (first-order there),
which is why the physics step is small (1 ms default) beside the 16 ms sample period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.plant import Plant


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
        # diagonal inertia: holding one joint does not load the others, so each stuck joint
        # needs exactly its own net torque, and the release test is per joint
        hold = tau - plant.bias(q, dq) - plant.viscous * dq
        release = stuck & (np.abs(hold) > plant.static_coulomb)
        direction[release] = np.sign(hold[release])
        return stuck & ~release, direction
    M = plant.mass_matrix(q)
    base = tau - plant.bias(q, dq) - plant.viscous * dq
    while stuck.any():
        rhs = base - plant.coulomb * direction
        free = ~stuck
        ddq = _reduced_acceleration(M, rhs, free)
        hold = rhs - M @ ddq  # friction torque needed on the stuck joints (zero on free ones)
        ratio = np.where(stuck, np.abs(hold) / np.where(stuck, plant.static_coulomb, 1.0), 0.0)
        worst = int(np.argmax(ratio))
        if ratio[worst] <= 1.0:
            break
        stuck[worst] = False
        direction[worst] = np.sign(hold[worst])
    return stuck, direction


def step(plant: Plant, state: PlantState, u: np.ndarray, dt: float) -> PlantState:
    """Advance ``state`` by ``dt`` s under the input ``u`` (input units, held constant).

    Returns a new state; ``state`` is not changed.
    """
    tau = plant.input_gain * u
    stuck, direction = friction_modes(plant, state.q, state.dq, tau, state.stuck.copy())
    q = state.q
    drive = tau - plant.coulomb * direction  # fixed over the step: the modes are
    viscous = plant.viscous
    if stuck.any():
        dq = np.where(stuck, 0.0, state.dq)
        free = ~stuck
        if getattr(plant, "decoupled", False):
            def f(qs: np.ndarray, dqs: np.ndarray) -> np.ndarray:
                return np.where(free, plant.free_acceleration(qs, dqs, drive - viscous * dqs), 0.0)
        else:
            def f(qs: np.ndarray, dqs: np.ndarray) -> np.ndarray:
                return _reduced_acceleration(plant.mass_matrix(qs), drive - viscous * dqs - plant.bias(qs, dqs),
                                             free)
    else:
        dq = state.dq

        def f(qs: np.ndarray, dqs: np.ndarray) -> np.ndarray:
            return plant.free_acceleration(qs, dqs, drive - viscous * dqs)

    # classical RK4 on (q, dq) with the modes fixed
    h = 0.5 * dt
    a1 = f(q, dq)
    v2 = dq + h * a1
    a2 = f(q + h * dq, v2)
    v3 = dq + h * a2
    a3 = f(q + h * v2, v3)
    v4 = dq + dt * a3
    a4 = f(q + dt * v3, v4)
    sixth = dt / 6.0
    q_new = q + sixth * (dq + 2.0 * (v2 + v3) + v4)
    dq_new = dq + sixth * (a1 + 2.0 * (a2 + a3) + a4)

    # a sliding joint whose velocity reached zero comes to rest; the next step decides
    has_friction = plant.static_coulomb > 0
    reversed_ = has_friction & (direction != 0) & (dq_new * direction <= 0)
    dq_new[stuck | reversed_] = 0.0
    return PlantState(q_new, dq_new, stuck | reversed_)
