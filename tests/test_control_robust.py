"""Props. 1-4, Rosenbrock's criterion and the exact poles, against hand computations; the family."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from control.robust import (certify_continuous, contour_grid, continuous_closed_loop_poles, nyquist_count,
                            perron_frobenius_dominance)
from control.tracking import ArmKinematics, CircleTask
from control.uncertainty import PlantFamily, PlantMember, configuration_grid, plant_family
from errors import ConfigError
from ident.model_file import ModelFile, paper_model_file

K = np.array([15.5, 15.0, 20.0])
U = -0.8


def diag_member(A=(3.0, 2.5, 0.2), B=(15.5, 15.5, 20.0), M_off=None) -> PlantMember:
    M = np.diag(A).astype(float)
    if M_off is not None:
        M = M + M_off
    return PlantMember("test", "compact", np.zeros(3), M, np.diag(B), np.zeros((3, 3)), np.zeros(3), np.zeros(3))


def family(*members) -> PlantFamily:
    return PlantFamily(tuple(members), np.zeros((1, 3)))


@pytest.mark.parametrize("variant", ["paper", "exact"])
@pytest.mark.parametrize("T", [0.5, 3.0, 80.0])
def test_closed_loop_poles_are_the_roots_of_the_characteristic_polynomial(variant, T):
    """paper: A s^3 + (B + K) s^2 + K (T - U) s - K T U; exact: A s^3 + B s^2 + K (T - U) s - K T U."""
    mem = diag_member()
    poles = np.sort_complex(continuous_closed_loop_poles(mem, variant, K, np.full(3, T), U))
    roots = []
    for i in range(3):
        a, b, k = mem.M[i, i], mem.B[i, i], K[i]
        roots.append(np.roots([a, b + (k if variant == "paper" else 0.0), k * (T - U), -k * T * U]))
    np.testing.assert_allclose(poles, np.sort_complex(np.concatenate(roots)), rtol=1e-8)


def test_nyquist_count_of_a_textbook_loop():
    """l = k / (s (s + 1)(s + 2)): the closed loop is stable for k < 6, two poles in the RHP above."""
    sigma = 1e-4
    w = contour_grid(sigma)
    s = sigma + 1j * w
    for k, expect in ((3.0, 0), (10.0, 2)):
        assert nyquist_count(1 + k / (s * (s + 1) * (s + 2))) == expect


def test_prop1_margin_equals_the_hand_formula_and_prop2_fails_at_high_frequency():
    mem = diag_member()
    T = np.array([3.0, 3.0, 3.0])
    w = np.logspace(-3, 3, 300)
    cert = certify_continuous(family(mem), "paper", K, T, U, w)
    p1 = cert.props["prop1"]
    s = 1j * w
    for i in range(3):
        Go = 1 / (K[i] * s)
        H = (1 + T[i] / s) * (1 + Go * (-U * K[i]))           # H = F (1 + Go Gc)
        gp = 1 / (mem.M[i, i] * s**2 + mem.B[i, i] * s)
        ratio = np.abs(1 + H) / np.abs((gp - Go) / Go * H)
        assert p1.margin[i] == pytest.approx(ratio.min(), rel=1e-10)
    assert p1.holds and cert.stable
    p2 = cert.props["prop2"]
    assert not p2.holds and np.all(p2.worst_omega == w[-1])     # |Go/gp| grows like s
    p3 = cert.props["prop3"]
    assert not p3.holds and p3.band[0] == w[0] and 1.0 < p3.band[1] < 1e3


def test_rosenbrock_holds_for_the_paper_family_and_fails_for_strong_coupling():
    mf = paper_model_file()
    fam = plant_family(mf, ArmKinematics(), CircleTask(), angles=4, radii=(0.0, 1.0))
    cert = certify_continuous(fam, "paper", K, np.array([20.0, 20.0, 15.0]), U)
    assert cert.props["rosenbrock"].holds and cert.stable
    # the viscous terms coupled as strongly as the diagonal: B^-1, and so L at low frequency, is far
    # from diagonal, and no diagonal scaling makes I + L dominant there
    Bc = 15.0 * np.eye(3) + 13.0 * (np.ones((3, 3)) - np.eye(3))
    strong = replace(diag_member(), B=Bc)
    cert = certify_continuous(family(strong), "paper", K, np.full(3, 20.0), U)
    assert not cert.props["rosenbrock"].holds and "no dominance" in cert.props["rosenbrock"].note


def test_an_unstable_outer_loop_is_caught_by_the_poles_and_by_the_nyquist_count():
    cert = certify_continuous(family(diag_member()), "paper", K, np.full(3, 3.0), +0.8)
    assert not cert.stable and cert.max_pole_real > 0
    assert not cert.props["rosenbrock"].holds and "sum N_cw" in cert.props["rosenbrock"].note


def test_perron_frobenius_dominance_of_a_triangular_coupling_is_zero():
    L = np.array([[[2.0, 5.0, 7.0], [0.0, 3.0, 4.0], [0.0, 0.0, 1.0]]], complex)
    assert perron_frobenius_dominance(L)[0] == pytest.approx(0.0, abs=1e-12)
    D = np.diag([1.0, 0.2, 0.05])
    Ls = D @ L[0] @ np.linalg.inv(D)
    assert perron_frobenius_dominance(Ls[None])[0] == pytest.approx(0.0, abs=1e-12)


def test_family_linearises_eq19_and_the_rigid_arm_on_the_circle(arm):
    mf = paper_model_file()
    kin, task = ArmKinematics(), CircleTask()
    q = configuration_grid(kin, task, 4, (1.0,))
    np.testing.assert_allclose(np.hypot(kin.position(q)[:, 0] - 0.3, kin.position(q)[:, 2]), 0.05, atol=1e-12)
    fam = plant_family(mf, kin, task, coverage=3.0, angles=4, radii=(1.0,))
    comp = fam.subset("compact").members
    rigid = fam.subset("rigid").members
    assert len(comp) == 4 and len(rigid) == 16                 # 4 inertia corners per configuration
    m = comp[1]
    np.testing.assert_allclose(m.Kq[0, 2], -0.35 * np.cos(m.q[2]), rtol=1e-6)
    np.testing.assert_allclose(m.Kq[0, 1], -0.03 * np.cos(m.q[1]), rtol=1e-6)
    np.testing.assert_allclose(m.Kq[1, 2], -0.15 * np.cos(m.q[2]), rtol=1e-6)
    D = arm.actuators.input_gain
    nominal = next(r for r in rigid if r.name == "rigid c1")
    np.testing.assert_allclose(nominal.M, arm.mass_matrix(nominal.q) / D[:, None], rtol=1e-12)
    heavy = next(r for r in rigid if r.name == "rigid c1 M+30%")
    np.testing.assert_allclose(heavy.M, 1.3 * nominal.M, rtol=1e-12)
    coupled = next(r for r in rigid if r.name.startswith("rigid c1 coupling"))
    np.testing.assert_allclose(np.diag(coupled.M), 0.7 * np.diag(nominal.M), rtol=1e-12)
    np.testing.assert_allclose(coupled.M[1, 2], 1.3 * nominal.M[1, 2], rtol=1e-12)


def test_compact_std_widens_the_family_and_bad_models_are_refused():
    mf = paper_model_file()
    compact = replace(mf.compact, std={"inertia": [0.1, 0.1, 0.01], "viscous": [0.5, 0.5, 0.5]})
    mf2 = ModelFile("voltage", mf.joint_names, compact, mf.nominal_K)
    fam = plant_family(mf2, ArmKinematics(), CircleTask(), coverage=2.0, angles=4, radii=(0.0,))
    A = sorted({float(m.M[0, 0]) for m in fam.members})
    assert A == pytest.approx([2.8, 3.0, 3.2]) and len(fam) == 9
    zero = ModelFile("voltage", mf.joint_names, replace(mf.compact, inertia=np.array([3.0, 2.5, 0.0])), mf.nominal_K)
    with pytest.raises(ConfigError, match="inertia > 0"):
        plant_family(zero, ArmKinematics(), CircleTask())
    wide = ModelFile("voltage", mf.joint_names, replace(mf.compact, std={"inertia": [2.0, 0, 0]}), mf.nominal_K)
    with pytest.raises(ConfigError, match="not positive"):
        plant_family(wide, ArmKinematics(), CircleTask())
