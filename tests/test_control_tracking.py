"""The arm's analytic kinematics (eq. 22's J) against Pinocchio, the circle, and eq. 22 itself."""

from __future__ import annotations

import numpy as np
import pytest

from control.tracking import ArmKinematics, CircleTask, eq22_input, kinematics_from_robot
from errors import ConfigError

K = np.array([15.5, 15.0, 20.0])


@pytest.fixture(scope="module")
def kin(arm):
    return kinematics_from_robot(arm)


def test_lengths_and_shoulder_come_from_the_urdf(kin):
    assert (kin.l2, kin.l3) == pytest.approx((0.30, 0.20))
    assert kin.shoulder == pytest.approx((0.0, 0.0, 0.78))


def test_position_and_jacobian_match_pinocchio(arm, kin, rng):
    for q in rng.uniform(-1.5, 1.5, size=(50, 3)):
        np.testing.assert_allclose(kin.position(q) + np.array(kin.shoulder), arm.frame_position(q, "tool"),
                                   atol=1e-12)
        np.testing.assert_allclose(kin.jacobian(q), arm.frame_jacobian(q, "tool"), atol=1e-12)


def test_inverse_kinematics_round_trips_on_the_elbow_up_branch(kin):
    task = CircleTask()
    x, _ = task.reference(np.linspace(0, task.period, 40))
    q = kin.inverse(x, +1)
    assert np.all(q[:, 2] > 0)
    np.testing.assert_allclose(kin.position(q), x, atol=1e-12)
    np.testing.assert_allclose(q[0], kin.inverse(np.array([0.30, 0.10, 0.05])), atol=1e-12)


def test_unreachable_point_is_a_clear_error(kin):
    with pytest.raises(ConfigError, match="out of reach"):
        kin.inverse(np.array([0.6, 0.0, 0.0]))


def test_circle_starts_at_the_top_and_joint_velocities_follow_it(kin):
    task = CircleTask()
    x0, xd0 = task.reference(0.0)
    np.testing.assert_allclose(x0, [0.30, 0.10, 0.05])
    np.testing.assert_allclose(xd0, [0.05 * 0.2, 0.0, 0.0])
    assert task.samples(0.016) == 1963
    t = np.linspace(0, 5, 200)
    q, dq = task.joint_reference(kin, t)
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[5:-5], dq[5:-5], atol=1e-5)


def test_eq22_makes_the_model_follow_phidot_equal_U_phi(kin, rng):
    """On the model K thd = u: xdot = J K^-1 u = U phi + xdot_d (PAPER_NOTES section 4)."""
    task = CircleTask()
    for t in (0.0, 3.0, 17.0):
        x_d, xdot_d = task.reference(t)
        q = kin.inverse(x_d) + rng.normal(0, 0.01, 3)
        U = -0.8
        u = eq22_input(kin, K, U, x_d, xdot_d, q)
        xdot = kin.jacobian(q) @ (u / K)
        np.testing.assert_allclose(xdot, U * (kin.position(q) - x_d) + xdot_d, atol=1e-12)


def test_a_robot_of_another_structure_is_refused():
    from robot import load_robot

    with pytest.raises(ConfigError, match="paper's 3-DOF arm"):
        kinematics_from_robot(load_robot("example:ur5"))


def test_kinematics_dict_round_trip():
    kin = ArmKinematics(0.31, 0.19, (0.0, 0.0, 0.8))
    assert ArmKinematics.from_dict(kin.to_dict()) == kin
    task = CircleTask((0.3, 0.1, 0.0), 0.04, 0.3)
    assert CircleTask.from_dict(task.to_dict()) == task
