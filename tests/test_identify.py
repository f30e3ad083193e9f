"""Identification recovers known parameters from the simulator's logs, and says when it cannot."""

from __future__ import annotations

import json
import subprocess
import warnings
import sys
from pathlib import Path

import numpy as np
import pytest

from errors import ConfigError
from ident.compact_fit import fit_compact, read_terms
from ident.conditioning import Conditioning, condition
from ident.identify import IdentifyRequest, identify, truth_comparison
from ident.log_files import write_log
from ident.model_file import read_model_file
from ident.output_error import ExcitationWarning
from ident.rigid_fit import fit_rigid, robot_with
from ident.validation import errors, predict_rigid
from robot import load_robot
from sim.excitation import FourierTrajectory, random_fourier_trajectory
from sim.simulate import SimulateRequest, simulate

ROOT = Path(__file__).resolve().parent.parent
URDF = str(ROOT / "urdf" / "dd_arm.urdf")
#: the arm's designed excitation (``pipeline.py excite --urdf urdf/dd_arm.urdf -o urdf/dd_arm.excitation.json``)
EXCITATION = str(ROOT / "urdf" / "dd_arm.excitation.json")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Simulated logs of the paper's arm (module-wide: simulating is the slow part)."""
    d = tmp_path_factory.mktemp("logs")
    spec = {
        "clean_1k": SimulateRequest(duration=30.0, rate=1000.0, seed=1),
        "held_out": SimulateRequest(duration=20.0, rate=1000.0, seed=2),
        "noisy_held_out": SimulateRequest(duration=20.0, rate=1000.0, noise=True, velocity=False, seed=2),
        "noisy_16ms": SimulateRequest(duration=60.0, rate=62.5, noise=True, velocity=False, seed=0,
                                      trajectory=EXCITATION),
        "noisy_16ms_random": SimulateRequest(duration=60.0, rate=62.5, noise=True, velocity=False, seed=0),
        "noisy_1k": SimulateRequest(duration=30.0, rate=1000.0, noise=True, velocity=False, seed=1,
                                    trajectory=EXCITATION),
        "eq19_16ms": SimulateRequest(plant="eq19", duration=40.0, rate=62.5, seed=1),
    }
    out = {}
    for name, req in spec.items():
        log, _ = simulate(req)
        path = d / f"{name}.parquet"
        write_log(log, path)
        out[name] = (path, log)
    return out


def rigid_truth(log, conditioning=Conditioning()):
    robot = load_robot(URDF)
    fit = fit_rigid(robot, [condition(log, conditioning)], robot.actuators.input_gain)
    return fit, truth_comparison(fit, robot, robot_with(robot, fit.layout, fit.theta), log.metadata["truth"])


def test_clean_1khz_log_recovers_base_parameters_and_friction(logs):
    _, log = logs["clean_1k"]
    fit, truth = rigid_truth(log)
    assert truth["base_median_rel_error_ls"] < 0.01
    assert truth["base_median_rel_error_consistent"] < 0.01
    assert max(truth["friction_rel_error"]["viscous"]) < 0.03
    assert max(truth["friction_rel_error"]["coulomb"]) < 0.03
    assert truth["mass_matrix_median_rel_error"] < 0.01 and truth["gravity_median_rel_error"] < 0.01
    assert fit.ipopt["success"] and fit.consistent_cost < 1.001


def test_noisy_angle_only_logs_recover_the_dynamics_within_3_percent(logs):
    for name, limit in (("noisy_1k", 0.03), ("noisy_16ms", 0.03)):
        _, log = logs[name]
        assert log.dq is None
        _, truth = rigid_truth(log)
        assert truth["base_median_rel_error_consistent"] < limit, (name, truth)
        assert truth["mass_matrix_median_rel_error"] < limit and truth["gravity_median_rel_error"] < limit
        assert max(truth["friction_rel_error"]["viscous"]) < 0.03


def test_zero_order_hold_handling_removes_the_inertia_bias(logs):
    """At 16 ms, pairing u_k with the state at t_k inflates the inertias; midpoints do not."""
    _, log = logs["eq19_16ms"]
    terms = read_terms(ROOT / "urdf" / "dd_arm.compact.json", log.joint_names)
    true_inertia = np.array(log.metadata["truth"]["compact"]["inertia"])
    fits = {hold: fit_compact([condition(log, Conditioning(hold=hold))], terms, log.joint_names, "voltage").model
            for hold in ("zoh", "sample")}
    err = {h: np.abs(m.inertia[:2] - true_inertia[:2]) / true_inertia[:2] for h, m in fits.items()}
    assert np.all(err["zoh"] < 0.01)
    assert np.all(err["sample"] > 2 * err["zoh"]) and np.all(fits["sample"].inertia[:2] > true_inertia[:2])
    np.testing.assert_allclose(fits["zoh"].viscous, log.metadata["truth"]["compact"]["viscous"], rtol=0.01)
    np.testing.assert_allclose(fits["zoh"].coulomb, log.metadata["truth"]["compact"]["coulomb"], rtol=0.03)


def test_designed_excitation_beats_a_random_one_at_16ms(logs):
    _, designed = rigid_truth(logs["noisy_16ms"][1])
    _, random = rigid_truth(logs["noisy_16ms_random"][1])
    assert designed["base_median_rel_error_ls"] < 0.5 * random["base_median_rel_error_ls"]


def test_filtering_matters_on_noisy_angles(logs):
    _, log = logs["noisy_16ms"]
    _, filtered = rigid_truth(log)
    _, raw = rigid_truth(log, Conditioning(cutoff_hz=0.0))
    assert raw["mass_matrix_median_rel_error"] > 3 * filtered["mass_matrix_median_rel_error"]


def test_leaving_out_stuck_samples_improves_coulomb_friction(logs):
    """At rest friction is whatever holds the joint, not F sgn(0) = 0: keeping those samples biases F."""
    _, log = logs["clean_1k"]
    _, kept = rigid_truth(log, Conditioning(min_speed=0.0))
    _, dropped = rigid_truth(log)
    assert max(dropped["friction_rel_error"]["coulomb"]) < 0.2 * max(kept["friction_rel_error"]["coulomb"])
    assert dropped["base_median_rel_error_ls"] < 0.5 * kept["base_median_rel_error_ls"]


def test_identified_model_predicts_held_out_torque_as_well_as_the_truth(logs):
    """On noisy held-out data, per joint no worse than 1.05 times the true parameters through
    the same pipeline (against the logged input; within 10 % against its low-passed version)."""
    path, _ = logs["noisy_1k"]
    held, held_log = logs["noisy_held_out"]
    result = identify(IdentifyRequest(logs=(str(path),), urdf=URDF, validate=str(held)))
    assert result.validation.verdict == "pass" and result.validation.on == "held-out"
    robot, eq, layout = result.robot, result.check, result.rigid.layout
    truth = held_log.metadata["truth"]
    theta_true = np.concatenate([truth["inertial_parameters"], truth["armature"], truth["viscous"], truth["coulomb"]])
    gain = robot.actuators.input_gain
    for measured, limit in ((eq.u, 1.05), (eq.u_lowpass, 1.10)):
        rmse_true, _ = errors(predict_rigid(robot, layout, theta_true, eq), measured * gain, eq.mask)
        rmse_fit, _ = errors(predict_rigid(robot, layout, result.rigid.theta, eq), measured * gain, eq.mask)
        assert np.all(rmse_fit <= limit * rmse_true), rmse_fit / rmse_true


def test_a_log_that_does_not_move_a_joint_names_what_cannot_be_identified(tmp_path):
    robot = load_robot(URDF)
    traj = random_fourier_trajectory(robot.home, harmonics=4, period=5.0, seed=0)
    a, b = traj.a.copy(), traj.b.copy()
    a[2] = b[2] = 0.0  # joint 3 never moves
    frozen = FourierTrajectory(traj.q0, a * 0.3, b * 0.3, traj.base_frequency, traj.ramp)
    path = tmp_path / "frozen.json"
    path.write_text(json.dumps(frozen.to_dict()))
    log, _ = simulate(SimulateRequest(duration=10.0, rate=250.0, trajectory=str(path)))
    with pytest.raises(ConfigError, match="unidentifiable combinations: .*joint3"):
        fit_rigid(robot, [condition(log)], robot.actuators.input_gain)
    with pytest.raises(ConfigError, match="joint 'joint3': only 0 moving samples"):
        fit_compact([condition(log)], {}, robot.joint_names, "voltage")


def test_noisier_log_gets_the_smaller_weight(logs):
    robot = load_robot(URDF)
    eqs = [condition(logs["clean_1k"][1]), condition(logs["noisy_1k"][1])]
    fit = fit_rigid(robot, eqs, robot.actuators.input_gain, consistent=False)
    assert np.all(fit.weights[0] > fit.weights[1])


def test_cli_writes_model_json_urdf_and_report(logs, tmp_path):
    path, _ = logs["clean_1k"]
    held, _ = logs["held_out"]
    out = subprocess.run([sys.executable, str(ROOT / "pipeline.py"), "identify", str(path), "--urdf", URDF,
                          "--validate", str(held), "-o", str(tmp_path / "model.json"),
                          "--urdf-out", str(tmp_path / "arm_id.urdf"), "--report", str(tmp_path / "report")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "verdict: PASS" in out.stdout
    model = read_model_file(tmp_path / "model.json")
    assert model.source["method"] == "least-squares"
    np.testing.assert_allclose(model.nominal_K, [15.5, 15.5, 20.0], rtol=0.03)
    identified = model.rigid_robot()  # built from the exported URDF + the standard parameters
    exported = load_robot(tmp_path / "arm_id.urdf")
    truth = load_robot(URDF)
    for q in np.random.default_rng(0).uniform(-1, 1, size=(20, 3)):
        np.testing.assert_allclose(exported.mass_matrix(q), identified.mass_matrix(q), atol=1e-9)
        np.testing.assert_allclose(exported.mass_matrix(q), truth.mass_matrix(q), rtol=0.01, atol=1e-4)
        np.testing.assert_allclose(exported.gravity(q), truth.gravity(q), rtol=0.02, atol=2e-3)
    verdict = json.loads((tmp_path / "report" / "verdict.json").read_text())
    assert verdict["verdict"] == "pass" and verdict["physically_consistent"]
    assert (tmp_path / "report" / "prediction.png").stat().st_size > 10_000


def test_cli_refuses_bad_input_clearly(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "pipeline.py"), "identify", str(tmp_path / "none.csv"),
                          "--urdf", URDF, "-o", str(tmp_path / "m.json")], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and "none.csv" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "m.json").exists()


def test_auto_method_picks_output_error_for_slow_angle_only_logs(tmp_path):
    """A 16 ms angle-only log goes to output error (recorded in model.json with its reason);
    the result is physically consistent, beats the least squares it started from, and
    predicts held-out torque as well as the true parameters through the same pipeline."""
    paths = {}
    for name, seconds, seed, traj in (("train", 30.0, 5, EXCITATION), ("held", 15.0, 6, None)):
        log, _ = simulate(SimulateRequest(duration=seconds, rate=62.5, noise=True, velocity=False, seed=seed,
                                          trajectory=traj))
        paths[name] = tmp_path / f"{name}.parquet"
        write_log(log, paths[name])
        if name == "held":
            held_log = log
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        result = identify(IdentifyRequest(logs=(str(paths["train"]),), urdf=URDF, validate=str(paths["held"])))
    source = result.model_file.source
    assert source["method"] == "output-error" and source["method_requested"] == "auto"
    assert "16 ms" in source["method_reason"]
    assert set(source["output_error"]) == {"rigid"} and source["compact_method"] == "least-squares"
    assert source["output_error"]["rigid"]["std_ratio_to_least_squares"] < 0.6
    assert result.model_file.rigid_body["physically_consistent"]
    t = result.truth
    assert t["base_median_rel_error"] < 0.01 and t["base_median_rel_error"] < 0.5 * t["base_median_rel_error_ls"]
    assert t["base_median_rel_error_consistent"] < 0.01
    assert t["mass_matrix_median_rel_error"] < 0.01
    # the reported std is the output-error one (smaller than least squares' on these logs)
    std_oe = np.array(result.model_file.rigid_body["base_parameters"]["std"])
    assert np.all(np.isfinite(std_oe)) and np.all(std_oe > 0)
    # held-out torque prediction, against the true parameters through the same conditioning
    assert result.validation.verdict == "pass" and result.validation.on == "held-out"
    robot, eq, layout = result.robot, result.check, result.rigid.layout
    truth = held_log.metadata["truth"]
    theta_true = np.concatenate([truth["inertial_parameters"], truth["armature"], truth["viscous"], truth["coulomb"]])
    gain = robot.actuators.input_gain
    rmse_true, _ = errors(predict_rigid(robot, layout, theta_true, eq), eq.u * gain, eq.mask)
    rmse_id, _ = errors(predict_rigid(robot, layout, result.rigid.theta, eq), eq.u * gain, eq.mask)
    assert np.all(rmse_id <= 1.05 * rmse_true), rmse_id / rmse_true


def _identify_log(log, tmp_path, ignore: type[Warning] = Warning, **request):
    """``identify`` on ``log`` written to ``tmp_path``, warnings of class ``ignore`` silenced."""
    path = tmp_path / "log.parquet"
    write_log(log, path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ignore)
        return identify(IdentifyRequest(logs=(str(path),), urdf=URDF, **request))


def test_auto_keeps_least_squares_when_output_error_would_determine_less(tmp_path):
    """On the paper's arm the reversals carry the Coulomb terms; the scheduled friction cuts
    them out and its estimate is less well determined than least squares' (std ratio > 1):
    auto then keeps least squares and says why."""
    log, _ = simulate(SimulateRequest(duration=30.0, rate=62.5, noise=True, velocity=False, seed=5,
                                      trajectory=EXCITATION))
    result = _identify_log(log, tmp_path, friction_model="scheduled")
    source = result.model_file.source
    assert source["method"] == "least-squares" and source["method_requested"] == "auto"
    assert "scheduled friction" in source["method_reason"] and "less well than least squares" in source["method_reason"]
    assert source["output_error"] == {}
    assert result.model_file.rigid_body["physically_consistent"] and result.rigid.consistent_cost < 1.05


def test_auto_keeps_least_squares_when_output_error_does_not_converge(tmp_path, monkeypatch):
    """An output-error fit IPOPT did not finish (here: one iteration allowed) is not kept."""
    from ident import output_error

    real = output_error.identify_output_error
    monkeypatch.setattr(output_error, "identify_output_error", lambda *a, **k: real(*a, **{**k, "max_iter": 1}))
    log, _ = simulate(SimulateRequest(duration=20.0, rate=62.5, noise=True, velocity=False, seed=5,
                                      trajectory=EXCITATION))
    result = _identify_log(log, tmp_path)
    source = result.model_file.source
    assert source["method"] == "least-squares" and source["method_requested"] == "auto"
    assert "did not converge" in source["method_reason"] and "Maximum_Iterations_Exceeded" in source["method_reason"]
    assert result.model_file.rigid_body["physically_consistent"]


def test_explicit_output_error_refines_both_forms(tmp_path):
    log, _ = simulate(SimulateRequest(duration=20.0, rate=62.5, noise=True, velocity=False, seed=5,
                                      trajectory=EXCITATION))
    result = _identify_log(log, tmp_path, ExcitationWarning, method="output-error")
    source = result.model_file.source
    assert source["method"] == source["compact_method"] == "output-error"
    assert set(source["output_error"]) == {"rigid", "compact"}
    assert result.model_file.compact.std["method"] == "output-error"


def test_auto_method_keeps_least_squares_for_fast_logs_or_measured_velocity(logs):
    from ident.identify import choose_method

    assert choose_method([logs["noisy_1k"][1]])[0] == "least-squares"  # 1 kHz, angles only
    assert choose_method([logs["eq19_16ms"][1]])[0] == "least-squares"  # 16 ms with a velocity column
    assert choose_method([logs["noisy_16ms"][1]])[0] == "output-error"
    assert choose_method([logs["noisy_16ms"][1]], "least-squares") == ("least-squares", "requested")


def test_a_long_log_conditioned_in_pieces_gives_the_whole_log_fit(logs):
    """Long logs are conditioned piece by piece (bounded memory); the pieces join into the
    whole log's equations and the fits are the same."""
    from ident.compact_fit import fit_compact
    from ident.conditioning import ChunkedEquations, condition_long

    _, log = logs["noisy_1k"]
    whole = condition(log)
    chunked = condition_long(log, chunk=7000)
    assert isinstance(chunked, ChunkedEquations) and chunked.cutoff_hz == whole.cutoff_hz
    parts = list(chunked)
    assert len(parts) == 5
    for name in ("t", "q", "dq", "ddq", "u", "u_lowpass"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        # to rounding: a second difference at 1 kHz multiplies the spline solve's 1e-12 by 1e6
        np.testing.assert_allclose(joined, getattr(whole, name), rtol=0, atol=1e-8 * np.abs(getattr(whole, name)).max())
    np.testing.assert_array_equal(np.concatenate([p.mask for p in parts]), whole.mask)
    assert chunked.n_equations == whole.n_equations
    robot = load_robot(URDF)
    a = fit_rigid(robot, [whole], robot.actuators.input_gain, consistent=False)
    b = fit_rigid(robot, [chunked], robot.actuators.input_gain, consistent=False)
    np.testing.assert_allclose(b.beta, a.beta, rtol=1e-7, atol=1e-12)
    terms = read_terms(ROOT / "urdf" / "dd_arm.compact.json", log.joint_names)
    ca_, cb = (fit_compact([e], terms, log.joint_names, "voltage").model for e in (whole, chunked))
    np.testing.assert_allclose(cb.inertia, ca_.inertia, rtol=1e-7)
    assert not isinstance(condition_long(log), ChunkedEquations)  # short logs stay whole


def test_cli_friction_model_reaches_output_error_and_is_reported(tmp_path):
    log, _ = simulate(SimulateRequest(duration=10.0, rate=62.5, noise=True, velocity=False, seed=2,
                                      trajectory=EXCITATION))
    path = tmp_path / "log.parquet"
    write_log(log, path)
    out = subprocess.run([sys.executable, str(ROOT / "pipeline.py"), "identify", str(path), "--urdf", URDF,
                          "--method", "output-error", "--friction-model", "scheduled", "-o", str(tmp_path / "m.json")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "output error: scheduled Coulomb friction" in out.stdout and "of sample intervals cut" in out.stdout
    model = read_model_file(tmp_path / "m.json")
    assert model.source["output_error"]["rigid"]["friction"] == "scheduled"
    assert model.source["output_error"]["compact"]["friction"] == "scheduled"
