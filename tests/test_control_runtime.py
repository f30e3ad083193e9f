"""The runtime step functions against eqs. 22 and 23 written out by hand, and their safety."""

from __future__ import annotations

import numpy as np
import pytest

from control.runtime import (MFCSController, MFCSParams, TaskParams, mfcs_reset, mfcs_step, task_reset,
                             task_step)
from control.tracking import ArmKinematics, CircleTask, eq22_input
from errors import ConfigError
from ident.model_file import paper_model_file
from sim.loop import PAPER_POTENTIOMETER, LoopConfig, run_loop
from sim.plant import CompactPlant

K = np.array([15.5, 15.0, 20.0])
T = np.array([2.0, 3.0, 5.0])
Ts = 0.016
Q0 = np.array([0.3217, 0.9117, 1.8235])


def sequence(rng, N=12):
    q = Q0 + np.cumsum(rng.normal(0, 2e-3, (N, 3)), axis=0)
    u = rng.normal(0, 0.5, (N, 3))
    return q, u


def test_paper_variant_is_eq23_as_printed(rng):
    """e_k = u_k - K thd_k, I_k = I_k-1 + Ts e_k, v_k = e_k + T I_k, thd_k = (th_k - th_k-1)/Ts."""
    p = MFCSParams(K, T, Ts, np.full(3, 1e6))
    s = mfcs_reset(p, Q0)
    q, u = sequence(rng)
    q_prev, I = Q0.copy(), np.zeros(3)
    for k in range(len(q)):
        thd = (q[k] - q_prev) / Ts
        e = u[k] - K * thd
        I = I + Ts * e
        np.testing.assert_allclose(mfcs_step(p, s, u[k], q[k]), e + T * I, rtol=1e-13, atol=1e-13)
        q_prev = q[k]


def test_exact_variant_and_dob_by_hand(rng):
    q, u = sequence(rng)
    p = MFCSParams(K, T, Ts, np.full(3, 1e6), "exact")
    s = mfcs_reset(p, Q0)
    q_prev, I = Q0.copy(), np.zeros(3)
    for k in range(len(q)):
        e = u[k] - K * (q[k] - q_prev) / Ts
        I = I + Ts * e
        np.testing.assert_allclose(mfcs_step(p, s, u[k], q[k]), u[k] + T * I, rtol=1e-13, atol=1e-13)
        q_prev = q[k]
    for delay in (0, 1):
        p = MFCSParams(K, T, Ts, np.full(3, 1e6), "dob", delay_samples=delay)
        s = mfcs_reset(p, Q0)
        a = np.exp(-T * Ts)
        q_prev, dhat, vs = Q0.copy(), np.zeros(3), [np.zeros(3), np.zeros(3)]
        for k in range(len(q)):
            v_applied = vs[-1] if delay == 0 else vs[-2]
            dhat = a * dhat + (1 - a) * (K * (q[k] - q_prev) / Ts - v_applied)
            v = u[k] - dhat
            np.testing.assert_allclose(mfcs_step(p, s, u[k], q[k]), v, rtol=1e-13, atol=1e-13)
            vs.append(v)
            q_prev = q[k]


def test_none_variant_passes_u_through():
    p = MFCSParams(K, T, Ts, np.full(3, 5.0), "none")
    s = mfcs_reset(p, Q0)
    np.testing.assert_array_equal(mfcs_step(p, s, np.array([1.0, -7.0, 0.2]), Q0 + 0.1), [1.0, -5.0, 0.2])


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_anti_windup_keeps_the_integral_and_lets_go_at_once(variant):
    """A blocked joint (angle constant) under a large command for 2 s: without anti-windup the
    integral grows without bound and the output stays at the limit long after the command
    drops; with ``clamp`` the integral stops where the output saturated."""
    lim = np.full(3, 2.0)
    out = {}
    for aw in ("clamp", "none"):
        p = MFCSParams(K, T, Ts, lim, variant, aw)
        s = mfcs_reset(p, Q0)
        for _ in range(125):
            v = mfcs_step(p, s, np.array([5.0, 5.0, 5.0]), Q0)
            assert np.all(v <= lim) and np.all(v >= -lim)
        integ = s.integ.copy()
        stuck = 0
        while stuck < 500 and np.any(mfcs_step(p, s, np.zeros(3), Q0) >= lim - 1e-12):
            stuck += 1
        out[aw] = (integ, stuck)
    integ_c, stuck_c = out["clamp"]
    integ_n, stuck_n = out["none"]
    assert np.all(T * np.abs(integ_c) <= lim + 1e-9)          # the integral holds at most the limit
    np.testing.assert_allclose(integ_n, 125 * Ts * 5.0, rtol=1e-12)
    assert stuck_c == 0 and stuck_n > 50


def test_anti_windup_in_the_loop_reduces_overshoot_after_saturation():
    """The eq. 19 plant, a 0.3 rad step of the joint-space reference with v clipped at 1.5 V."""
    mf = paper_model_file()
    plant = CompactPlant(mf.compact)
    ref = Q0 + np.array([0.3, 0.3, 0.3])
    over = {}
    for aw in ("clamp", "none"):
        p = MFCSParams(K, np.array([10.0, 10.0, 10.0]), Ts, np.full(3, 1.5), "paper", aw)
        ctrl = MFCSController(p, lambda k, t, q: -2.0 * K * (q - ref))
        res = run_loop(plant, ctrl, Q0, 6.0, LoopConfig(gravity_compensation=0.0))
        assert res.u_cmd.max() == pytest.approx(1.5)           # it did saturate
        over[aw] = (res.q - ref).max(axis=0)
    assert np.all(over["clamp"] < 0.5 * over["none"])
    assert np.all(over["clamp"] < 0.05)


def test_nan_input_holds_the_last_safe_output_and_latches_the_fault(rng):
    p = MFCSParams(K, T, Ts, np.full(3, 10.0))
    s = mfcs_reset(p, Q0)
    q, u = sequence(rng, 6)
    v2 = [mfcs_step(p, s, u[k], q[k]) for k in range(3)][-1]
    before = (s.q_prev.copy(), s.integ.copy())
    held = mfcs_step(p, s, u[3], np.array([np.nan, q[3, 1], q[3, 2]]))
    np.testing.assert_array_equal(held, v2)
    assert s.fault and s.faults == 1
    np.testing.assert_array_equal(s.q_prev, before[0])
    np.testing.assert_array_equal(s.integ, before[1])
    np.testing.assert_array_equal(mfcs_step(p, s, np.array([np.inf, 0, 0]), q[4]), v2)
    # back to finite data: the velocity is differenced over the three sample periods since q[2]
    e = u[5] - K * (q[5] - q[2]) / (3 * Ts)
    np.testing.assert_allclose(mfcs_step(p, s, u[5], q[5]), e + T * (before[1] + Ts * e), rtol=1e-12)
    assert s.fault                                             # latched
    s = mfcs_reset(p, Q0)
    assert not s.fault and s.faults == 0 and np.all(s.integ == 0)


def test_reset_refuses_bad_angles_and_params_refuse_nonsense():
    p = MFCSParams(K, T, Ts, np.full(3, 10.0))
    with pytest.raises(ConfigError, match="finite"):
        mfcs_reset(p, np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ConfigError, match="variant"):
        MFCSParams(K, T, Ts, np.full(3, 10.0), "pid")
    with pytest.raises(ConfigError, match="> 0"):
        MFCSParams(K, T, -Ts, np.full(3, 10.0))


def test_task_step_is_eq22_and_guards_singular_and_nan():
    kin, task = ArmKinematics(), CircleTask()
    p = TaskParams(kin, task, K, -0.8, np.full(3, 10.0))
    s = task_reset(p)
    q = kin.inverse(task.reference(1.3)[0]) + np.array([0.01, -0.02, 0.015])
    x_d, xdot_d = task.reference(1.3)
    np.testing.assert_allclose(task_step(p, s, 1.3, q), eq22_input(kin, K, -0.8, x_d, xdot_d, q), rtol=1e-12)
    u_safe = s.u_safe.copy()
    np.testing.assert_array_equal(task_step(p, s, 1.4, np.zeros(3)), u_safe)   # arm straight up: singular
    assert s.fault
    np.testing.assert_array_equal(task_step(p, s, np.nan, q), u_safe)


def test_mfcs_on_the_eq19_plant_tracks_the_circle_better_than_without():
    """The paper's Fig. 5 trend on its own eq. 19 plant: MFCS (T = 3) beats v = u, and the loop
    runs without a fault with noisy, quantised potentiometers."""
    mf = paper_model_file()
    plant = CompactPlant(mf.compact, input_limit=np.full(3, 10.0))
    kin, task = ArmKinematics(), CircleTask()
    q0 = kin.inverse(task.reference(0.0)[0])
    err = {}
    for variant, TT in (("none", 0.0), ("paper", 3.0)):
        ctrl = MFCSController(MFCSParams(K, np.full(3, TT), Ts, np.full(3, 10.0), variant),
                              TaskParams(kin, task, K, -0.8, np.full(3, 10.0)))
        res = run_loop(plant, ctrl, q0, 8.0, LoopConfig(gravity_compensation=0.0, sensor=PAPER_POTENTIOMETER),
                       np.random.default_rng(0))
        assert not res.diverged and not ctrl.fault
        x = kin.position(res.q)
        x_d, _ = task.reference(res.t)
        err[variant] = np.sum((x[:, [0, 2]] - x_d[:, [0, 2]]) ** 2)
    assert err["paper"] < 0.2 * err["none"]
