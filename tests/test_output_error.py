"""Output-error identification (issue 7): symbolic dynamics against Pinocchio, recovery of
known parameters from 16 ms closed-loop logs, friction smoothing, uncertainty, bad logs."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from errors import ConfigError
from ident.casadi_dynamics import aba_function, rnea_function
from ident.compact_fit import fit_compact, read_terms
from ident.conditioning import condition
from ident.output_error import ExcitationWarning, StiffModelError, identify_output_error
from ident.rigid_fit import fit_rigid
from sim.simulate import SimulateRequest, simulate

ROOT = Path(__file__).resolve().parent.parent

TRAJ = str(ROOT / "urdf" / "dd_arm.excitation.json")


def _log(plant="urdf", noise=True, duration=20.0, seed=3):
    return simulate(SimulateRequest(rate=62.5, noise=noise, velocity=False, duration=duration, trajectory=TRAJ,
                                    plant=plant, seed=seed))[0]


def _truth_beta(fit, log):
    t = log.metadata["truth"]
    theta = np.concatenate([t["inertial_parameters"], t["armature"], t["viscous"], t["coulomb"]])
    return fit.base.of(theta)


def _rel(beta, truth):
    sig = np.abs(truth) > 1e-4
    return np.abs(beta - truth)[sig] / np.abs(truth[sig])


@pytest.fixture(scope="module")
def noisy(arm):
    log = _log()
    fit = fit_rigid(arm, [condition(log)], arm.actuators.input_gain)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        oe = identify_output_error(arm, [log], fit, friction_smoothing=0.01)
        oe_steep = identify_output_error(arm, [log], fit, friction_smoothing=0.004)
    return log, fit, oe, oe_steep


def test_symbolic_dynamics_match_pinocchio(arm, rng):
    model = pin.Model(arm.model)
    fd, idf = aba_function(model), rnea_function(model)
    for _ in range(5):
        # random physically consistent bodies and armature, random state and torque
        for j in range(1, model.njoints):
            model.inertias[j] = pin.Inertia.Random()
        model.armature = rng.uniform(0.01, 0.5, arm.n)
        data = model.createData()
        pi = np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, model.njoints)])
        q, dq, tau, ddq = rng.normal(size=(4, arm.n))
        ddq_ca = np.asarray(fd(q, dq, tau, pi, model.armature)).ravel()
        np.testing.assert_allclose(ddq_ca, pin.aba(model, data, q, dq, tau), rtol=1e-9, atol=1e-9)
        tau_ca = np.asarray(idf(q, dq, ddq, pi)).ravel() + model.armature * ddq
        np.testing.assert_allclose(tau_ca, pin.rnea(model, data, q, dq, ddq), rtol=1e-9, atol=1e-9)


def test_rigid_recovery_noisy_closed_loop(noisy):
    """16 ms, potentiometer noise, no velocity, a tracking controller in the loop: the
    output-error estimate is within 1 % (median base parameter) and beats least squares."""
    log, fit, oe, _ = noisy
    truth = _truth_beta(fit, log)
    assert oe.ipopt["success"]
    med_oe, med_ls = np.median(_rel(oe.values, truth)), np.median(_rel(fit.beta, truth))
    assert med_oe < 0.01, med_oe
    assert med_oe < med_ls
    # no closed-loop bias beyond the noise: the errors are of the size of the standard deviations
    z = (oe.values - truth) / oe.std
    assert np.median(np.abs(z)) < 2.0, z
    # the residual is the sensor noise (0.5 mrad rms plus quantisation), not model error
    assert np.all(oe.rms < 1.0e-3)
    assert np.all(np.isfinite(oe.std)) and np.all(oe.std > 0)
    assert oe.theta is not None and np.allclose(fit.base.of(oe.theta), oe.values)


def test_friction_smoothing_effect_is_small(noisy):
    log, fit, oe, oe_steep = noisy
    change = np.abs(oe.values - oe_steep.values)
    assert np.median(change / np.abs(oe.values)) < 0.005
    # every parameter moves by less than its own standard deviation
    assert np.all(change < oe.std), change / oe.std


def test_rigid_recovery_clean(arm):
    log = _log(noise=False, duration=12.0)
    fit = fit_rigid(arm, [condition(log)], arm.actuators.input_gain)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        oe = identify_output_error(arm, [log], fit)
    truth = _truth_beta(fit, log)
    assert np.median(_rel(oe.values, truth)) < 0.01
    assert np.all(oe.rms < 5e-4)


def test_compact_recovery_eq19(arm):
    """The paper's eq. 19 plant (clean, 16 ms): inertia and viscous terms within 2 %."""
    log = _log(plant="eq19", noise=False, duration=12.0)
    terms = read_terms(ROOT / "urdf" / "dd_arm.compact.json", arm.joint_names)
    start = fit_compact([condition(log)], terms, arm.joint_names, "voltage")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        oe = identify_output_error(arm, [log], start, form="compact")
    true = log.metadata["truth"]["compact"]
    m = oe.compact
    np.testing.assert_allclose(m.viscous, true["viscous"], rtol=0.02)
    np.testing.assert_allclose(m.inertia, true["inertia"], rtol=0.05)
    assert m.std["method"] == "output-error"


def test_too_short_log_is_an_error(arm, noisy):
    log, fit, _, _ = noisy
    k = 40
    short = replace(log, t=log.t[:k], q=log.q[:k], input=log.input[:k], extra={})
    with pytest.raises(ConfigError, match="longer log"):
        identify_output_error(arm, [short], fit)


def test_still_joint_is_an_error(arm, noisy):
    log, fit, _, _ = noisy
    q = log.q.copy()
    q[:, 2] = q[0, 2]
    with pytest.raises(ConfigError, match="does not excite"):
        identify_output_error(arm, [replace(log, q=q)], fit)


def test_little_excitation_warns(arm, noisy):
    log, fit, _, _ = noisy
    k = 300  # under 5 s of the excitation: some base parameters are not determined
    short = replace(log, t=log.t[:k], q=log.q[:k], input=log.input[:k], extra={})
    with pytest.warns(ExcitationWarning, match="poorly"):
        identify_output_error(arm, [short], fit, max_iter=30)


def test_batches_carry_the_earlier_ones_as_a_prior(arm, noisy):
    """A log fitted batch after batch (bounded memory) gives the one-NLP estimate: each
    batch's Gaussian prior (estimate and Gauss-Newton information) stands for the others."""
    log, fit, oe, _ = noisy
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        split = identify_output_error(arm, [log], fit, friction_smoothing=0.01, window=5.0, batch=10.0)
        whole = identify_output_error(arm, [log], fit, friction_smoothing=0.01, window=5.0, batch=None)
    assert split.ipopt["batches"] == 2 and whole.ipopt["batches"] == 1
    assert np.all(np.abs(split.values - whole.values) < 0.1 * whole.std), (split.values - whole.values) / whole.std
    np.testing.assert_allclose(split.std, whole.std, rtol=0.05)


def test_consistent_set_from_the_output_error_estimate(arm, noisy):
    """The output-error estimate and its covariance go through the same physically
    consistent stage as least squares; the consistent set stays within the estimate's noise."""
    from ident.inertial_parameters import consistency_report
    from ident.rigid_fit import refit_from_estimate

    log, fit, oe, _ = noisy
    refit = refit_from_estimate(fit, oe.values, oe.cov, oe.measurements)
    assert refit.ipopt["success"]
    np.testing.assert_array_equal(refit.beta, oe.values)
    np.testing.assert_allclose(refit.ls.std, oe.std)
    inertial = refit.theta[refit.layout.blocks["inertial"]]
    assert not consistency_report(inertial, arm.body_names()).violations
    # Mahalanobis distance of the consistent base parameters from the estimate: within noise
    d = refit.beta_consistent - oe.values
    assert d @ np.linalg.solve(oe.cov, d) < oe.values.size


def test_rk4_substeps_follow_the_fastest_time_constant():
    from ident.output_error import auto_substeps

    # the paper's joint 3: 0.2 / 20 = 10 ms against 16 ms samples -> 4 steps of 4 ms
    assert auto_substeps(np.array([0.19, 0.16, 0.01]), 0.016) == 4
    assert auto_substeps(np.array([np.inf, np.inf]), 0.016) == 1  # undamped: the motion's own scale
    assert auto_substeps(np.array([0.01]), 0.001) == 1
    # the smooth friction near rest needs stability only: the paper's joint 3 (eps M / F =
    # 0.01 * 0.02 / 0.035 = 5.7 ms) does not add steps; a light wrist with large friction refuses
    assert auto_substeps(np.array([0.19, 0.16, 0.01]), 0.016, friction_time_constants=np.array([0.3, 0.2, 5.7e-3])) == 4
    with pytest.raises(StiffModelError, match="smooth Coulomb friction near rest"):
        auto_substeps(np.array([0.01]), 0.016, friction_time_constants=np.array([6.7e-5]))
    with pytest.raises(StiffModelError, match="viscous"):
        auto_substeps(np.array([1e-5]), 0.016)


def test_exponential_step_takes_the_damping_exactly(arm, noisy):
    """The step is fourth order; with the mean velocity feedback of the paper's arm (joint 3
    damped at 10 ms) one step per 16 ms sample is more accurate than the four classical RK4
    would need, against a fine reference on the warm-start states of a log."""
    import casadi as ca

    from ident.output_error import (
        _initial_states,
        _interval_inputs,
        _rigid_model,
        _step_function,
        auto_substeps,
        coulomb_schedule,
        velocity_feedback,
    )

    log, fit, _, _ = noisy
    n, Ts = arm.n, 0.016
    model = _rigid_model(arm, fit, arm.actuators.input_gain, 0.01)
    states = _initial_states(log, Ts)
    signs = coulomb_schedule(states, 0.05)
    keep = np.all(signs != 0, axis=1)   # the damping alone: no friction reversal inside a sample
    X = states[:-1][keep].T
    W = _interval_inputs(log, signs, 0, log.n_samples)[:, keep]
    zero = np.zeros(model.start.size)

    def run(substeps, feedback=None):
        step = _step_function(model, n, Ts, substeps, "scheduled", feedback=feedback)
        return np.asarray(step.map(X.shape[1])(X, W, zero))

    q, dq, w = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("w", 2 * n)
    acc = ca.Function("acc", [q, dq, w], [model.accel(q, dq, w[:n], w[n:], model.expand(ca.DM(model.start)))])

    def f(z):
        return np.vstack([z[n:], np.asarray(acc.map(X.shape[1])(z[:n], z[n:], W))])

    def rk4(substeps):
        z, h = X.copy(), Ts / substeps
        for _ in range(substeps):
            k1 = f(z)
            k2 = f(z + h / 2 * k1)
            k3 = f(z + h / 2 * k2)
            k4 = f(z + h * k3)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return z

    reference = run(64)
    np.testing.assert_allclose(rk4(64), reference, rtol=0, atol=1e-12)

    def err(Z):  # rad, rms over the angles
        return np.sqrt(np.mean((Z - reference)[:n] ** 2))

    assert 12 < err(run(4)) / err(run(8)) < 24   # fourth order: 16
    feedback, settle = velocity_feedback(model, states)
    assert feedback[2, 2] < -50 and auto_substeps(np.array([settle]), Ts) == 1  # -viscous / inertia: 1 / 10 ms
    one = err(run(1, feedback))
    assert one < 0.5 * err(rk4(4)) and one < 1e-8, (one, err(rk4(4)))  # measured 1e-9 and 7e-9


def test_scheduled_friction_is_exact_on_a_clean_log(arm):
    """Coulomb friction as the sign of the measured velocity, the unsure intervals cut out:
    no smoothing left, so a noise-free log is reproduced to the simulator's own accuracy
    (the smooth model's creep at rest costs it 1e-5 rad and a percent on a Coulomb term)."""
    log = _log(noise=False, duration=12.0)
    fit = fit_rigid(arm, [condition(log)], arm.actuators.input_gain)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        oe = identify_output_error(arm, [log], fit, friction="scheduled")
    truth = _truth_beta(fit, log)
    assert oe.friction == "scheduled" and oe.sign_violations == 0
    assert 0.05 < oe.cut_fraction < 0.5
    assert np.all(oe.rms < 1e-7), oe.rms
    assert np.max(_rel(oe.values, truth)) < 1e-3
    assert oe.to_dict()["friction"] == "scheduled"


def test_coulomb_schedule_cuts_reversals_and_stops():
    from ident.output_error import _windows, coulomb_schedule

    v = np.array([[0.5, 1.0], [0.3, 1.0], [0.01, 1.0], [-0.2, 1.0], [-0.4, 1.0], [-0.4, 0.0], [-0.4, 1.0]])
    state = np.hstack([np.zeros_like(v), v])
    signs = coulomb_schedule(state, margin=0.05)
    np.testing.assert_array_equal(signs, [[1, 1], [0, 1], [0, 1], [-1, 1], [-1, 0], [-1, 0]])
    # a log of 10 samples cut at intervals 1-2 (reversal) and 5: windows [0, 1], [3..5], [6..9];
    # the first has two samples only (its free initial state fits them): dropped
    log = replace(_log(noise=False, duration=1.0), t=np.arange(10) * 0.016)
    cuts = np.zeros(9, bool)
    cuts[[1, 2, 5]] = True
    assert _windows([log], None, 3, {0: cuts}) == [(0, 3, 3), (0, 6, 4)]
    assert _windows([log], None, 3) == [(0, 0, 10)]


def test_auto_friction_is_smooth_unless_rk4_cannot_integrate_it_or_the_joints_dwell_near_rest():
    from types import SimpleNamespace

    from ident.output_error import choose_friction

    paper = SimpleNamespace(time_constants=np.array([0.19, 0.16, 0.01]),
                            friction_time_constants=np.array([0.3, 0.2, 5.7e-3]))
    wrist = SimpleNamespace(time_constants=np.array([0.2, 0.016]), friction_time_constants=np.array([0.3, 1e-4]))
    assert choose_friction(paper, 0.016) == ("smooth", 4)
    assert choose_friction(wrist, 0.016) == ("scheduled", 3)   # the viscous 16 ms decay alone
    assert choose_friction(wrist, 0.016, "scheduled", substeps=5) == ("scheduled", 5)
    assert choose_friction(paper, 0.016, substeps=6) == ("smooth", 6)
    # joints that spend long near rest: tanh's creep would bias the smooth fit
    assert choose_friction(paper, 0.016, slow_fraction=0.1) == ("smooth", 4)
    assert choose_friction(paper, 0.016, slow_fraction=0.5) == ("scheduled", 4)
    assert choose_friction(paper, 0.016, "smooth", slow_fraction=0.5) == ("smooth", 4)
    with pytest.raises(StiffModelError, match="smooth Coulomb friction near rest"):
        choose_friction(wrist, 0.016, "smooth")
    with pytest.raises(StiffModelError, match="viscous"):
        choose_friction(SimpleNamespace(time_constants=np.array([1e-5]), friction_time_constants=np.array([1.0])),
                        0.016)
    with pytest.raises(ConfigError, match="unknown friction model"):
        choose_friction(paper, 0.016, "stribeck")


def test_smooth_friction_is_biased_where_a_joint_dwells_near_rest_and_auto_avoids_it(arm):
    """simulate's random trajectory keeps joint 3 under 0.05 rad/s most of the time (and stuck
    for a while): tanh's creep there biases the smooth fit of a noise-free log by several
    percent, while the scheduled model, which auto picks for such a log, stays exact."""
    log, loop = simulate(SimulateRequest(rate=62.5, noise=False, velocity=False, duration=20.0, plant="urdf", seed=3))
    assert np.mean(np.abs(loop.dq[:, 2]) < 0.05) > 0.5
    fit = fit_rigid(arm, [condition(log)], arm.actuators.input_gain, consistent=False)
    truth = _truth_beta(fit, log)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        smooth = identify_output_error(arm, [log], fit, friction="smooth")
        auto = identify_output_error(arm, [log], fit)
    assert np.median(_rel(smooth.values, truth)) > 0.01
    assert auto.friction == "scheduled"
    assert np.median(_rel(auto.values, truth)) < 1e-3
