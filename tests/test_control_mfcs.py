"""Eqs. 4-11 on frequency grids, against algebra and an independent computation (scipy.signal)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

from control.mfcs import (F_of_f, H_of, W_eq9, W_eq11, closed_loop_mimo, closed_loop_siso, delta_G,
                          first_order_filter, nominal_model, robot_compensator)
from control.uncertainty import PlantMember

K = np.array([15.5, 15.0, 20.0])
A = np.array([3.0, 2.5, 0.2])
B = np.array([15.5, 15.5, 20.0])
U = -0.8
W = np.logspace(-3, 3, 500)


def siso(i: int, T: float, w: np.ndarray = W):
    s = 1j * w
    Gp = 1.0 / (s * (A[i] * s + B[i]))
    return closed_loop_siso(Gp, nominal_model(K[i], s), robot_compensator(K[i], U, s), first_order_filter(T, s))


def random_plant(rng: np.random.Generator, n: int = 3) -> PlantMember:
    X = rng.normal(size=(n, n))
    M = X @ X.T + n * np.eye(n)
    Bv = np.diag(rng.uniform(5, 20, n)) + 0.3 * rng.normal(size=(n, n))
    return PlantMember("random", "compact", np.zeros(n), M, Bv, 0.5 * rng.normal(size=(n, n)), np.zeros(n),
                       np.zeros(n))


@pytest.mark.parametrize("T", [0.5, 3.0, 40.0])
def test_gn_plus_s_is_one_at_every_frequency(T):
    for i in range(3):
        cl = siso(i, T)
        np.testing.assert_allclose(cl.Gn + cl.S, 1.0, atol=1e-12)


def test_gn_plus_s_is_identity_for_a_coupled_plant(rng):
    mem = random_plant(rng)
    s = 1j * W
    cl = closed_loop_mimo(mem.frequency_response(s), nominal_model(K, s), robot_compensator(K, U, s),
                          first_order_filter(np.array([2.0, 5.0, 30.0]), s))
    np.testing.assert_allclose(cl.Gn + cl.S, np.broadcast_to(np.eye(3), cl.S.shape), atol=1e-10)


def test_as_f_tends_to_one_tracking_tends_to_one_and_disturbance_to_zero():
    """f -> 1 is T -> infinity in eq. 21: the robot loop follows r exactly, d has no effect, S -> 0,
    and eq. 4's error-driven Gr becomes the model's own closed loop Go Gc / (1 + Go Gc)."""
    w = np.logspace(-2, 1, 50)
    s = 1j * w
    errs = []
    for T in (1e3, 1e5, 1e7):
        cl = siso(0, T, w)
        model_loop = (U * -1 / s) / (1 + (-U / s))        # Go Gc = -U/s
        errs.append((np.abs(cl.Gr_ff - 1).max(), np.abs(cl.Gd).max(), np.abs(cl.S).max(),
                     np.abs(cl.Gr / model_loop - 1).max()))
    errs = np.array(errs)
    assert np.all(errs[-1] < 1e-5)
    assert np.all(errs[1:] < errs[:-1])                     # converging, not just small
    np.testing.assert_allclose(np.abs(first_order_filter(1e7, s) - 1).max(), 0, atol=2e-6)


def test_eq4_to_eq7_against_scipy_polynomials():
    """Build each closed loop as a rational function by polynomial algebra and let scipy evaluate it."""
    T, i = 3.0, 0
    # Gp = 1/(A s^2 + B s), F = (s + T)/s, Gc + Go^-1 = K (s - U): L = K (s+T)(s-U) / (s^2 (A s + B))
    num_L = K[i] * np.polymul([1, T], [1, -U])
    den_L = np.polymul([1, 0, 0], [A[i], B[i]])
    char = np.polyadd(den_L, num_L)
    cl = siso(i, T)
    _, S = sig.freqs(den_L, char, W)
    _, Gn = sig.freqs(num_L, char, W)
    _, Gd = sig.freqs([1, 0], char, W)                      # Gd = Gp S = s / char
    _, Gr = sig.freqs(K[i] * -U * np.array([1, T]), char, W)  # Gp F Gc / (1 + L)
    np.testing.assert_allclose(cl.S, S, rtol=1e-9)
    np.testing.assert_allclose(cl.Gn, Gn, rtol=1e-9)
    np.testing.assert_allclose(cl.Gd, Gd, rtol=1e-9)
    np.testing.assert_allclose(cl.Gr, Gr, rtol=1e-9)


def test_eq23_is_F_of_the_first_order_filter():
    """v = (1 + T/s)(u - K s th) is F (u - Go^-1 th) with F = 1/(1 - f), f = T/(s + T)."""
    s = 1j * W
    T = 2.0
    np.testing.assert_allclose(F_of_f(first_order_filter(T, s)), 1 + T / s, rtol=1e-12)
    # with plant = model, the inner loop gives K thd = (s + T)/(2 s + T) u (PAPER_NOTES 5)
    Go = nominal_model(15.5, s)
    F = 1 + T / s
    inner = Go * F / (1 + F)                     # th/u of v = F (u - Go^-1 th), th = Go v
    np.testing.assert_allclose(15.5 * s * inner, (s + T) / (2 * s + T), rtol=1e-12)
    np.testing.assert_allclose(H_of(F, Go, np.zeros_like(s)), F, rtol=1e-12)


def test_eq9_equals_eq10_11_for_a_coupled_plant(rng):
    mem = random_plant(rng)
    s = 1j * W
    Go = nominal_model(K, s)
    Gc = robot_compensator(K, U, s)
    f = first_order_filter(np.array([1.0, 4.0, 25.0]), s)
    Gp = mem.frequency_response(s)
    W9 = W_eq9(Gp, Go, Gc, f)
    np.testing.assert_allclose(W_eq11(Gp, Go, Gc, 1 - f), W9, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(closed_loop_mimo(Gp, Go, Gc, f).Gr, W9, rtol=1e-9, atol=1e-12)
    # dG = [I + E Go^-1]^-1 with E = Gp - Go
    E = Gp - Go[:, :, None] * np.eye(3)
    Goinv = (1 / Go)[:, None, :] * np.eye(3)
    np.testing.assert_allclose(delta_G(Gp, Go), np.linalg.inv(np.eye(3) + E @ Goinv), rtol=1e-9)
