"""The identified URDF: loading it back gives the identified model (parameters, M(q), g(q),
actuators), merged fixed links are not counted twice, meshes still resolve, and nothing is
written when the input is refused."""

from __future__ import annotations

import json
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from errors import ConfigError, OutputExistsError
from ident.inertial_parameters import dynamic_to_log_cholesky, log_cholesky_to_dynamic
from ident.urdf_export import write_identified_urdf
from robot import RobotModel, load_robot
from robot.actuators import actuators_path_for

DD_ARM = Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf"
SPECS = {"dd_arm": str(DD_ARM), "ur5": "example:ur5", "panda": "example:panda"}


@pytest.fixture(scope="module")
def robots() -> dict[str, RobotModel]:
    return {name: load_robot(spec) for name, spec in SPECS.items()}


def identified_theta(robot: RobotModel, rng: np.random.Generator, spread: float = 0.2) -> np.ndarray:
    """A consistent theta unlike the nominal one: nominal log-Cholesky parameters plus noise."""
    phi = dynamic_to_log_cholesky(robot.inertial_parameters())
    return log_cholesky_to_dynamic(phi + spread * rng.normal(size=phi.size))


def with_parameters(robot: RobotModel, theta: np.ndarray) -> RobotModel:
    """The reference: ``robot`` with its Pinocchio inertias replaced by ``theta``."""
    out = robot.copy()
    for j in range(1, out.model.njoints):
        out.model.inertias[j] = pin.Inertia.FromDynamicParameters(theta[10 * (j - 1):10 * j])
    out.data = out.model.createData()
    return out


def reload(robot: RobotModel, path: Path) -> RobotModel:
    return load_robot(path, package_dirs=robot.package_dirs)


def inertial_of(path: Path, link: str) -> ET.Element | None:
    return ET.parse(path).getroot().find(f"link[@name='{link}']/inertial")


@pytest.mark.parametrize("name", list(SPECS))
def test_exported_urdf_loads_back_to_the_identified_parameters_and_dynamics(robots, name, rng, tmp_path):
    robot = robots[name]
    theta = identified_theta(robot, rng)
    out = write_identified_urdf(robot, theta, tmp_path / f"{name}_identified.urdf")
    back = reload(robot, out)
    assert back.joint_names == robot.joint_names
    np.testing.assert_allclose(back.inertial_parameters(), theta, rtol=0, atol=1e-9)
    reference = with_parameters(robot, theta)
    for q in rng.uniform(robot.lower_limits, robot.upper_limits, size=(50, robot.n)):
        np.testing.assert_allclose(back.mass_matrix(q), reference.mass_matrix(q), rtol=0, atol=1e-9)
        np.testing.assert_allclose(back.gravity(q), reference.gravity(q), rtol=0, atol=1e-9)
        np.testing.assert_allclose(back.frame_position(q, back.default_tool_frame()),
                                   robot.frame_position(q, robot.default_tool_frame()), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name,merged,body", [
    ("ur5", ["ee_link", "tool0"], "wrist_3_link"),
    ("panda", ["panda_link8", "panda_hand", "panda_hand_tcp"], "panda_link7"),
])
def test_links_merged_through_fixed_joints_lose_their_inertial(robots, name, merged, body, rng, tmp_path):
    robot = robots[name]
    out = write_identified_urdf(robot, identified_theta(robot, rng), tmp_path / "out.urdf")
    for link in merged:
        assert inertial_of(out, link) is None, link
    assert inertial_of(out, body) is not None
    assert f"inertial identified as part of link '{body}'" in out.read_text(encoding="utf-8")


def test_the_nominal_panda_exports_unchanged_although_its_hand_is_a_separate_link(robots, tmp_path):
    """The hand's 0.73 kg sits inside panda_link7's body: exported once, not twice."""
    robot = robots["panda"]
    out = write_identified_urdf(robot, robot.inertial_parameters(), tmp_path / "panda.urdf")
    np.testing.assert_allclose(reload(robot, out).inertial_parameters(), robot.inertial_parameters(),
                               rtol=0, atol=1e-12)
    assert float(inertial_of(out, "panda_link7").find("mass").get("value")) == pytest.approx(0.735522 + 0.73)


def test_links_fixed_to_the_world_keep_their_inertial(robots, rng, tmp_path):
    robot = robots["ur5"]
    out = write_identified_urdf(robot, identified_theta(robot, rng), tmp_path / "ur5.urdf")
    src = inertial_of(robot.urdf_path, "base_link")
    new = inertial_of(out, "base_link")
    assert ET.tostring(new) == ET.tostring(src)


def test_written_inertial_is_mass_com_and_inertia_about_the_com_in_the_link_frame(arm, tmp_path):
    theta = arm.inertial_parameters().copy()
    theta[10:20] = pin.Inertia(3.0, np.array([0.01, -0.02, 0.1]),
                               np.array([[0.05, 0.001, 0.002], [0.001, 0.06, -0.003], [0.002, -0.003, 0.02]])
                               ).toDynamicParameters()
    out = write_identified_urdf(arm, theta, tmp_path / "arm.urdf")
    inertial = inertial_of(out, "link2")
    assert inertial.find("origin").get("rpy") == "0 0 0"
    np.testing.assert_allclose([float(x) for x in inertial.find("origin").get("xyz").split()], [0.01, -0.02, 0.1],
                               atol=1e-13)
    assert float(inertial.find("mass").get("value")) == pytest.approx(3.0, abs=1e-15)
    i = inertial.find("inertia").attrib
    np.testing.assert_allclose([float(i[k]) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")],
                               [0.05, 0.001, 0.002, 0.06, -0.003, 0.02], atol=1e-13)


def test_friction_armature_gain_and_limit_are_written_and_home_is_kept(arm, tmp_path):
    values = {"armature": [0.4, 0.3, 0.008], "viscous": [3.0, 2.9, 1.8], "coulomb": [0.05, 0.02, 0.03],
              "input_gain": [0.21, 0.19, 0.11], "input_limit": [9.0, 9.5, 10.0]}
    out = write_identified_urdf(arm, arm.inertial_parameters(), tmp_path / "arm.urdf", **values)
    back = load_robot(out)
    for key, expected in values.items():
        np.testing.assert_allclose(getattr(back.actuators, key), expected, rtol=0, atol=1e-15, err_msg=key)
    np.testing.assert_allclose(back.model.armature, values["armature"], rtol=0, atol=1e-15)
    assert back.actuators.input_kind == "voltage"
    doc = json.loads(actuators_path_for(out).read_text(encoding="utf-8"))
    source = json.loads(actuators_path_for(DD_ARM).read_text(encoding="utf-8"))
    assert doc["schema"] == "actuators/1" and doc["robot"] == "dd_arm"
    assert doc["home"] == source["home"]
    np.testing.assert_allclose(back.home, source["home"], rtol=0, atol=0)
    dyn = ET.parse(out).getroot().find("joint[@name='joint2']/dynamics")
    assert (float(dyn.get("damping")), float(dyn.get("friction"))) == (2.9, 0.02)


def test_an_infinite_input_limit_reads_back_as_no_saturation(arm, tmp_path):
    out = write_identified_urdf(arm, arm.inertial_parameters(), tmp_path / "arm.urdf",
                                input_limit=[np.inf, 10.0, 10.0])
    doc = json.loads(actuators_path_for(out).read_text(encoding="utf-8"))  # strict JSON: no Infinity
    assert "input_limit" not in doc["joints"]["joint1"]
    np.testing.assert_array_equal(load_robot(out).actuators.input_limit, [np.inf, 10.0, 10.0])


def test_defaults_keep_the_robots_actuators_including_a_torque_robot_without_sidecar(robots, tmp_path):
    for name in ("dd_arm", "ur5", "panda"):
        robot = robots[name]
        out = write_identified_urdf(robot, robot.inertial_parameters(), tmp_path / f"{name}.urdf")
        back = reload(robot, out).actuators
        for key in ("armature", "viscous", "coulomb", "input_gain", "input_limit"):
            np.testing.assert_array_equal(getattr(back, key), getattr(robot.actuators, key), err_msg=f"{name} {key}")
        assert back.input_kind == robot.actuators.input_kind
    assert "home" not in json.loads(actuators_path_for(tmp_path / "ur5.urdf").read_text(encoding="utf-8"))
    # Gazebo's extra <dynamics> attributes survive
    dyn = ET.parse(tmp_path / "panda.urdf").getroot().find("joint[@name='panda_joint1']/dynamics")
    assert dyn.get("mu_viscous") == "16"


def test_inconsistent_theta_is_refused_naming_the_body_and_nothing_is_written(arm, tmp_path):
    theta = arm.inertial_parameters().copy()
    theta[20 + 9] += 0.5  # link3: Izz larger than Ixx + Iyy
    out = tmp_path / "bad.urdf"
    with pytest.raises(ConfigError, match=r"link3.*triangle inequality"):
        write_identified_urdf(arm, theta, out)
    theta = arm.inertial_parameters().copy()
    theta[0] = -12.0
    with pytest.raises(ConfigError, match=r"link1.*mass -12 kg is not positive"):
        write_identified_urdf(arm, theta, out)
    assert list(tmp_path.iterdir()) == []


def test_bad_lengths_and_non_physical_actuator_values_are_refused(arm, tmp_path):
    with pytest.raises(ConfigError, match="needs 30 values"):
        write_identified_urdf(arm, np.ones(20), tmp_path / "a.urdf")
    with pytest.raises(ConfigError, match="viscous: joint 'joint2' has -0.1"):
        write_identified_urdf(arm, arm.inertial_parameters(), tmp_path / "a.urdf", viscous=[1.0, -0.1, 1.0])
    with pytest.raises(ConfigError, match="input_gain: expected 3 values"):
        write_identified_urdf(arm, arm.inertial_parameters(), tmp_path / "a.urdf", input_gain=[1.0])
    assert list(tmp_path.iterdir()) == []


def test_existing_outputs_are_not_overwritten_without_overwrite(arm, rng, tmp_path):
    out = write_identified_urdf(arm, arm.inertial_parameters(), tmp_path / "arm.urdf")
    before = out.read_bytes()
    theta = identified_theta(arm, rng)
    with pytest.raises(OutputExistsError):
        write_identified_urdf(arm, theta, out)
    assert out.read_bytes() == before
    write_identified_urdf(arm, theta, out, overwrite=True)
    np.testing.assert_allclose(load_robot(out).inertial_parameters(), theta, rtol=0, atol=1e-9)
    # an existing actuator file alone also blocks the export, and the URDF is not written
    lone = tmp_path / "other.urdf"
    actuators_path_for(lone).write_text("{}", encoding="utf-8")
    with pytest.raises(OutputExistsError):
        write_identified_urdf(arm, theta, lone)
    assert not lone.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.actuators.json", "arm.urdf", "other.actuators.json"]


STL = """solid part
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 0.01 0 0
vertex 0 0.01 0
endloop
endfacet
endsolid part
"""


def test_relative_mesh_paths_still_name_the_original_files_and_a_link_without_inertial_gets_one(arm, tmp_path):
    src_dir = tmp_path / "src"
    (src_dir / "meshes").mkdir(parents=True)
    (src_dir / "meshes" / "part.stl").write_text(STL, encoding="ascii")
    root = ET.parse(DD_ARM).getroot()
    link3 = root.find("link[@name='link3']")
    link3.remove(link3.find("inertial"))  # the export must add one
    visual = ET.SubElement(link3, "visual")
    ET.SubElement(ET.SubElement(visual, "geometry"), "mesh", filename="meshes/part.stl")
    src = src_dir / "arm.urdf"
    ET.ElementTree(root).write(src, encoding="utf-8", xml_declaration=True)
    shutil.copy(actuators_path_for(DD_ARM), actuators_path_for(src))
    robot = load_robot(src)
    assert robot.model.inertias[3].mass == 0.0

    out = write_identified_urdf(robot, arm.inertial_parameters(), tmp_path / "elsewhere" / "deep" / "arm.urdf")
    uri = ET.parse(out).getroot().find("link[@name='link3']/visual/geometry/mesh").get("filename")
    assert not os.path.isabs(uri)
    assert (out.parent / uri).resolve() == (src_dir / "meshes" / "part.stl").resolve()
    back = load_robot(out)  # its validator fails on a mesh that does not resolve
    np.testing.assert_allclose(back.inertial_parameters(), arm.inertial_parameters(), rtol=0, atol=1e-12)


def test_package_uris_are_kept(robots, rng, tmp_path):
    robot = robots["ur5"]
    out = write_identified_urdf(robot, identified_theta(robot, rng), tmp_path / "ur5.urdf")

    def meshes(path):
        return [m.get("filename") for m in ET.parse(path).getroot().iter("mesh")]

    assert meshes(out) == meshes(robot.urdf_path)
    assert all(m.startswith("package://") for m in meshes(out))
