"""Identification of a third-party arm, the UR5 of example-robot-data, from the paper's kind of
log: 16 ms (62.5 Hz), potentiometer angles (quantised, noisy), no velocity column.

Checked against the simulator's truth (the log's metadata). The thresholds come from 10
seeds of the same request (``python benchmarks/bench_identify.py --robot ur5 --rate 62.5
--seeds 10``); seed 0 is the one tested:

=========================================  =================  ==========
quantity (60 s log, least squares)         seeds 0-9          threshold
=========================================  =================  ==========
saturated samples                          0 (was 22-63 %)    1 %
base parameters, median rel. error (LS)    0.10 - 1.09 %      2 %
base parameters, consistent set            0.19 - 0.82 %      2 %
``M(q)``, median rel. error                0.16 - 1.49 %      3 %
``g(q)``, median rel. error                0.02 - 0.09 %      0.5 %
friction (truth 0), consistent set         <= 0.0065 N m(s)   0.03
=========================================  =================  ==========

The UR5's URDF has no friction, so its relative friction errors are meaningless; a second
log gives the simulated UR5 joint friction (``SimulateRequest.viscous``/``coulomb``) and
checks the least-squares friction within 3 % (seeds 0-5 of a 30 s log: at most 0.6 %; of
60 s logs, seeds 0-9: at most 1.3 %). "was" is the former tracker (diagonal gains on
``M(q0)``, ``--before``), whose log gave base-parameter errors of 32-76 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from ident.identify import IdentifyRequest, identify
from ident.log_files import write_log
from sim.simulate import SimulateRequest, simulate

UR5 = "example:ur5"
#: the issue's log: 60 s at 16 ms, potentiometer angles, no velocity column
REQUEST = SimulateRequest(urdf=UR5, plant="urdf", duration=60.0, rate=62.5, noise=True, velocity=False, seed=0)
#: an illustrative joint friction for the UR5 (N m s/rad, N m), which its URDF lacks
FRICTION = {"viscous": (5.0, 5.0, 3.0, 1.0, 1.0, 1.0), "coulomb": (6.0, 6.0, 4.0, 1.5, 1.5, 1.5)}


def _identify(request: SimulateRequest, path):
    log, loop = simulate(request)
    write_log(log, path)
    return log, loop, identify(IdentifyRequest(logs=(str(path),), urdf=UR5, method="least-squares"))


def _identify_by_output_error(log, path, **request):
    """``identify`` (default method: auto) on ``log`` written to ``path``, the excitation
    warnings on the UR5's poorly determined parameters silenced."""
    import warnings

    from ident.output_error import ExcitationWarning

    write_log(log, path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        return identify(IdentifyRequest(logs=(str(path),), urdf=UR5, **request))


@pytest.fixture(scope="module")
def stock(tmp_path_factory):
    return _identify(REQUEST, tmp_path_factory.mktemp("ur5") / "ur5_16ms.parquet")


@pytest.fixture(scope="module")
def with_friction(tmp_path_factory):
    request = SimulateRequest(**{**REQUEST.__dict__, "duration": 30.0, **FRICTION})
    return _identify(request, tmp_path_factory.mktemp("ur5") / "ur5_friction_16ms.parquet")


def test_the_16ms_excitation_log_stays_off_the_input_limit(stock):
    log, loop, _ = stock
    assert not loop.diverged and log.dq is None and log.metadata["sample_period"] == 0.016
    assert log.metadata["saturated_fraction"] < 0.01
    assert np.all(np.abs(log.input) <= np.array(log.metadata["truth"]["input_limit"]) + 1e-9)
    q_ref = np.column_stack([log.extra[f"q_ref{i + 1}"] for i in range(6)])
    assert np.sqrt(np.mean((loop.q - q_ref) ** 2, axis=0)).max() < 5e-3   # the tracker follows
    assert np.ptp(loop.q, axis=0).min() > 1.0                                # and it is a real excitation


def test_least_squares_recovers_the_ur5_from_noisy_16ms_angles(stock):
    _, _, result = stock
    truth = result.truth
    assert truth["base_parameters_compared"] >= 15
    assert truth["base_median_rel_error_ls"] < 0.02, truth
    assert truth["base_median_rel_error_consistent"] < 0.02, truth
    assert truth["mass_matrix_median_rel_error"] < 0.03, truth
    assert truth["gravity_median_rel_error"] < 0.005, truth
    lay, theta = result.rigid.layout, result.rigid.theta
    for kind in ("viscous", "coulomb"):   # the truth is zero: compare absolute values
        assert np.abs(theta[lay.blocks[kind]]).max() < 0.03, (kind, theta[lay.blocks[kind]])


def _ls_friction_errors(result, log):
    names = list(result.rigid.base.names)
    truth = log.metadata["truth"]
    return {kind: np.array([result.rigid.beta[names.index(f"{joint}.{kind}")] / truth[kind][i] - 1.0
                            for i, joint in enumerate(result.robot.joint_names)])
            for kind in ("viscous", "coulomb")}


def test_least_squares_recovers_the_ur5_friction_within_3_percent(with_friction):
    log, _, result = with_friction
    assert log.metadata["saturated_fraction"] < 0.01
    np.testing.assert_array_equal(log.metadata["truth"]["viscous"], FRICTION["viscous"])
    assert result.truth["base_median_rel_error_ls"] < 0.02, result.truth
    for kind, err in _ls_friction_errors(result, log).items():
        assert np.abs(err).max() < 0.03, (kind, err)


def test_physically_consistent_friction_within_3_percent(with_friction):
    """The consistent stage's regulariser scales friction by the data's estimate, not by the
    URDF's zero (with a 1e-2 floor it came out 2-16 % off where least squares was in 1.3 %)."""
    _, _, result = with_friction
    assert result.rigid.consistent_cost < 1.001
    for kind in ("viscous", "coulomb"):
        assert max(result.truth["friction_rel_error"][kind]) < 0.03


def test_friction_overrides_are_checked():
    from errors import ConfigError

    with pytest.raises(ConfigError, match="viscous friction .* give 6 finite values >= 0"):
        simulate(SimulateRequest(urdf=UR5, duration=0.1, viscous=(1.0, 2.0)))
    with pytest.raises(ConfigError, match="coulomb friction .* give 6 finite values >= 0"):
        simulate(SimulateRequest(urdf=UR5, duration=0.1, coulomb=(1.0, 1.0, 1.0, 1.0, 1.0, -1.0)))
    with pytest.raises(ConfigError, match="--plant urdf only"):
        simulate(SimulateRequest(plant="eq19", duration=0.1, viscous=(1.0, 1.0, 1.0)))


@pytest.mark.slow
def test_output_error_with_scheduled_friction_on_the_ur5_with_friction(with_friction, tmp_path):
    """The UR5's wrist (light links, 1.5 N m of Coulomb friction) makes the smooth friction
    of output error far too stiff for RK4 at 16 ms; auto then schedules the Coulomb sign from
    the measured velocity (no stiffness left) and improves on least squares."""
    log, _, _ = with_friction
    result = _identify_by_output_error(log, tmp_path / "ur5.parquet")
    source = result.model_file.source
    assert source["method"] == "output-error" and source["method_requested"] == "auto"
    oe = source["output_error"]["rigid"]
    assert oe["friction"] == "scheduled" and oe["sign_violations"] <= 3
    assert 0.05 < oe["cut_fraction"] < 0.5 and oe["std_ratio_to_least_squares"] < 0.5
    t = result.truth
    # least squares is good on this fast arm: on this log's median it ties (0.21 %, output
    # error 0.20 %), but output error's std is 4.6 times smaller and right (errors over std:
    # rms 1.01), where least squares' overstates its own errors (rms 0.44)
    assert t["base_median_rel_error"] < 0.01, t
    truth = log.metadata["truth"]
    theta = np.concatenate([truth["inertial_parameters"], truth["armature"], truth["viscous"], truth["coulomb"]])
    z = (result.rigid.beta - result.rigid.base.of(theta)) / result.rigid.ls.std
    assert 0.5 < np.sqrt(np.mean(z ** 2)) < 2.0, np.sqrt(np.mean(z ** 2))
    assert result.model_file.rigid_body["physically_consistent"] and result.rigid.consistent_cost < 1.05
    for kind in ("viscous", "coulomb"):
        assert max(t["friction_rel_error"][kind]) < 0.02, (kind, t["friction_rel_error"][kind])


def test_exponential_step_takes_a_wrist_damped_faster_than_rk4_could(tmp_path):
    """A wrist damped at 3 ms (5 N m s/rad on 0.016 kg m^2) would need 14 explicit RK4 steps
    per 16 ms sample; the exponential step takes the mean velocity feedback exactly, so
    output error integrates it in two and still beats least squares."""
    request = SimulateRequest(**{**REQUEST.__dict__, "duration": 12.0, **FRICTION,
                                 "viscous": FRICTION["viscous"][:5] + (5.0,)})
    log, _ = simulate(request)
    result = _identify_by_output_error(log, tmp_path / "ur5_damped.parquet")
    source = result.model_file.source
    assert source["method"] == "output-error", source["method_reason"]
    assert source["output_error"]["rigid"]["substeps"] <= 2
    t = result.truth
    assert t["base_median_rel_error"] < 0.5 * t["base_median_rel_error_ls"], t  # measured 0.18 % and 0.91 %
    assert t["friction_rel_error"]["viscous"][5] < 0.01, t["friction_rel_error"]


def test_auto_method_falls_back_to_least_squares_when_output_error_would_be_stiff(with_friction, tmp_path):
    """The smooth friction asked for on the UR5's wrist (1.5 N m on a light link: a 0.1 ms
    time constant near rest) is stiff for any explicit step: auto says so and uses least squares."""
    log, _, _ = with_friction
    path = tmp_path / "ur5_stiff.parquet"
    write_log(log, path)
    result = identify(IdentifyRequest(logs=(str(path),), urdf=UR5, friction_model="smooth"))
    source = result.model_file.source
    assert source["method"] == "least-squares" and source["method_requested"] == "auto"
    assert "output error refused" in source["method_reason"]
    assert "smooth Coulomb friction near rest" in source["method_reason"]
    assert result.model_file.rigid_body["physically_consistent"]


@pytest.mark.slow
def test_output_error_on_the_ur5_through_identify(tmp_path):
    """auto picks output error for the stock UR5 at 16 ms (no friction: not stiff); its
    covariance stays sane on an arm that is unstable open loop (undamped, under gravity),
    so the physically consistent stage keeps the estimate, far better than least squares."""
    log, _ = simulate(SimulateRequest(**{**REQUEST.__dict__, "duration": 20.0, "seed": 4}))
    result = _identify_by_output_error(log, tmp_path / "ur5.parquet")
    assert result.model_file.source["method"] == "output-error"
    t = result.truth
    assert t["base_median_rel_error"] < 0.2 * t["base_median_rel_error_ls"], t
    assert t["base_median_rel_error_consistent"] < 0.5 * t["base_median_rel_error_ls"], t
    assert result.rigid.consistent_cost < 1.05 and result.model_file.rigid_body["physically_consistent"]
    assert np.all(np.linalg.eigvalsh(result.rigid.ls.cov) > 0)
    assert t["mass_matrix_median_rel_error"] < 0.01
