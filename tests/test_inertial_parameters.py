"""Inertial-parameter orders, physical consistency and log-Cholesky, against Pinocchio's own
``Inertia``, ``PseudoInertia`` and ``LogCholeskyParameters`` and against the URDF text."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from errors import ConfigError
from ident.inertial_parameters import (
    LOG_CHOLESKY_NAMES, ORDER_NAMES, ORDERS, consistency_report, convert_parameters, dynamic_to_log_cholesky,
    is_physically_consistent, log_cholesky_to_dynamic, log_cholesky_to_dynamic_casadi, order_permutation,
    parameter_names, pseudo_inertia,
)
from robot import load_robot

DD_ARM = Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf"


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def random_body(rng: np.random.Generator) -> tuple[float, np.ndarray, np.ndarray]:
    """A physically consistent body: mass kg, COM m, inertia about the COM kg m^2 (rotated)."""
    mass = rng.uniform(0.1, 10.0)
    com = rng.uniform(-0.5, 0.5, 3)
    second = rng.uniform(0.01, 1.0, 3) * mass * 0.05  # COM second moments > 0: triangle inequalities hold
    principal = np.array([second[1] + second[2], second[0] + second[2], second[0] + second[1]])
    R = random_rotation(rng)
    return mass, com, R @ np.diag(principal) @ R.T


def random_pinocchio_body(rng: np.random.Generator) -> np.ndarray:
    mass, com, inertia = random_body(rng)
    return pin.Inertia(mass, com, inertia).toDynamicParameters()


@pytest.fixture(scope="module")
def robots():
    return {"dd_arm": load_robot(DD_ARM), "ur5": load_robot("example:ur5"), "panda": load_robot("example:panda")}


# -- orders -----------------------------------------------------------------------------
def test_pinocchio_order_is_the_one_of_to_dynamic_parameters(rng):
    mass, com, inertia = random_body(rng)
    pi = pin.Inertia(mass, com, inertia).toDynamicParameters()
    inertia_o = inertia + mass * (com @ com * np.eye(3) - np.outer(com, com))
    named = dict(zip(ORDER_NAMES["pinocchio"], pi))
    assert named["m"] == pytest.approx(mass, abs=1e-12)
    np.testing.assert_allclose([named["mx"], named["my"], named["mz"]], mass * com, atol=1e-12)
    np.testing.assert_allclose([named["Ixx"], named["Ixy"], named["Iyy"], named["Ixz"], named["Iyz"], named["Izz"]],
                               inertia_o[[0, 0, 1, 0, 1, 2], [0, 1, 1, 2, 2, 2]], atol=1e-12)


@pytest.mark.parametrize("order,rename", [
    ("khalil", {"XX": "Ixx", "XY": "Ixy", "XZ": "Ixz", "YY": "Iyy", "YZ": "Iyz", "ZZ": "Izz",
                "MX": "mx", "MY": "my", "MZ": "mz", "M": "m"}),
    ("figaroh", {"Ixx": "Ixx", "Ixy": "Ixy", "Ixz": "Ixz", "Iyy": "Iyy", "Iyz": "Iyz", "Izz": "Izz",
                 "mx": "mx", "my": "my", "mz": "mz", "m": "m"}),
])
def test_linear_orders_put_each_named_parameter_in_its_place(rng, order, rename):
    pi = random_pinocchio_body(rng)
    by_name = dict(zip(ORDER_NAMES["pinocchio"], pi))
    converted = convert_parameters(pi, "pinocchio", order)
    assert converted.tolist() == [by_name[rename[n]] for n in ORDER_NAMES[order]]


def test_khalil_and_figaroh_use_the_standard_order_ixx_ixy_ixz_iyy_iyz_izz_mx_my_mz_m():
    pi = np.arange(10.0)  # [m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz] = 0..9
    expected = [4, 5, 7, 6, 8, 9, 1, 2, 3, 0]
    assert convert_parameters(pi, "pinocchio", "khalil").tolist() == expected
    assert convert_parameters(pi, "pinocchio", "figaroh").tolist() == expected


def test_urdf_order_equals_pinocchio_inertia_built_from_mass_lever_and_com_inertia(rng):
    for _ in range(100):
        mass, com, inertia = random_body(rng)
        urdf10 = np.array([mass, *com, inertia[0, 0], inertia[0, 1], inertia[0, 2], inertia[1, 1], inertia[1, 2],
                           inertia[2, 2]])
        pi = pin.Inertia(mass, com, inertia).toDynamicParameters()
        np.testing.assert_allclose(convert_parameters(urdf10, "urdf", "pinocchio"), pi, rtol=0, atol=1e-12)
        np.testing.assert_allclose(convert_parameters(pi, "pinocchio", "urdf"), urdf10, rtol=0, atol=1e-12)


def test_urdf_order_reads_the_bundled_arm_as_pinocchio_parses_it(arm):
    root = ET.parse(DD_ARM).getroot()
    bodies = []
    for name in arm.body_names():
        inertial = root.find(f"link[@name='{name}']/inertial")
        assert inertial.find("origin").get("rpy") == "0 0 0"
        i = inertial.find("inertia").attrib
        bodies += [float(inertial.find("mass").get("value")),
                   *map(float, inertial.find("origin").get("xyz").split()),
                   *(float(i[k]) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))]
    np.testing.assert_allclose(convert_parameters(bodies, "urdf", "pinocchio"), arm.inertial_parameters(),
                               rtol=0, atol=1e-12)


def test_every_order_round_trips_exactly_on_stacked_bodies(rng):
    theta = np.concatenate([random_pinocchio_body(rng) for _ in range(4)])
    for a in ORDERS:
        in_a = convert_parameters(theta, "pinocchio", a)
        assert in_a.shape == theta.shape
        for b in ORDERS:
            back = convert_parameters(convert_parameters(in_a, a, b), b, a)
            np.testing.assert_allclose(back, in_a, rtol=0, atol=1e-12)
        np.testing.assert_allclose(convert_parameters(in_a, a, "pinocchio"), theta, rtol=0, atol=1e-12)


def test_order_permutation_reorders_regressor_columns_consistently(arm, rng):
    theta = arm.inertial_parameters()
    nb = theta.size // 10
    perm = order_permutation("pinocchio", "khalil")
    stacked = np.concatenate([perm + 10 * k for k in range(nb)])
    theta_k = convert_parameters(theta, "pinocchio", "khalil")
    np.testing.assert_array_equal(theta[stacked], theta_k)
    q, dq, ddq = rng.normal(size=(3, arm.n))
    Y = arm.torque_regressor(q, dq, ddq)
    np.testing.assert_allclose(Y[:, stacked] @ theta_k, Y @ theta, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(order_permutation("khalil", "pinocchio")[perm], np.arange(10))


def test_massless_body_converts_to_urdf_with_its_com_at_the_origin_only_without_first_moment():
    zero = np.zeros(10)
    np.testing.assert_array_equal(convert_parameters(zero, "pinocchio", "urdf"), zero)
    bad = zero.copy()
    bad[1] = 0.1
    with pytest.raises(ConfigError, match="centre of mass is undefined"):
        convert_parameters(bad, "pinocchio", "urdf")


def test_unknown_orders_and_bad_lengths_are_config_errors():
    with pytest.raises(ConfigError, match="known orders are"):
        convert_parameters(np.zeros(10), "pinocchio", "sympy")
    with pytest.raises(ConfigError, match="10 values per body"):
        convert_parameters(np.zeros(12), "pinocchio", "khalil")
    with pytest.raises(ConfigError, match="NaN"):
        convert_parameters(np.full(10, np.nan), "pinocchio", "khalil")
    with pytest.raises(ConfigError, match="not a reordering"):
        order_permutation("pinocchio", "urdf")


def test_parameter_names_prefix_the_body_in_the_order_asked(arm):
    names = parameter_names(arm.body_names())
    assert names[10:20] == ["link2.m", "link2.mx", "link2.my", "link2.mz", "link2.Ixx", "link2.Ixy", "link2.Iyy",
                            "link2.Ixz", "link2.Iyz", "link2.Izz"]
    assert len(names) == arm.inertial_parameters().size
    assert parameter_names(["b"], "khalil") == ["b." + n for n in ("XX", "XY", "XZ", "YY", "YZ", "ZZ", "MX", "MY",
                                                                 "MZ", "M")]
    assert parameter_names(["b"], "urdf")[1] == "b.cx"


# -- physical consistency ---------------------------------------------------------------
def test_pseudo_inertia_equals_pinocchio(rng):
    for _ in range(50):
        pi = random_pinocchio_body(rng)
        np.testing.assert_allclose(pseudo_inertia(pi), pin.PseudoInertia.FromDynamicParameters(pi).toMatrix(),
                                   rtol=0, atol=1e-12)


def test_consistency_test_agrees_with_pseudo_inertia_eigenvalues_on_random_vectors(rng):
    checked = 0
    for _ in range(3000):
        pi = random_pinocchio_body(rng) + rng.normal(scale=0.05, size=10)  # many near or past the boundary
        lam = np.linalg.eigvalsh(pin.PseudoInertia.FromDynamicParameters(pi).toMatrix()).min()
        if abs(lam) < 1e-9:
            continue
        assert is_physically_consistent(pi) == (lam > 0), pi
        checked += 1
    assert checked > 2900


def test_bodies_of_the_three_robots_are_consistent(robots):
    for robot in robots.values():
        report = consistency_report(robot.inertial_parameters(), robot.body_names())
        assert report.ok, report.message()


def test_consistency_report_names_each_violating_body_and_why(arm):
    theta = arm.inertial_parameters().copy()
    theta[10 + 9] += 1.0  # link2: Izz far above Ixx + Iyy
    theta[20] = -1.2  # link3: negative mass
    report = consistency_report(theta, arm.body_names())
    assert not report.ok
    assert [(v.index, v.body) for v in report.violations] == [(1, "link2"), (2, "link3")]
    assert "triangle inequality" in report.violations[0].reason
    assert "mass -1.2 kg is not positive" in report.violations[1].reason
    assert "'link2'" in report.message() and "'link3'" in report.message()
    assert report.to_dict()["violations"][0]["body"] == "link2"


def test_point_mass_is_refused_strictly_and_admitted_with_a_tolerance():
    point = pin.Inertia(2.0, np.array([0.1, 0.2, 0.3]), np.zeros((3, 3))).toDynamicParameters()
    assert not is_physically_consistent(point)
    assert is_physically_consistent(point, tol=1e-12)
    assert not is_physically_consistent(-point, tol=1e-12)


# -- log-Cholesky -----------------------------------------------------------------------
def assert_close_to_scale(actual, expected, rel=1e-12):
    """Equal to ``rel`` times the largest magnitude (the exponentials make values span decades)."""
    scale = max(1.0, float(np.max(np.abs(expected))))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=rel * scale)


def test_log_cholesky_ordering_is_pinocchios(rng):
    """alpha, d1..d3, s12, s23, s13, t1..t3: each entry perturbs the pseudo-inertia where U says."""
    assert LOG_CHOLESKY_NAMES == ("alpha", "d1", "d2", "d3", "s12", "s23", "s13", "t1", "t2", "t3")
    phi = rng.normal(size=10)
    a, d1, d2, d3, s12, s23, s13, t1, t2, t3 = phi
    U = np.exp(a) * np.array([[np.exp(d1), s12, s13, t1], [0, np.exp(d2), s23, t2], [0, 0, np.exp(d3), t3],
                              [0, 0, 0, 1]])
    J = pin.LogCholeskyParameters(phi).toPseudoInertia().toMatrix()
    assert_close_to_scale(J, U @ U.T)


def test_numpy_log_cholesky_equals_pinocchio_on_random_phi(rng):
    for _ in range(300):
        phi = rng.normal(size=10)
        assert_close_to_scale(log_cholesky_to_dynamic(phi), pin.LogCholeskyParameters(phi).toDynamicParameters())


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_casadi_log_cholesky_equals_pinocchio_and_its_jacobian(rng, sym):
    x = sym.sym("phi", 10)
    expr = log_cholesky_to_dynamic_casadi(x)
    assert isinstance(expr, sym) and expr.shape == (10, 1)
    f = ca.Function("f", [x], [expr, ca.jacobian(expr, x)])
    for _ in range(100):
        phi = rng.normal(size=10)
        lc = pin.LogCholeskyParameters(phi)
        value, jac = (np.array(v) for v in f(phi))
        assert_close_to_scale(value.ravel(), lc.toDynamicParameters())
        assert_close_to_scale(jac, lc.calculateJacobian())


def test_casadi_log_cholesky_stacks_bodies(rng):
    phi = rng.normal(size=30)
    x = ca.SX.sym("phi", 30)
    value = np.array(ca.Function("f", [x], [log_cholesky_to_dynamic_casadi(x)])(phi)).ravel()
    assert_close_to_scale(value, log_cholesky_to_dynamic(phi))
    with pytest.raises(ConfigError, match="10 values per body"):
        log_cholesky_to_dynamic_casadi(ca.SX.sym("bad", 7))


def test_inverse_log_cholesky_round_trips_random_phi(rng):
    for _ in range(300):
        phi = rng.normal(size=10)
        np.testing.assert_allclose(dynamic_to_log_cholesky(log_cholesky_to_dynamic(phi)), phi, rtol=0, atol=1e-9)


def test_inverse_log_cholesky_round_trips_random_consistent_inertias(rng):
    for _ in range(300):
        pi = random_pinocchio_body(rng)
        phi = dynamic_to_log_cholesky(pi)
        assert_close_to_scale(log_cholesky_to_dynamic(phi), pi)
        assert_close_to_scale(pin.Inertia.FromLogCholeskyParameters(pin.LogCholeskyParameters(phi))
                              .toDynamicParameters(), pi)


@pytest.mark.parametrize("name", ["dd_arm", "ur5", "panda"])
def test_inverse_log_cholesky_round_trips_the_robots_bodies(robots, name):
    theta = robots[name].inertial_parameters()
    phi = dynamic_to_log_cholesky(theta, robots[name].body_names())
    assert phi.shape == theta.shape
    for k in range(theta.size // 10):
        block = slice(10 * k, 10 * k + 10)
        np.testing.assert_allclose(log_cholesky_to_dynamic(phi[block]), theta[block], rtol=0, atol=1e-12)
        np.testing.assert_allclose(pin.LogCholeskyParameters(phi[block]).toDynamicParameters(), theta[block],
                                   rtol=0, atol=1e-12)


def test_inverse_log_cholesky_refuses_inconsistent_bodies_naming_the_violation(arm):
    theta = arm.inertial_parameters().copy()
    theta[10 + 9] += 0.2  # link2: Izz above Ixx + Iyy (all three still positive)
    with pytest.raises(ConfigError, match=r"link2: .*triangle inequality"):
        dynamic_to_log_cholesky(theta, arm.body_names())
    theta = arm.inertial_parameters().copy()
    theta[0] = 0.0
    with pytest.raises(ConfigError, match=r"link1: .*mass 0 kg is not positive"):
        dynamic_to_log_cholesky(theta, arm.body_names())
    point = pin.Inertia(1.0, np.zeros(3), np.zeros((3, 3))).toDynamicParameters()
    with pytest.raises(ConfigError, match="no log-Cholesky parameters"):
        dynamic_to_log_cholesky(point)
