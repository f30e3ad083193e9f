"""The sampled loop (zero-order hold, delay, saturation, sensors, eq. 16) and `simulate`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from errors import ConfigError
from sim.excitation import FourierTrajectory, random_fourier_trajectory
from sim.loop import LoopConfig, Potentiometer, run_loop
from sim.plant import RigidBodyPlant
from sim.simulate import SimulateRequest, simulate


@dataclass
class Recorder:
    """A controller that outputs a known sequence and records what it saw."""

    outputs: np.ndarray
    seen: list | None = None

    def reset(self, q0):
        self.seen = []

    def step(self, k, t, q_meas):
        self.seen.append((t, q_meas.copy()))
        return self.outputs[k]


def test_input_is_held_over_the_sample_period(arm):
    plant = RigidBodyPlant(arm)
    N = 20
    outputs = np.random.default_rng(1).normal(size=(N, 3)) * 0.5
    config = LoopConfig(sample_period=0.016, gravity_compensation=0.0, saturate=False)
    res = run_loop(plant, Recorder(outputs), arm.home, (N - 1) * 0.016, config)
    np.testing.assert_array_equal(res.u, outputs)
    np.testing.assert_allclose(np.diff(res.t), 0.016)
    assert config.substeps == 16


def test_one_sample_delay_shifts_the_input(arm):
    plant = RigidBodyPlant(arm)
    outputs = np.arange(30.0).reshape(10, 3) * 0.01
    config = LoopConfig(sample_period=0.01, delay_samples=1, gravity_compensation=0.0, saturate=False)
    res = run_loop(plant, Recorder(outputs), arm.home, 0.09, config)
    np.testing.assert_array_equal(res.u[0], np.zeros(3))
    np.testing.assert_array_equal(res.u[1:], outputs[:-1])


def test_saturation_clips_at_the_input_limit(arm):
    plant = RigidBodyPlant(arm)
    outputs = np.full((10, 3), 50.0)
    res = run_loop(plant, Recorder(outputs), arm.home, 0.09, LoopConfig(sample_period=0.01, gravity_compensation=0))
    np.testing.assert_array_equal(res.u, np.full((10, 3), 10.0))
    assert res.saturated.all()


def test_exact_gravity_cancellation_holds_the_arm_and_none_lets_it_fall(arm):
    plant = RigidBodyPlant(arm)
    zero = np.zeros((63, 3))
    held = run_loop(plant, Recorder(zero), arm.home, 1.0, LoopConfig(gravity_compensation=1.0))
    np.testing.assert_array_equal(held.q[-1], arm.home)
    fell = run_loop(plant, Recorder(zero), arm.home, 1.0, LoopConfig(gravity_compensation=0.0))
    assert np.abs(fell.q[-1] - arm.home).max() > 1e-3


def test_potentiometer_quantises_and_adds_noise(rng):
    sensor = Potentiometer(resolution=1e-3, noise_std=2e-3)
    q = np.full((20000, 1), 0.12345)
    y = sensor.measure(q, rng)
    np.testing.assert_allclose(y / 1e-3, np.round(y / 1e-3), atol=1e-9)
    assert abs(y.mean() - 0.12345) < 1e-4
    assert 1.8e-3 < y.std() < 2.2e-3


def test_controller_sees_measured_not_true_angles(arm, rng):
    plant = RigidBodyPlant(arm)
    rec = Recorder(np.zeros((50, 3)))
    res = run_loop(plant, rec, arm.home, 49 * 0.016, LoopConfig(sensor=Potentiometer(1e-3, 0.0)), rng)
    seen = np.array([q for _, q in rec.seen])
    np.testing.assert_array_equal(seen, res.q_meas)
    assert np.abs(seen - res.q).max() <= 0.5e-3 + 1e-12


def test_fourier_trajectory_starts_at_rest_and_derivatives_match_finite_differences():
    traj = random_fourier_trajectory(np.array([0.1, 0.5, 1.0]), harmonics=4, period=5.0, seed=3, ramp=1.0)
    q, dq, ddq = traj.sample(np.array([0.0]))
    np.testing.assert_allclose(q[0], traj.q0, atol=1e-14)
    np.testing.assert_allclose(dq[0], 0, atol=1e-14)
    t = np.linspace(0.1, 9.0, 300)
    h = 1e-6
    qp, dqp, _ = traj.sample(t + h)
    qm, dqm, _ = traj.sample(t - h)
    _, dq, ddq = traj.sample(t)
    np.testing.assert_allclose((qp - qm) / (2 * h), dq, atol=1e-7)
    np.testing.assert_allclose((dqp - dqm) / (2 * h), ddq, atol=1e-6)
    again = FourierTrajectory.from_dict(traj.to_dict())
    np.testing.assert_array_equal(again.sample(t)[0], traj.sample(t)[0])


@pytest.mark.parametrize("rate, noise", [(1000.0, False), (62.5, True)])
def test_simulate_tracks_an_exciting_trajectory_within_limits(arm, rate, noise):
    log, res = simulate(SimulateRequest(duration=8.0, rate=rate, noise=noise, seed=2))
    assert not res.diverged
    assert log.input_kind == "voltage" and log.metadata["input_hold"] == "zoh"
    assert np.all(res.q >= arm.lower_limits) and np.all(res.q <= arm.upper_limits)
    assert np.all(np.abs(log.input) <= arm.actuators.input_limit + 1e-12)
    q_ref = np.column_stack([log.extra[f"q_ref{i + 1}"] for i in range(3)])
    assert np.sqrt(np.mean((res.q - q_ref) ** 2)) < 5e-3
    assert np.ptp(res.q, axis=0).min() > 0.1  # it really excites every joint
    truth = log.metadata["truth"]
    np.testing.assert_allclose(truth["inertial_parameters"], arm.inertial_parameters())
    if noise:
        assert not np.array_equal(log.q, res.q)


def test_simulate_is_reproducible_with_a_seed():
    a, _ = simulate(SimulateRequest(duration=1.0, rate=100.0, noise=True, seed=7))
    b, _ = simulate(SimulateRequest(duration=1.0, rate=100.0, noise=True, seed=7))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.input, b.input)


def test_simulate_eq19_plant():
    log, res = simulate(SimulateRequest(plant="eq19", duration=5.0, rate=62.5, seed=1))
    assert not res.diverged and log.metadata["truth"]["plant"] == "eq19"
    assert log.metadata["loop"]["gravity_compensation"] == 0.0


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_third_party_arms_simulate(name):
    log, res = simulate(SimulateRequest(urdf=f"example:{name}", duration=2.0, rate=250.0, seed=0))
    assert not res.diverged and log.input_kind == "torque"
    assert np.all(np.isfinite(log.q)) and np.ptp(res.q, axis=0).max() > 0.01


def test_bad_requests_are_refused():
    with pytest.raises(ConfigError, match="rate"):
        simulate(SimulateRequest(rate=0.0))
    with pytest.raises(ConfigError, match="eq. 19 plant is the paper's 3-joint arm"):
        simulate(SimulateRequest(urdf="example:ur5", plant="eq19"))
