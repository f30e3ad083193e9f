"""Excitation design: the optimised trajectory keeps every limit, beats its random start,
round-trips through its file, plays in ``simulate``, and bad requests say what is wrong."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from errors import ConfigError, OutputExistsError
from ident.base_parameters import base_parameters
from ident.excitation_design import (_Information, _Input, _Layout, _column_scale, design_excitation)
from ident.regressor import parameter_vector, regressor, regressor_layout
from robot import load_robot
from sim.excitation import FourierTrajectory, TrajectoryLimits, feedforward_input, fit_to_limits, \
    random_fourier_trajectory
from sim.plant import RigidBodyPlant
from sim.simulate import SimulateRequest, simulate

DD_ARM = Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf"
#: a small, quick design of the paper's arm (the defaults take a few seconds more)
QUICK = dict(harmonics=4, period=4.0, starts=2, seed=0, max_iter=60)


@pytest.fixture(scope="module")
def designed(arm):
    return design_excitation(arm, criterion="cond", acceleration_limit=3.0, **QUICK)


def fine_samples(traj: FourierTrajectory, periods: float = 2.0, per_second: int = 2000):
    t = np.linspace(0.0, traj.ramp + periods * 2 * np.pi / traj.base_frequency, int(per_second * periods * 4))
    return t, *traj.sample(t)


def base_condition(robot, traj: FourierTrajectory, samples: int = 400) -> float:
    """Condition number of the (unscaled) base regressor over one steady period."""
    layout = regressor_layout(robot)
    base = base_parameters(robot, layout)
    period = 2 * np.pi / traj.base_frequency
    t = traj.ramp + np.arange(samples) * period / samples
    W = regressor(robot, layout, *traj.sample(t))[..., base.independent].reshape(-1, base.r)
    s = np.linalg.svd(W, compute_uv=False)
    return float(s[0] / s[-1])


def test_the_design_keeps_every_limit_on_a_fine_grid(arm, designed):
    traj, report = designed
    _, q, dq, ddq = fine_samples(traj)
    margin = 0.05
    assert np.all(q >= arm.lower_limits + margin - 1e-9) and np.all(q <= arm.upper_limits - margin + 1e-9)
    assert np.all(np.abs(dq) <= 0.9 * arm.velocity_limits + 1e-9)
    assert np.all(np.abs(ddq) <= 3.0 + 1e-6)
    u = feedforward_input(RigidBodyPlant(arm), q[::4], dq[::4], ddq[::4])
    assert np.all(np.abs(u) <= 0.85 * arm.actuators.input_limit + 1e-6)
    assert traj.q0.shape == (3,) and np.all(np.ptp(q, axis=0) > 0.05)


def test_the_design_beats_its_random_start(arm, designed):
    traj, report = designed
    assert report.condition < 0.5 * report.start_condition
    for start in report.starts:
        assert start.value <= start.start_value and start.condition < start.start_condition
    # independently of the design's own bookkeeping: the unscaled base regressor of the
    # result against the same random start scaled into the limits by sim.excitation
    raw = random_fourier_trajectory(arm.home, QUICK["harmonics"], QUICK["period"], seed=QUICK["seed"])
    limits = TrajectoryLimits(arm.lower_limits + 0.05, arm.upper_limits - 0.05, arm.velocity_limits,
                              arm.actuators.input_limit)
    start = fit_to_limits(raw, RigidBodyPlant(arm), limits, duration=2 * QUICK["period"], margin=0.85)
    assert base_condition(arm, traj) < 0.5 * base_condition(arm, start)


def test_dopt_criterion_runs_and_keeps_the_limits(arm):
    traj, report = design_excitation(arm, criterion="dopt", harmonics=3, period=5.0, starts=1, max_iter=40,
                                     free_centre=False)
    np.testing.assert_array_equal(traj.q0, arm.home)     # the centre was held
    assert report.value < report.starts[0].start_value
    _, q, dq, ddq = fine_samples(traj)
    assert np.all(np.abs(dq) <= 0.9 * arm.velocity_limits + 1e-9)
    u = feedforward_input(RigidBodyPlant(arm), q[::4], dq[::4], ddq[::4])
    assert np.all(np.abs(u) <= 0.85 * arm.actuators.input_limit + 1e-6)
    # D-optimality grows with the amplitude, so the design uses the input it is allowed
    assert report.input_usage.max() > 0.95 * 0.85


@pytest.mark.parametrize("criterion", ["cond", "dopt"])
def test_gradients_of_the_callbacks_match_finite_differences(arm, criterion):
    L, T = 3, 4.0
    xl = _Layout(arm.n, L, 2 * np.pi / T, 1.0, arm.home, free_centre=True)
    maps = xl.maps(np.arange(40) * T / 40, 0.0)
    layout = regressor_layout(arm)
    base = base_parameters(arm, layout)
    scale = _column_scale(arm, layout, base, base.of(parameter_vector(arm, layout)))
    info = _Information(arm, layout, base, maps, np.ones(arm.n), scale, criterion)
    x = xl.pack(random_fourier_trajectory(arm.home, L, T, seed=5).scaled(0.3))
    h = 1e-6
    fd = np.array([(info.value(x + h * e) - info.value(x - h * e)) / (2 * h) for e in np.eye(xl.nx)])
    np.testing.assert_allclose(info.gradient(x), fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())
    inp = _Input(arm, maps, np.ones(arm.n))
    fd = np.array([(inp.value(x + h * e) - inp.value(x - h * e)) / (2 * h) for e in np.eye(xl.nx)]).T
    np.testing.assert_allclose(inp.jacobian(x), fd, atol=1e-6 * np.abs(fd).max())


def excite(*argv: str) -> int:
    from cli import excite as cli_excite

    parser = argparse.ArgumentParser()
    cli_excite.register(parser.add_subparsers())
    args = parser.parse_args(["excite", *argv])
    return args.func(args)


def test_the_file_round_trips_and_simulate_plays_it(tmp_path, capsys):
    path = tmp_path / "traj.json"
    assert excite("--urdf", str(DD_ARM), "-o", str(path), "--harmonics", "3", "--period", "4",
                  "--starts", "1", "--seed", "2") == 0
    out = capsys.readouterr().out
    for word in ("criterion dopt", "condition number", "peak velocity", "peak input", "position range"):
        assert word in out
    doc = json.loads(path.read_text())
    assert doc["schema"] == "fourier-trajectory/1" and doc["design"]["criterion"] == "dopt"
    traj = FourierTrajectory.load(path)
    again = FourierTrajectory.from_dict(json.loads(json.dumps(traj.to_dict())))
    for name in ("q0", "a", "b"):
        np.testing.assert_array_equal(getattr(traj, name), getattr(again, name))
    assert traj.base_frequency == again.base_frequency and traj.ramp == again.ramp

    log, result = simulate(SimulateRequest(urdf=str(DD_ARM), duration=6.0, rate=62.5, noise=True,
                                           velocity=False, trajectory=str(path)))
    q_ref, _, _ = traj.sample(log.t)
    np.testing.assert_allclose(np.column_stack([log.extra[f"q_ref{i + 1}"] for i in range(3)]), q_ref)
    assert log.metadata["trajectory"]["a"] == doc["a"]
    assert not result.diverged
    assert np.max(np.abs(result.q - q_ref)) < 0.05          # the tracker follows it
    arm = load_robot(DD_ARM)
    assert np.all(result.q >= arm.lower_limits) and np.all(result.q <= arm.upper_limits)
    # an existing file is kept without --force, replaced with it
    with pytest.raises(OutputExistsError):
        excite("--urdf", str(DD_ARM), "-o", str(path), "--harmonics", "2", "--starts", "1")
    assert excite("--urdf", str(DD_ARM), "-o", str(path), "--harmonics", "2", "--period", "4", "--starts", "1",
                  "--force") == 0
    assert FourierTrajectory.load(path).a.shape == (3, 2)


def test_usable_for_the_ur5():
    ur5 = load_robot("example:ur5")
    traj, report = design_excitation(ur5, harmonics=2, period=6.0, starts=1, max_iter=15)
    assert traj.n == 6 and report.value < report.starts[0].start_value
    _, q, dq, ddq = fine_samples(traj, periods=1.0, per_second=200)
    assert np.all(q >= ur5.lower_limits) and np.all(q <= ur5.upper_limits)
    assert np.all(np.abs(dq) <= ur5.velocity_limits)
    u = feedforward_input(RigidBodyPlant(ur5), q[::4], dq[::4], ddq[::4])
    assert np.all(np.abs(u) <= 0.85 * ur5.actuators.input_limit + 1e-6)


@pytest.mark.parametrize("kwargs, message", [
    (dict(period=0.05), "period 0.05 s is too short for the limits"),
    (dict(q0=[0.3, 2.5, 0.0]), "centre q0[1] = 2.5 rad of joint2 is outside its limits"),
    (dict(q0=[0.3, 2.07, 0.0]), "outside its limits [-2.094, 2.094] rad less the 0.05 rad margin"),
    (dict(q0=[0.0, 0.0]), "centre q0 has shape (2,)"),
    (dict(criterion="aopt"), "criterion 'aopt'"),
    (dict(harmonics=0), "harmonics = 0"),
    (dict(period=-1.0), "period = -1.0 s must be > 0"),
    (dict(position_margin=2.5), "position margin 2.5 rad leaves no room"),
    (dict(input_fraction=0.003), "Coulomb friction"),
])
def test_bad_requests_are_refused_clearly(arm, kwargs, message):
    with pytest.raises(ConfigError) as err:
        design_excitation(arm, **{"starts": 1, "max_iter": 5, **kwargs})
    assert message in str(err.value)


def test_bad_requests_through_the_command_line(tmp_path):
    path = tmp_path / "traj.json"
    with pytest.raises(ConfigError, match="too short for the limits"):
        excite("--urdf", str(DD_ARM), "-o", str(path), "--period", "0.05")
    assert not path.exists()
