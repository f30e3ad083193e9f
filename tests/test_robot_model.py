"""The robot model against independent truth: the paper's kinematics, finite differences,
a second dynamics algorithm, and the regressor identity."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from errors import ConfigError, FrameNotFound, URDFError
from robot import load_robot
from robot.compact import PAPER_EQ20_K

L1, L2, L3 = 0.78, 0.30, 0.20


def paper_fk(q: np.ndarray) -> np.ndarray:
    """PAPER_NOTES section 3, in world coordinates (Z plus the column height l1)."""
    t1, t2, t3 = q
    p = L2 * np.sin(t2) + L3 * np.sin(t2 + t3)
    z = L2 * np.cos(t2) + L3 * np.cos(t2 + t3)
    return np.array([p * np.cos(t1), p * np.sin(t1), L1 + z])


def paper_jacobian(q: np.ndarray) -> np.ndarray:
    t1, t2, t3 = q
    p = L2 * np.sin(t2) + L3 * np.sin(t2 + t3)
    z = L2 * np.cos(t2) + L3 * np.cos(t2 + t3)
    c23, s23 = np.cos(t2 + t3), np.sin(t2 + t3)
    return np.array([[-p * np.sin(t1), z * np.cos(t1), L3 * c23 * np.cos(t1)],
                     [p * np.cos(t1), z * np.sin(t1), L3 * c23 * np.sin(t1)],
                     [0.0, -p, -L3 * s23]])


def random_q(arm, rng, count):
    return rng.uniform(arm.lower_limits, arm.upper_limits, size=(count, arm.n))


def test_tool_position_equals_paper_kinematics(arm, rng):
    for q in random_q(arm, rng, 200):
        np.testing.assert_allclose(arm.frame_position(q, "tool"), paper_fk(q), atol=1e-10, rtol=0)


def test_zero_angles_point_the_arm_straight_up(arm):
    np.testing.assert_allclose(arm.frame_position(np.zeros(3)), [0, 0, L1 + L2 + L3], atol=1e-12)


def test_tool_jacobian_equals_paper_formula_and_finite_differences(arm, rng):
    h = 1e-6
    for q in random_q(arm, rng, 150):
        J = arm.frame_jacobian(q, "tool")
        np.testing.assert_allclose(J, paper_jacobian(q), atol=1e-10, rtol=0)
        fd = np.column_stack([(arm.frame_position(q + h * e) - arm.frame_position(q - h * e)) / (2 * h)
                              for e in np.eye(3)])
        np.testing.assert_allclose(J, fd, atol=1e-8, rtol=0)


def test_mass_matrix_is_symmetric_positive_definite(arm, rng):
    for q in random_q(arm, rng, 100):
        M = arm.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        np.testing.assert_allclose(arm.mass_matrix(q, armature=False), M - np.diag(arm.actuators.armature))


def test_aba_agrees_with_crba_and_rnea(arm, rng):
    for q in random_q(arm, rng, 100):
        dq, tau = rng.normal(size=3), rng.normal(size=3)
        ddq = arm.forward_dynamics(q, dq, tau)
        bias = arm.coriolis(q, dq) + arm.gravity(q)
        np.testing.assert_allclose(ddq, np.linalg.solve(arm.mass_matrix(q), tau - bias), atol=1e-10)
        np.testing.assert_allclose(arm.inverse_dynamics(q, dq, ddq), tau, atol=1e-10)


def test_regressor_times_urdf_parameters_equals_rnea(arm, rng):
    theta = arm.inertial_parameters()
    assert theta.shape == (30,)
    for q in random_q(arm, rng, 100):
        dq, ddq = rng.normal(size=3), rng.normal(size=3)
        Y = arm.torque_regressor(q, dq, ddq)
        expected = arm.inverse_dynamics(q, dq, ddq) - arm.actuators.armature * ddq
        np.testing.assert_allclose(Y @ theta, expected, atol=1e-10)


def test_gravity_is_the_static_torque(arm, rng):
    for q in random_q(arm, rng, 20):
        np.testing.assert_allclose(arm.gravity(q), arm.inverse_dynamics(q, np.zeros(3), np.zeros(3)), atol=1e-12)


def test_arm_matches_eq19_in_voltage_units_near_the_circle(arm):
    """(Jo + M)/D about 3.0, 2.5, 0.2; K/D about 15.5, 15.5, 20; F/D about 0.2, 0.08, 0.35."""
    from scipy.optimize import least_squares

    act = arm.actuators
    centre = np.array([0.30, 0.10, L1 + 0.0])
    for phase in np.linspace(0, 2 * np.pi, 9):
        target = centre + 0.05 * np.array([np.sin(phase), 0.0, np.cos(phase)])
        q = least_squares(lambda q: arm.frame_position(q) - target, arm.home).x
        assert q[2] > 0  # the elbow branch of PAPER_NOTES section 5
        ratio = np.diag(arm.mass_matrix(q)) / act.input_gain
        np.testing.assert_allclose(ratio, [3.0, 2.5, 0.2], rtol=0.12)
    np.testing.assert_allclose(act.viscous / act.input_gain, [15.5, 15.5, 20.0], rtol=1e-9)
    np.testing.assert_allclose(act.coulomb / act.input_gain, [0.2, 0.08, 0.35], rtol=1e-9)
    assert np.all(np.abs(act.viscous / act.input_gain - PAPER_EQ20_K) <= 0.5)


def test_unknown_frame_names_the_frames_that_exist(arm):
    with pytest.raises(FrameNotFound, match="no frame named 'pen'.*'tool'"):
        arm.frame_position(np.zeros(3), "pen")


def test_missing_file_is_named(tmp_path):
    with pytest.raises(URDFError, match="nope.urdf: no such URDF file"):
        load_robot(tmp_path / "nope.urdf")


def test_bad_xml_is_reported_with_its_position(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(URDFError, match="bad.urdf: not valid XML.*line 1"):
        load_robot(bad)


def test_no_actuated_joint_is_refused(tmp_path):
    urdf = tmp_path / "fixed.urdf"
    urdf.write_text("""<robot name="fixed"><link name="a"/><link name="b"/>
      <joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>""")
    with pytest.raises(URDFError, match="no actuated joint"):
        load_robot(urdf)


def test_unresolved_mesh_is_named_with_its_link(tmp_path):
    urdf = tmp_path / "mesh.urdf"
    urdf.write_text("""<robot name="m"><link name="a"/>
      <link name="b"><visual><geometry><mesh filename="package://nowhere/meshes/b.stl"/></geometry></visual></link>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
      <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""")
    with pytest.raises(URDFError, match="mesh 'package://nowhere/meshes/b.stl' of link 'b' not found"):
        load_robot(urdf)


def test_bad_actuator_file_names_the_joint(tmp_path):
    src = Path(__file__).resolve().parent.parent / "urdf"
    shutil.copy(src / "dd_arm.urdf", tmp_path / "dd_arm.urdf")
    doc = json.loads((src / "dd_arm.actuators.json").read_text())
    doc["joints"]["joint2"]["input_gain"] = -1.0
    (tmp_path / "dd_arm.actuators.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="joint 'joint2' has input_gain = -1.0"):
        load_robot(tmp_path / "dd_arm.urdf")
    del doc["joints"]["joint3"]
    (tmp_path / "dd_arm.actuators.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="joint3"):
        load_robot(tmp_path / "dd_arm.urdf")


def test_without_actuator_file_the_robot_is_torque_driven(tmp_path):
    shutil.copy(Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf", tmp_path / "arm.urdf")
    robot = load_robot(tmp_path / "arm.urdf")
    assert robot.actuators.input_kind == "torque"
    np.testing.assert_array_equal(robot.actuators.input_gain, np.ones(3))
    np.testing.assert_array_equal(robot.model.armature, np.zeros(3))
    np.testing.assert_allclose(robot.actuators.viscous, [3.1, 3.1, 2.0])  # from <dynamics damping>


@pytest.mark.parametrize("name, n, frame", [("ur5", 6, "tool0"), ("panda", 9, "panda_hand_tcp")])
def test_example_robot_data_arms_load_with_meshes(name, n, frame, rng):
    robot = load_robot(f"example:{name}")
    assert robot.n == n and robot.model.existFrame(frame)
    q = random_q(robot, rng, 1)[0]
    h = 1e-6
    J = robot.frame_jacobian(q, frame)
    fd = np.column_stack([(robot.frame_position(q + h * e, frame) - robot.frame_position(q - h * e, frame)) / (2 * h)
                          for e in np.eye(n)])
    np.testing.assert_allclose(J, fd, atol=1e-7)
    Y = robot.torque_regressor(q, rng.normal(size=n), rng.normal(size=n))
    assert Y.shape == (n, 10 * n)


def test_payload_adds_its_weight_to_gravity(arm):
    q = arm.home
    heavy = arm.with_payload(0.5)
    # a point mass at the tool: extra gravity torque = -J^T m g (world z up)
    extra = arm.frame_jacobian(q).T @ np.array([0, 0, 0.5 * 9.81])
    np.testing.assert_allclose(heavy.gravity(q) - arm.gravity(q), extra, atol=1e-9)
