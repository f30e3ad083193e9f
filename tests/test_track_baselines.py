"""Baselines (control/baselines.py) and the certified design on the task: the sampled joint loop
against the synthesis certificate, the pole placement, the laws by hand, the auto-T target."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from control.baselines import (ComputedTorque, JointPID, joint_reference, pid_gains, sampled_joint_loop,
                               tune_joint, WN_FACTOR)
from control.design import DesignRequest, evaluate_T, sensor_noise_rms
from control.track import PAPER_IP, TrackRequest, track
from control.tracking import ArmKinematics, CircleTask
from ident.model_file import ModelFile, paper_model_file
from sim.loop import PAPER_POTENTIOMETER
from sim.plant import CompactPlant

Ts = 0.016
NOISE = sensor_noise_rms(PAPER_POTENTIOMETER.resolution, PAPER_POTENTIOMETER.noise_std)


def test_sampled_joint_loop_matches_the_certificate_on_the_mfcs_equivalent_pid():
    """Eq. 23 + linearised eq. 22 is the PID Kp = K (T - U), Ki = -K U T, Kd = K; on a diagonal eq. 19
    family (no configuration terms) control.design's sampled loop must give the same numbers."""
    paper = paper_model_file()
    mf = ModelFile("voltage", paper.joint_names, replace(paper.compact, terms=()), paper.nominal_K)
    T, U, K = np.array([10.0, 20.0, 15.0]), -0.8, paper.nominal_K
    cert = evaluate_T(mf, DesignRequest(family="compact", angles=1, radii=(0.0,)), T)
    A, B = paper.compact.inertia, paper.compact.viscous
    for i in range(3):
        loop = sampled_joint_loop(A[i], B[i], K[i] * (T[i] - U), -K[i] * U * T[i], K[i], Ts)
        assert loop.stable
        assert loop.Ms == pytest.approx(cert.Ms[i], rel=2e-3)
        assert loop.noise_gain == pytest.approx(cert.noise_gain[i], rel=1e-6)
        assert NOISE * loop.noise_input == pytest.approx(cert.noise_v_rms[i], rel=1e-6)


@pytest.mark.parametrize("A, B, wn", [(3.0, 15.5, 8.0), (0.2, 20.0, 20.0), (0.2, 20.0, 60.0)])
def test_pid_gains_place_the_closed_loop_poles(A, B, wn):
    Kp, Ki, Kd = pid_gains(A, B, wn)
    poles = np.sort(np.roots([A, B + Kd, Kp, Ki]).real)
    if B >= 3 * A * wn:   # double pole at wn, the third at B/A - 2 wn
        np.testing.assert_allclose(poles, np.sort([-wn, -wn, -(B / A - 2 * wn)]), rtol=1e-5)
    else:
        np.testing.assert_allclose(poles, [-wn, -wn, -wn], rtol=1e-4)


def test_tuning_stops_where_a_criterion_first_fails():
    g = tune_joint(3.0, 15.5, Ts, noise_rms=NOISE, v_budget=8.5)
    assert g.loop.stable and g.loop.Ms <= 2 and g.loop.noise_gain <= 1 and 3 * NOISE * g.loop.noise_input <= 8.5
    above = sampled_joint_loop(3.0, 15.5, *pid_gains(3.0, 15.5, g.wn * WN_FACTOR), Ts)
    assert 3 * NOISE * above.noise_input > 8.5 and "noise input" in g.bound
    nominal = tune_joint(3.0, 15.5, Ts)          # without the noise criterion the margin binds, higher up
    assert nominal.wn > g.wn and "|S|" in nominal.bound


def test_joint_reference_is_the_inverse_kinematics_of_the_circle():
    kin, task = ArmKinematics(), CircleTask()
    t = np.linspace(0.0, task.period, 9)
    q, qd, qdd = joint_reference(kin, task, t)
    q_ik, qd_j = task.joint_reference(kin, t)                # qdot = J^-1 xdot_d
    np.testing.assert_allclose(q, q_ik, atol=1e-14)
    np.testing.assert_allclose(qd, qd_j, atol=1e-9)
    # and the acceleration: J qdd + Jdot qd = xddot_d = -r w^2 (sin, 0, cos)
    h = 1e-5
    for k in (1, 4, 7):
        Jdot = (kin.jacobian(q[k] + h * qd[k]) - kin.jacobian(q[k] - h * qd[k])) / (2 * h)
        xdd = -task.radius * task.omega**2 * np.array([np.sin(task.omega * t[k]), 0.0, np.cos(task.omega * t[k])])
        np.testing.assert_allclose(kin.jacobian(q[k]) @ qdd[k] + Jdot @ qd[k], xdd, atol=1e-9)


def test_pid_and_computed_torque_laws_by_hand():
    kin, task = ArmKinematics(), CircleTask()
    mf = paper_model_file()
    A, B, C = mf.compact.inertia, mf.compact.viscous, mf.compact.coulomb
    tuning = tuple(tune_joint(float(a), float(b), Ts) for a, b in zip(A, B))
    Kp, Ki, Kd = (np.array([getattr(g, k) for g in tuning]) for k in ("Kp", "Ki", "Kd"))
    pid = JointPID(kin, task, mf.nominal_K, tuning, Ts, np.full(3, 1e3))
    ct = ComputedTorque(kin, task, CompactPlant(mf.compact), tuning, Ts, np.full(3, 1e3))
    q0 = joint_reference(kin, task, 0.0)[0]
    rng = np.random.default_rng(1)
    qs = q0 + rng.normal(0, 1e-3, (6, 3))
    for ctrl in (pid, ct):
        ctrl.reset(q0)
    integ, prev = np.zeros(3), q0
    for k, q in enumerate(qs):
        qr, qdr, qddr = joint_reference(kin, task, k * Ts)
        e, w = qr - q, (q - prev) / Ts
        integ = integ + Ts * e
        prev = q
        v_pid = mf.nominal_K * qdr + Kp * e + Ki * integ + Kd * (qdr - w)
        # eq. 19 model: A a + B qdot_ref + C sgn(qdot_ref) with a = qddot_ref + (PID gains / A) on the error
        v_ct = A * qddr + Kd * (qdr - w) + Kp * e + Ki * integ + B * qdr + C * np.sign(qdr)
        np.testing.assert_allclose(pid.step(k, k * Ts, q), v_pid, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(ct.step(k, k * Ts, q), v_ct, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("plant", ["eq19", "urdf"])
def test_baselines_track_the_circle_on_both_plants(plant):
    for baseline in ("pid", "ct"):
        s = track(TrackRequest(plant=plant, baseline=baseline)).summary
        assert not s["diverged"] and s["Ip"] < 1e-4 and not s["saturated"]
        assert s["controller"].startswith("joint PID" if baseline == "pid" else "computed torque")


# --------------------------------------------------------------------------- the target
@pytest.fixture(scope="module")
def auto_controller(tmp_path_factory):
    """controller.json from ``synthesize --T auto`` on the paper's model.json."""
    from control.controller_file import write_controller_file
    from control.design import synthesize

    path = tmp_path_factory.mktemp("auto") / "controller.json"
    write_controller_file(synthesize(paper_model_file(), DesignRequest()), path)
    return path


@pytest.mark.parametrize("plant", ["eq19", "urdf"])
def test_auto_T_with_noise_and_the_input_limit_is_ten_times_below_the_papers_best(auto_controller, plant):
    from control.controller_file import read_controller_file

    cf = read_controller_file(auto_controller)
    assert cf.accepted and cf.doc["filter"]["choice"] == "auto"
    noisy = track(TrackRequest(controller=str(auto_controller), plant=plant, noise=True))
    clean = track(TrackRequest(controller=str(auto_controller), plant=plant))
    s = noisy.summary
    assert not s["diverged"] and not s["saturated"] and max(s["input_peak_V"]) < 10.0
    assert s["Ip"] < PAPER_IP[3.0] / 10
    # the certificate's noise predictions hold in the simulation (noisy run less the clean one)
    joints = cf.doc["certificate"]["discrete"]["joints"]
    dv = np.sqrt(np.mean((noisy.loop.u - clean.loop.u) ** 2, axis=0))
    dq = np.sqrt(np.mean((noisy.loop.q - clean.loop.q) ** 2, axis=0)) / NOISE
    for i, name in enumerate(cf.joint_names):
        assert dv[i] <= 1.1 * joints[name]["noise_input_rms_V"]
        assert dq[i] <= 1.1 * joints[name]["noise_gain"] <= 1.1
