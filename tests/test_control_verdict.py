"""The discrete-time verdict against simulation: what the certificate refuses diverges or rings
on the plants of ``sim``; what it accepts does neither. Also: the continuous propositions accept
a T that the sampled loop (and the simulator) shows to be unstable."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from control.design import DesignRequest, build_evaluator
from control.robust import certify_continuous
from control.runtime import MFCSController, MFCSParams, TaskParams
from control.tracking import ArmKinematics, CircleTask
from ident.model_file import ModelFile, paper_model_file
from sim.loop import LoopConfig, run_loop
from sim.plant import CompactPlant, RigidBodyPlant

Ts = 0.016
U = -0.8


@pytest.fixture(scope="module")
def paper():
    return paper_model_file()


@pytest.fixture(scope="module")
def compact_ev(paper):
    mf = ModelFile("voltage", paper.joint_names, paper.compact, paper.nominal_K)
    ev, kin, _ = build_evaluator(mf, DesignRequest(angles=4, radii=(0.0, 1.0)))
    return ev


def ringing(x: np.ndarray, level: float = 0.05) -> int:
    """Zero crossings of ``x - x_final`` after which the deviation still exceeds ``level`` of its peak."""
    d = x - x[-1]
    big = np.abs(d) > level * np.abs(d).max()
    cross = np.flatnonzero(np.sign(d[1:]) * np.sign(d[:-1]) < 0)
    return int(sum(big[c + 1:].any() for c in cross))


def chatter(v: np.ndarray) -> np.ndarray:
    """RMS of the second difference: sample-to-sample oscillation, blind to a slow drift (V)."""
    return np.sqrt(np.mean(np.diff(v, 2, axis=0) ** 2, axis=0))


def step_response(plant, K, T, q0, n_samples=300, limit=np.inf, saturate=False, gravity=0.0):
    """A 0.1 V step of the model input at sample 10 on every joint, the outer loop holding q0."""
    p = MFCSParams(K, np.asarray(T, float), Ts, np.full(3, limit))
    ctrl = MFCSController(p, lambda k, t, q: U * K * (q - q0) + (0.1 if k >= 10 else 0.0))
    return run_loop(plant, ctrl, q0, (n_samples - 1) * Ts,
                    LoopConfig(sample_period=Ts, gravity_compensation=gravity, saturate=saturate))


def frictionless(paper):
    return CompactPlant(replace(paper.compact, coulomb=np.zeros(3)))


def test_accepted_T_neither_diverges_nor_rings(paper, compact_ev):
    lo = compact_ev.evaluate(np.full(3, 1.0), full=True)
    assert lo.ok
    from control.design import _search
    T, _, final, _ = _search(compact_ev, 0.05, 1000.0, [])
    assert final.ok
    res = step_response(frictionless(paper), paper.nominal_K, T, compact_ev.q_start)
    assert not res.diverged
    assert max(ringing(res.u_cmd[10:, i]) for i in range(3)) <= 1


def test_T_refused_for_its_margin_rings(paper, compact_ev):
    T = np.array([100.0, 100.0, 130.0])
    e = compact_ev.evaluate(T, full=True)
    assert e.spectral_radius < 1 and not e.ok and np.all(e.Ms > 2)
    res = step_response(frictionless(paper), paper.nominal_K, T, compact_ev.q_start)
    assert not res.diverged
    rings = [ringing(res.u_cmd[10:, i]) for i in range(3)]
    assert min(rings) >= 3, rings


def test_T_refused_as_unstable_diverges_though_the_continuous_propositions_accept_it(paper, compact_ev):
    T = np.array([5.0, 5.0, 250.0])
    e = compact_ev.evaluate(T, full=True)
    assert e.spectral_radius > 1.05 and e.rho_joint == 2
    assert any("unstable" in m for m in e.failures[2])
    cont = certify_continuous(compact_ev.family, "paper", paper.nominal_K, T, U)
    assert cont.stable and cont.props["prop1"].holds and cont.props["rosenbrock"].holds
    q0 = compact_ev.q_start
    res = step_response(frictionless(paper), paper.nominal_K, T, q0, 200)
    assert res.diverged
    # with the amplifier's +-10 V it cannot blow up: it rings at the limit for good
    sat = CompactPlant(replace(paper.compact, coulomb=np.zeros(3)), input_limit=np.full(3, 10.0))
    res = step_response(sat, paper.nominal_K, T, q0, 300, limit=10.0, saturate=True)
    assert np.ptp(res.u[-60:, 2]) > 10.0 and ringing(res.u_cmd[10:, 2]) > 100
    # with eq. 19's Coulomb friction the instability becomes a stick-slip limit cycle that never settles
    res = step_response(CompactPlant(paper.compact), paper.nominal_K, T, q0, 300)
    assert ringing(res.u_cmd[10:, 2]) > 100 and chatter(res.u_cmd[-60:, 2]) > 1e-2
    ok = step_response(CompactPlant(paper.compact), paper.nominal_K, [20.0, 20.0, 15.0], q0, 300)
    assert chatter(ok.u_cmd[-60:]).max() < 1e-4


def test_verdicts_hold_on_the_rigid_body_arm(paper):
    """The same on Pinocchio's arm (M(q) with its coupling, eq. 16 gravity cancellation)."""
    ev, kin, robot = build_evaluator(paper, DesignRequest(angles=4, radii=(0.0, 1.0)))
    K = paper.nominal_K
    q0 = ev.q_start
    T_ok = np.array([20.0, 25.0, 15.0])
    assert ev.evaluate(T_ok, full=True).ok
    res = step_response(RigidBodyPlant(robot), K, T_ok, q0, 200, gravity=1.0)
    assert not res.diverged and max(ringing(res.u_cmd[10:, i]) for i in range(3)) <= 1
    T_ring = np.array([100.0, 100.0, 15.0])
    e = ev.evaluate(T_ring, full=True)
    assert e.spectral_radius < 1 and np.all(e.Ms[:2] > 2)
    res = step_response(RigidBodyPlant(robot), K, T_ring, q0, 200, gravity=1.0)
    assert min(ringing(res.u_cmd[10:, i]) for i in range(2)) >= 3
    T_bad = np.array([20.0, 25.0, 250.0])
    assert ev.evaluate(T_bad).spectral_radius > 1
    no_friction = robot.with_actuators(replace(robot.actuators, coulomb=np.zeros(3)))
    res = step_response(RigidBodyPlant(no_friction), K, T_bad, q0, 120, gravity=1.0)
    assert res.diverged


def test_task_input_prediction_matches_the_nonlinear_simulation(paper, compact_ev):
    """Criterion 4's linear task run against the eq. 19 plant with Coulomb friction and its
    configuration terms, one full turn of the circle, noise-free."""
    T = np.array([20.0, 20.0, 15.0])
    e = compact_ev.evaluate(T, full=True)
    kin, task = ArmKinematics(), CircleTask()
    K = paper.nominal_K
    ctrl = MFCSController(MFCSParams(K, T, Ts, np.full(3, 1e3)), TaskParams(kin, task, K, U, np.full(3, 1e3)))
    res = run_loop(CompactPlant(paper.compact), ctrl, compact_ev.q_start, task.period,
                   LoopConfig(gravity_compensation=0.0, saturate=False))
    peak = np.abs(res.u_cmd).max(axis=0)
    np.testing.assert_allclose(e.v_task, peak, rtol=0.15)
