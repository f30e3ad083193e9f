"""The sampled loop: ZOH and pulse transfer against scipy, the runtime against the linear model,
the spectral radius against the characteristic polynomial, noise gains against a second method."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.signal as sig

from control.controller_file import difference_equation
from control.discrete import (closed_loop, discrete_controller, initial_state, inv_small, max_singular_value,
                              noise_gains, sample_family, simulate_linear, zoh)
from control.runtime import MFCSController, MFCSParams
from control.uncertainty import PlantFamily, PlantMember
from robot.compact import paper_eq19
from sim.loop import LoopConfig, run_loop
from sim.plant import CompactPlant

K = np.array([15.5, 15.0, 20.0])
U, Ts = -0.8, 0.016
Q0 = np.array([0.3217, 0.9117, 1.8235])


def compact_member(inertia=(3.0, 2.5, 0.2), viscous=(15.5, 15.5, 20.0)) -> PlantMember:
    return PlantMember("eq19", "compact", Q0.copy(), np.diag(inertia), np.diag(viscous), np.zeros((3, 3)),
                       np.zeros(3), np.zeros(3))


def coupled_member(arm) -> PlantMember:
    D = arm.actuators.input_gain
    return PlantMember("rigid", "rigid", Q0.copy(), arm.mass_matrix(Q0) / D[:, None],
                       np.diag(arm.actuators.viscous / D), np.zeros((3, 3)), np.zeros(3), np.zeros(3))


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_zoh_and_pulse_transfer_match_scipy(arm):
    mem = coupled_member(arm)
    Phi, Gam = zoh(mem, Ts)
    A, B = mem.state_space()
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    Ad, Bd, Cd, Dd, _ = sig.cont2discrete((A, B, C, np.zeros((3, 3))), Ts, method="zoh")
    np.testing.assert_allclose(Phi, Ad, atol=1e-12)
    np.testing.assert_allclose(Gam, Bd, atol=1e-12)
    sf = sample_family(PlantFamily((mem,), Q0[None]), Ts)
    hi = sf.omega >= 1.0     # scipy goes through a transfer function, ill-conditioned near z = 1
    for i in range(3):
        sys_ii = sig.dlti(Ad, Bd[:, i:i + 1], Cd[i:i + 1], Dd[i:i + 1, i:i + 1], dt=Ts)
        _, H = sig.dfreqresp(sys_ii, sf.omega[hi] * Ts)
        np.testing.assert_allclose(sf.P[0, hi, i, i], H, rtol=1e-6)


def test_coupled_pulse_transfer_matches_the_sampled_continuous_response(arm):
    """Poisson's sum: P(e^jwTs) = 1/Ts sum_k Gzoh(j w_k) Gp(j w_k), w_k = w + 2 pi k / Ts, with the
    ZOH ``Gzoh(s) = (1 - e^-sTs)/s``: an independent route that includes the off-diagonal coupling."""
    mem = coupled_member(arm)
    w = np.array([0.7, 3.0, 20.0, 90.0])
    sf = sample_family(PlantFamily((mem,), Q0[None]), Ts, omega=w)
    k = np.arange(-4000, 4001)
    for a, wa in enumerate(w):
        s = 1j * (wa + 2 * np.pi * k / Ts)
        terms = ((1 - np.exp(-s * Ts)) / s)[:, None, None] * mem.frequency_response(s)
        P = terms.sum(axis=0) / Ts
        np.testing.assert_allclose(sf.P[0, a], P, rtol=1e-6, atol=1e-6 * np.abs(P).max())
        off = ~np.eye(3, dtype=bool)
        np.testing.assert_allclose(sf.P[0, a][off], P[off], rtol=1e-4)     # the coupling itself


def test_pulse_transfer_of_a_joint_matches_the_closed_form_zoh():
    """P(z) = (1 - 1/z) Z{1/(s^2 (A s + B))}, by partial fractions, for the eq. 19 joints."""
    mem = compact_member()
    sf = sample_family(PlantFamily((mem,), Q0[None]), Ts)
    z = sf.z
    for i in range(3):
        a, b = mem.M[i, i], mem.B[i, i]
        p = np.exp(-b / a * Ts)
        Zs = Ts * z / (b * (z - 1) ** 2) - a / b**2 * z / (z - 1) + a / b**2 * z / (z - p)
        np.testing.assert_allclose(sf.P[0, :, i, i], (1 - 1 / z) * Zs, rtol=1e-7)
        assert np.abs(sf.P[0, :, i, (i + 1) % 3]).max() == 0.0


@pytest.mark.parametrize("variant", ["paper", "exact", "dob", "none"])
@pytest.mark.parametrize("delay", [0, 1])
def test_runtime_in_the_simulator_equals_the_linear_sampled_loop(variant, delay):
    """The step functions on the eq. 19 plant (no friction, no configuration terms) reproduce the
    exact sampled closed loop that the certificate analyses, sample for sample."""
    cm = replace(paper_eq19(), coulomb=np.zeros(3), terms=())
    T = np.array([5.0, 8.0, 3.0])
    params = MFCSParams(K, T, Ts, np.full(3, 1e9), variant, "clamp", delay)
    N = 150
    q_ref = Q0 + 0.01 * np.sin(np.arange(N)[:, None] * Ts * np.array([1.0, 2.0, 3.0]))
    ctrl = MFCSController(params, lambda k, t, q: U * K * (q - q_ref[k]))
    res = run_loop(CompactPlant(cm), ctrl, Q0, (N - 1) * Ts,
                   LoopConfig(sample_period=Ts, delay_samples=delay, gravity_compensation=0.0, saturate=False,
                              physics_dt=Ts / 32))
    sf = sample_family(PlantFamily((compact_member(),), Q0[None]), Ts, delay)
    dc = discrete_controller(variant, K, T, Ts, delay)
    cl = closed_loop(sf, dc, U)
    w = np.zeros((N, 1, 12))
    w[:, 0, 3:6] = q_ref - Q0
    q, v = simulate_linear(cl, initial_state(sf, dc, Q0), w)
    np.testing.assert_allclose(q[:, 0] + Q0, res.q, atol=1e-10)
    np.testing.assert_allclose(v[:, 0], res.u_cmd, atol=1e-9)
    assert np.abs(res.u_cmd).max() > 0.05


@pytest.mark.parametrize("variant, delay", [("paper", 0), ("paper", 1), ("exact", 0), ("dob", 1)])
@pytest.mark.parametrize("T", [3.0, 60.0, 250.0])
def test_spectral_radius_equals_the_roots_of_the_characteristic_polynomial(variant, delay, T):
    """Independent route per joint: the plant's ZOH pulse transfer (scipy) and the controller's
    difference equation give the closed-loop polynomial; its largest root is the spectral radius."""
    mem = compact_member()
    sf = sample_family(PlantFamily((mem,), Q0[None]), Ts, delay)
    rho = closed_loop(sf, discrete_controller(variant, K, np.full(3, T), Ts, delay), U).spectral_radius()[0]
    roots = []
    for i in range(3):
        num_p, den_p, _ = sig.cont2discrete(([1.0], [mem.M[i, i], mem.B[i, i], 0.0]), Ts, method="zoh")
        num_p = np.trim_zeros(num_p[0], "f")
        de = difference_equation(variant, K[i], T, Ts, delay)
        a, bu, bq = (np.asarray(de[k]) for k in ("a", "b_u", "b_q"))
        b = np.polyadd(U * K[i] * bu, bq)                  # v = (b_u U K + b_q)/a th  (powers of z^-1)
        # th den_p = z^-d num_p v  ->  z^d a den_p - num_p b = 0, all as polynomials in z
        m = max(len(a), len(b))
        a_z = np.concatenate([a, np.zeros(m - len(a))])
        b_z = np.concatenate([b, np.zeros(m - len(b))])
        shift = np.concatenate([[1.0], np.zeros(delay)])
        char = np.polysub(np.polymul(np.polymul(a_z, den_p), shift), np.polymul(b_z, num_p))
        roots.append(np.abs(np.roots(char)).max())
    assert rho == pytest.approx(max(roots), rel=1e-6, abs=1e-9)


def test_noise_gain_lyapunov_agrees_with_the_frequency_integral_and_monte_carlo(rng):
    sf = sample_family(PlantFamily((compact_member(),), Q0[None]), Ts, 0)
    dc = discrete_controller("paper", K, np.array([10.0, 20.0, 15.0]), Ts, 0)
    cl = closed_loop(sf, dc, U)
    q_gain, v_gain = noise_gains(cl, 3)
    # ||Gn_ii||_2^2 = (1/pi) int_0^pi |Gn_ii(e^jth)|^2 dth, on a fine linear grid
    th = np.linspace(1e-6, np.pi, 40001)
    z = np.exp(1j * th)
    A, B, C = cl.A[0], cl.B[0][:, :3], cl.C_q
    R = np.linalg.solve(z[:, None, None] * np.eye(A.shape[0]) - A, np.broadcast_to(B, (z.size,) + B.shape))
    G = C @ R
    h2 = np.sqrt(np.trapezoid(np.abs(G[:, np.arange(3), np.arange(3)]) ** 2, th, axis=0) / np.pi)
    np.testing.assert_allclose(q_gain[0], h2, rtol=1e-3)
    # Monte Carlo with the same linear loop
    N = 20000
    w = np.zeros((N, 1, 12))
    w[:, 0, :3] = rng.normal(size=(N, 3))
    q, v = simulate_linear(cl, np.zeros((1, cl.A.shape[1])), w)
    np.testing.assert_allclose(q[2000:, 0].std(axis=0), q_gain[0], rtol=0.06)
    np.testing.assert_allclose(v[2000:, 0].std(axis=0), v_gain[0], rtol=0.06)


def test_dob_and_exact_variants_follow_the_model_when_the_plant_is_the_model():
    """Plant K thd = v (first order, approximated by a tiny inertia): with the DOB the sampled
    inner loop gives v = u once the observer settles; with eq. 23 as printed it does not."""
    mem = compact_member(inertia=(1e-5, 1e-5, 1e-5), viscous=tuple(K))
    sf = sample_family(PlantFamily((mem,), Q0[None]), Ts, 0)
    N = 300
    for variant, expect_exact in (("dob", True), ("paper", False)):
        dc = discrete_controller(variant, K, np.full(3, 5.0), Ts, 0)
        cl = closed_loop(sf, dc, 0.0 - 1e-12)              # open outer loop: u = uff only
        w = np.zeros((N, 1, 12))
        w[:, 0, 6:9] = 1.0                                  # a step in u
        _, v = simulate_linear(cl, initial_state(sf, dc, Q0), w)
        err = np.abs(v[-1, 0] - 1.0).max()
        assert (err < 1e-6) == expect_exact, (variant, err)


def test_small_inverse_and_max_singular_value_are_exact(rng):
    X = rng.normal(size=(7, 11, 3, 3)) + 1j * rng.normal(size=(7, 11, 3, 3))
    np.testing.assert_allclose(inv_small(X), np.linalg.inv(X), rtol=1e-9, atol=1e-12)
    S = np.eye(3) * 0.9 + 0.05 * X
    sv = np.linalg.svd(S, compute_uv=False)[..., 0]
    val, where = max_singular_value(S)
    assert val == pytest.approx(sv.max(), rel=1e-12)
    assert sv[where] == pytest.approx(sv.max(), rel=1e-12)
