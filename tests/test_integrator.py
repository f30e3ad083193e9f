"""The plant integrator: energy balance, convergence as the step halves, and stick-slip."""

from __future__ import annotations

import numpy as np
import pytest

from robot.compact import CompactModel, paper_eq19
from sim.integrator import PlantState, friction_modes, step
from sim.plant import CompactPlant, RigidBodyPlant


def frictionless(arm):
    act = arm.actuators
    return RigidBodyPlant(arm.with_actuators(act.scaled(viscous=0.0, coulomb=0.0)))


def run(plant, q0, dq0, u, dt, duration):
    state = PlantState(np.asarray(q0, float), np.asarray(dq0, float), np.zeros(len(q0), bool))
    for _ in range(int(round(duration / dt))):
        state = step(plant, state, u, dt)
    return state


def test_energy_is_conserved_without_friction_or_input(arm):
    plant = frictionless(arm)
    q0, dq0 = arm.home + [0.3, -0.6, 0.8], np.array([2.0, -4.0, 8.0])
    e0 = plant.energy(q0, dq0)
    state = PlantState(q0.copy(), dq0.copy(), np.zeros(3, bool))
    energies = []
    for _ in range(3000):  # 3 s at 1 ms, a swinging, coupled motion
        state = step(plant, state, np.zeros(3), 1e-3)
        energies.append(plant.energy(state.q, state.dq))
    kinetic0 = 0.5 * dq0 @ plant.mass_matrix(q0) @ dq0
    assert np.max(np.abs(np.array(energies) - e0)) < 1e-7 * kinetic0


def test_results_converge_at_fourth_order_as_the_step_halves(arm):
    plant = frictionless(arm)
    q0, dq0 = arm.home + [0.3, -0.6, 0.8], np.array([2.0, -4.0, 8.0])
    u = np.array([0.5, -0.3, 0.2])
    finals = [run(plant, q0, dq0, u, dt, 1.0).q for dt in (8e-3, 4e-3, 2e-3, 1e-3)]
    errors = [np.linalg.norm(a - b) for a, b in zip(finals[:-1], finals[1:])]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 12) and np.all(ratios < 20), ratios  # 2^4 = 16 for RK4


def test_stick_slip_holds_below_breakaway(arm):
    """Joint 1 (vertical axis, no gravity) pushed at 90 % of its Coulomb friction stays put."""
    plant = RigidBodyPlant(arm)
    F1, D1 = arm.actuators.coulomb[0], arm.actuators.input_gain[0]
    q0 = arm.home.copy()
    # hold joints 2 and 3 against gravity exactly; push joint 1 below breakaway
    u = plant.gravity(q0) / plant.input_gain
    u[0] = 0.9 * F1 / D1
    state = PlantState.at_rest(q0)
    for _ in range(2000):
        state = step(plant, state, u, 1e-3)
    np.testing.assert_array_equal(state.q, q0)
    np.testing.assert_array_equal(state.dq, np.zeros(3))
    assert state.stuck.all()


def test_stick_slip_breaks_away_above_breakaway(arm):
    plant = RigidBodyPlant(arm)
    F1, D1 = arm.actuators.coulomb[0], arm.actuators.input_gain[0]
    q0 = arm.home.copy()
    u = plant.gravity(q0) / plant.input_gain
    u[0] = 1.5 * F1 / D1
    state = PlantState.at_rest(q0)
    state = step(plant, state, u, 1e-3)
    assert state.dq[0] > 0 and not state.stuck[0]
    # joint 1 accelerates with (D u - F) / M11 from rest; joints 2, 3 stay stuck
    M11 = plant.mass_matrix(q0)[0, 0]
    np.testing.assert_allclose(state.dq[0] / 1e-3, (D1 * u[0] - F1) / M11, rtol=2e-2)
    np.testing.assert_array_equal(state.q[1:], q0[1:])


def _joint1_slide(plant, q0, v0, push, t):
    """Joint 1 alone (vertical axis, joints 2 and 3 held): ``M11 dv/dt = D u - F sgn(v) - K v``
    solved in closed form through its stop at ``t_stop``; returns ``(v(t), t_stop, q(t_stop))``."""
    M = plant.mass_matrix(q0)[0, 0]
    D, F, K = plant.input_gain[0], plant.coulomb[0], plant.viscous[0]
    tau = D * push
    v_inf = (tau - F) / K  # where the forward slide would settle (< 0: it stops first)
    T = M / K
    t_stop = T * np.log((v0 - v_inf) / -v_inf)
    q_stop = v_inf * t_stop + (v0 - v_inf) * T * (1.0 - np.exp(-t_stop / T))
    fwd = v_inf + (v0 - v_inf) * np.exp(-np.minimum(t, t_stop) / T)
    if abs(tau) <= plant.static_coulomb[0]:
        back = np.zeros_like(t)
    else:
        back = (tau + F) / K * (1.0 - np.exp(-np.maximum(t - t_stop, 0.0) / T))
    return np.where(t < t_stop, fwd, back), t_stop, q_stop


def test_stick_slip_velocity_reversal_matches_the_closed_form(arm):
    """Moving joint, opposing push below F: it stops and stays; above F: it reverses. The
    stop is located inside the step, so the velocity follows the closed-form solution to
    near RK4 accuracy through the event, at a step that does not divide the stop time."""
    plant = RigidBodyPlant(arm)
    F1, D1 = arm.actuators.coulomb[0], arm.actuators.input_gain[0]
    q0 = arm.home.copy()
    hold = plant.gravity(q0) / plant.input_gain
    dt = 1e-3
    t = dt * np.arange(1, 4001)
    for push, expect in ((-0.5, "sticks"), (-3.0, "reverses")):
        u = hold.copy()
        u[0] = push * F1 / D1
        state = PlantState(q0.copy(), np.array([0.3, 0.0, 0.0]), np.array([False, True, True]))
        v, q1 = [], []
        for _ in t:
            state = step(plant, state, u, dt)
            v.append(state.dq[0])
            q1.append(state.q[0])
        v_exact, t_stop, q_stop = _joint1_slide(plant, q0, 0.3, u[0], t)
        assert 0.05 < t_stop < 3.9 and abs(t_stop / dt - round(t_stop / dt)) > 0.05  # mid-step
        np.testing.assert_allclose(v, v_exact, atol=1e-8)
        if expect == "sticks":
            assert state.stuck[0] and v[-1] == 0.0
            assert abs(q1[-1] - q0[0] - q_stop) < 1e-9
        else:
            assert v[-1] < -0.01 and not state.stuck[0]
        np.testing.assert_array_equal(state.q[1:], q0[1:])


def test_located_events_converge_faster_than_end_of_step_stops(arm):
    """Through repeated reversals (a sinusoidal push), halving the step shrinks the error
    well beyond the factor of 2 a first-order stop rule would give."""
    plant = RigidBodyPlant(arm)
    q0 = arm.home.copy()
    hold = plant.gravity(q0) / plant.input_gain
    F1, D1 = arm.actuators.coulomb[0], arm.actuators.input_gain[0]

    def final(dt):
        state = PlantState.at_rest(q0)
        for k in range(int(round(2.0 / dt))):
            u = hold.copy()
            # the input is held over 16 ms, as the computer does; 4 reversals, some sticking
            tk = np.floor(k * dt / 0.016) * 0.016
            u[0] = 4.0 * F1 / D1 * np.sin(2 * np.pi * tk) + 0.5 * F1 / D1
            state = step(plant, state, u, dt)
        return state.q[0]

    ref = final(1.25e-4)
    errors = [abs(final(dt) - ref) for dt in (4e-3, 2e-3, 1e-3)]
    assert errors[-1] < 1e-8, errors
    assert errors[0] / errors[1] > 4 and errors[1] / errors[2] > 4, errors


def test_coupled_joints_stick_independently(arm):
    """Joint 1 slides while joints 2 and 3 are held by their friction (hold torques within F)."""
    plant = RigidBodyPlant(arm)
    q0 = arm.home.copy()
    u = plant.gravity(q0) / plant.input_gain
    u[0] = 3 * arm.actuators.coulomb[0] / arm.actuators.input_gain[0]
    stuck, direction = friction_modes(plant, q0, np.zeros(3), plant.input_gain * u, np.ones(3, bool))
    assert list(stuck) == [False, True, True] and direction[0] == 1.0


def test_eq19_plant_reaches_the_viscous_steady_state():
    model = paper_eq19()
    plant = CompactPlant(CompactModel(model.joint_names, model.inertia, model.viscous, model.coulomb))
    v = np.array([3.0, -2.0, 5.0])
    state = run(plant, np.zeros(3), np.zeros(3), v, 1e-3, 3.0)
    np.testing.assert_allclose(state.dq, (v - np.sign(v) * model.coulomb) / model.viscous, rtol=1e-6)


def test_eq19_plant_sticks_below_its_coulomb_voltage():
    plant = CompactPlant(paper_eq19())
    state = PlantState.at_rest(np.zeros(3))  # sin(0) = 0: no configuration term at rest here
    v = 0.9 * plant.coulomb
    for _ in range(500):
        state = step(plant, state, v, 1e-3)
    np.testing.assert_array_equal(state.q, np.zeros(3))


def test_eq19_plant_refuses_a_zero_inertia():
    from errors import ConfigError

    with pytest.raises(ConfigError, match="inertia must be > 0"):
        CompactPlant(paper_eq19(joint3_inertia=0.0))
