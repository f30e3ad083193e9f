"""The tracking experiment (control/track.py): the score, the controller law, the paper's ordering,
robustness to a gravity residual, divergence as a verdict, the run log, the plant and step size."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from control.track import (PAPER_IP, Eq19Plant, PlantChange, TrackRequest, build_track_plant,
                           compile_config_torque, performance_index, track)
from control.tracking import CircleTask
from errors import ConfigError
from ident.log_files import read_log, write_log
from robot.compact import ConfigTerm, paper_eq19
from sim.plant import CompactPlant

Ts = 0.016
TASK = CircleTask()


def circle(k: np.ndarray, task: CircleTask = TASK, radius: float | None = None, lag: float = 0.0) -> np.ndarray:
    """(len(k), 3) points of the circle at t = k Ts - lag, written out from section 4."""
    r = task.radius if radius is None else radius
    ph = task.omega * (k * Ts - lag)
    a, b, c = task.centre
    return np.column_stack([a + r * np.sin(ph), np.full(k.shape, b), c + r * np.cos(ph)])


# --------------------------------------------------------------------------- Ip on synthetic traces
def test_paper_case_sums_1964_samples():
    assert TASK.samples(Ts) == 1963                      # floor(2 pi / (0.2 * 0.016)) = floor(1963.5)


def test_Ip_is_zero_on_the_circle():
    assert performance_index(circle(np.arange(1964)), TASK, Ts) == pytest.approx(0.0, abs=1e-28)


def test_Ip_of_a_constant_offset_is_N_plus_one_times_its_square():
    x = circle(np.arange(1964)) + np.array([0.002, 0.0, -0.001])
    assert performance_index(x, TASK, Ts) == pytest.approx(1964 * (0.002**2 + 0.001**2), rel=1e-12)


def test_Ip_of_a_wider_circle_is_the_radial_error_squared():
    x = circle(np.arange(1964), radius=0.053)
    assert performance_index(x, TASK, Ts) == pytest.approx(1964 * 0.003**2, rel=1e-12)


def test_Ip_of_a_time_lag_is_the_chord_squared():
    lag = 0.5   # s behind: every point is off by the chord 2 r sin(w lag / 2)
    x = circle(np.arange(1964), lag=lag)
    chord = 2 * TASK.radius * np.sin(TASK.omega * lag / 2)
    assert performance_index(x, TASK, Ts) == pytest.approx(1964 * chord**2, rel=1e-12)


def test_Ip_ignores_Y_and_samples_after_N():
    x = circle(np.arange(3000))
    x[:, 1] += 0.01                 # Y is not in the index
    x[1964:] += 0.5                 # nor is anything after k = N
    assert performance_index(x, TASK, Ts) == pytest.approx(0.0, abs=1e-28)


def test_Ip_of_a_later_turn_keeps_the_reference_phase():
    x = circle(np.arange(4000))
    assert performance_index(x, TASK, Ts, start=1963) == pytest.approx(0.0, abs=1e-26)
    x[1963:3927, 0] += 0.001
    assert performance_index(x, TASK, Ts, start=1963) == pytest.approx(1964 * 1e-6, rel=1e-9)


def test_Ip_refuses_less_than_a_turn():
    with pytest.raises(ConfigError, match="k = 0..1963"):
        performance_index(circle(np.arange(1000)), TASK, Ts)


# --------------------------------------------------------------------------- the controller law by hand
def eq22_by_hand(q: np.ndarray, t: float, K: np.ndarray, U: float) -> np.ndarray:
    """Eq. 22 with the Jacobian of PAPER_NOTES section 3 written out (l2 = 0.30, l3 = 0.20 m)."""
    l2, l3 = 0.30, 0.20
    t1, t2, t3 = q
    p = l2 * np.sin(t2) + l3 * np.sin(t2 + t3)
    Z = l2 * np.cos(t2) + l3 * np.cos(t2 + t3)
    x = np.array([p * np.cos(t1), p * np.sin(t1), Z])
    J = np.array([[-p * np.sin(t1), Z * np.cos(t1), l3 * np.cos(t2 + t3) * np.cos(t1)],
                  [p * np.cos(t1), Z * np.sin(t1), l3 * np.cos(t2 + t3) * np.sin(t1)],
                  [0.0, -p, -l3 * np.sin(t2 + t3)]])
    w, r = 0.2, 0.05
    xd = np.array([0.30 + r * np.sin(w * t), 0.10, r * np.cos(w * t)])
    xd_dot = np.array([r * w * np.cos(w * t), 0.0, -r * w * np.sin(w * t)])
    phi = x - xd
    return K * np.linalg.solve(J, U * phi + xd_dot)     # u = [J K^-1]^-1 (U phi - Q), Q = -xd_dot


@pytest.mark.parametrize("variant", ["paper", "exact", "none"])
def test_controller_law_is_eq22_and_eq23_written_out_by_hand(variant):
    req = TrackRequest(noise=True, seed=3, periods=0.012) if variant != "none" else \
        TrackRequest(noise=True, seed=3, periods=0.012, no_mfcs=True)
    if variant == "exact":
        req = replace(req, variant="exact")
    log = track(req).log
    K, U, T = np.array([15.5, 15.0, 20.0]), -0.8, 3.0
    q_meas = log.q
    q_prev = np.array([log.extra[f"q_true{i + 1}"][0] for i in range(3)])   # reset at the true start
    integ = np.zeros(3)
    assert q_meas.shape[0] >= 20
    for k in range(q_meas.shape[0]):
        u = eq22_by_hand(q_meas[k], k * Ts, K, U)
        thd = (q_meas[k] - q_prev) / Ts                  # thd_k from the last two sampled angles
        e = u - K * thd                                  # e_k = u_k - K thd_k
        integ = integ + Ts * e                           # I_k = I_k-1 + Ts e_k
        v = {"paper": e + T * integ, "exact": u + T * integ, "none": u}[variant]
        q_prev = q_meas[k]
        np.testing.assert_allclose([log.extra[f"u{i + 1}"][k] for i in range(3)], u, rtol=0, atol=1e-11)
        np.testing.assert_allclose(log.input[k], v, rtol=0, atol=1e-10)   # eq. 19: no eq. 16 term, no clip


# --------------------------------------------------------------------------- the paper's case
@pytest.fixture(scope="module")
def paper_runs():
    return {T: track(TrackRequest(no_mfcs=True) if T is None else TrackRequest(T=T)) for T in (None, 2.0, 3.0)}


def test_ordering_no_mfcs_above_T2_above_T3_on_the_paper_case(paper_runs):
    ip = {T: r.Ip for T, r in paper_runs.items()}
    assert ip[None] > ip[2.0] > ip[3.0] > 0
    assert ip[None] / ip[3.0] > 10                       # MFCS helps by more than an order of magnitude
    for T, value in ip.items():                          # and each is the paper's order of magnitude
        assert PAPER_IP[T] / 3 < value < 3 * PAPER_IP[T]
    for r in paper_runs.values():
        assert not r.diverged and not r.summary["saturated"]
        assert r.summary["paper_Ip"] == PAPER_IP[None if r.request.no_mfcs else r.request.T]


def test_mfcs_beats_no_mfcs_under_a_gravity_residual(paper_runs):
    none = track(TrackRequest(no_mfcs=True, gravity_residual=1.0)).Ip
    mfcs = track(TrackRequest(T=3.0, gravity_residual=1.0)).Ip
    assert none > 5 * paper_runs[None].Ip                # the uncancelled gravity hurts eq. 22 alone ...
    assert mfcs < 1.5 * paper_runs[3.0].Ip               # ... and hardly touches MFCS
    assert none / mfcs > 100


def test_mfcs_beats_no_mfcs_when_eq16_is_imperfect_on_the_rigid_arm():
    none = track(TrackRequest(no_mfcs=True, plant="urdf", gravity_compensation=0.5)).Ip
    mfcs = track(TrackRequest(T=3.0, plant="urdf", gravity_compensation=0.5)).Ip
    assert none / mfcs > 20


# --------------------------------------------------------------------------- divergence
@pytest.mark.parametrize("request_", [TrackRequest(U=0.8), TrackRequest(T=1000.0)], ids=["U>0", "T=1000"])
def test_a_diverging_configuration_is_reported_as_diverged(request_, tmp_path):
    r = track(request_)
    s = r.summary
    assert r.diverged and s["Ip"] is None and s["Ip_rms_error_m"] is None
    assert "left the path" in s["diverged_reason"] and s["t_diverged_s"] > 0
    json.dumps(s, allow_nan=False)                       # strict JSON: no inf, no NaN
    write_log(r.log, tmp_path / "run.parquet")           # and the run log is still a valid log
    assert read_log(tmp_path / "run.parquet").metadata["summary"]["diverged"] is True


def test_a_short_run_has_no_Ip_but_is_not_a_failure():
    s = track(TrackRequest(periods=0.1)).summary
    assert s["Ip"] is None and not s["diverged"]


# --------------------------------------------------------------------------- the run log
@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_run_log_round_trips_through_read_log_with_the_task_columns(paper_runs, tmp_path, arm, suffix):
    from viz.paths import tool_paths

    r = paper_runs[3.0]
    path = write_log(r.log, tmp_path / f"run{suffix}")
    log = read_log(path)
    for col in ("x", "y", "z", "x_ref", "y_ref", "z_ref", "q_ref1", "q_ref2", "q_ref3", "u1", "error"):
        assert col in log.extra
    assert log.input_kind == "voltage" and log.metadata["units"]["x"] == "m"
    assert log.metadata["Ip"] == r.Ip and log.metadata["summary"]["Ip"] == r.Ip
    # Ip again from the file's own columns (world frame = shoulder frame + (0, 0, 0.78))
    x = np.column_stack([log.extra["x"], log.extra["y"], log.extra["z"] - 0.78])
    assert performance_index(x, TASK, Ts) == pytest.approx(r.Ip, rel=1e-12)
    # the true tool position agrees with Pinocchio's forward kinematics of the true angles
    q_true = np.column_stack([log.extra[f"q_true{i + 1}"] for i in range(3)])
    fk = np.array([arm.frame_position(q, "tool") for q in q_true[::97]])
    np.testing.assert_allclose(fk, np.column_stack([log.extra[c] for c in ("x", "y", "z")])[::97], atol=1e-12)
    # review reads it: both paths from the log's columns, no note about a mismatch with FK of q
    paths = tool_paths(log, arm)
    assert paths.actual_source == "log columns x, y, z" and paths.desired_source.startswith("log columns x_ref")
    assert not paths.notes


# --------------------------------------------------------------------------- plant and integration
def test_eq19_plant_equals_the_simulators_compact_plant(rng):
    model = paper_eq19()
    fast, ref = Eq19Plant(model, model, np.full(3, 10.0)), CompactPlant(model, np.full(3, 10.0))
    for q, dq, tau in zip(rng.normal(0, 2, (50, 3)), rng.normal(0, 1, (50, 3)), rng.normal(0, 3, (50, 3))):
        np.testing.assert_allclose(fast.bias(q, dq), ref.bias(q, dq), rtol=0, atol=1e-15)
        np.testing.assert_allclose(fast.gravity(q), ref.gravity(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(fast.free_acceleration(q, dq, tau), ref.free_acceleration(q, dq, tau), atol=1e-14)
        np.testing.assert_allclose(fast.mass_matrix(q), ref.mass_matrix(q))


def test_compiled_configuration_terms_fall_back_where_scalar_math_cannot_go():
    m = replace(paper_eq19(), terms=(ConfigTerm(0, "sqrt(q1)", 0.5), ConfigTerm(2, "sign(q2) * q3**2", -1.0)))
    f = compile_config_torque(m)
    for q in (np.array([0.4, -0.2, 1.5]), np.array([-0.4, 0.0, 2.0])):   # sqrt(-0.4): numpy's nan, not a crash
        with np.errstate(invalid="ignore"):
            np.testing.assert_allclose(f(q), m.config_torque(q), rtol=0, atol=1e-15, equal_nan=True)


def test_parameter_changes_change_the_truth_but_not_eq16(arm):
    plant = build_track_plant(TrackRequest(plant="urdf", payload=0.2, change=PlantChange(input_gain=(0.9, 0.9, 0.9))),
                              arm)
    q = np.array([0.3, 0.9, 1.8])
    nominal_g = arm.gravity(q)
    # eq. 16 (sim.loop adds gravity / input_gain) cancels the nominal arm's gravity through the nominal D
    np.testing.assert_allclose(plant.gravity(q) / plant.input_gain, nominal_g / arm.actuators.input_gain, rtol=1e-12)
    assert abs(plant.bias(q, np.zeros(3))[1] - nominal_g[1]) > 0.2      # the payload's weight is real
    eq19 = build_track_plant(TrackRequest(change=PlantChange(inertia=(1.2, 1.0, 0.8), config=0.5)), arm)
    np.testing.assert_allclose(np.diag(eq19.mass_matrix(q)), [3.6, 2.5, 0.16])
    np.testing.assert_allclose(eq19.bias(q, np.zeros(3)), 0.5 * paper_eq19().config_torque(q), atol=1e-15)
    np.testing.assert_allclose(eq19.gravity(q), paper_eq19().config_torque(q), atol=1e-15)


def test_4_ms_physics_steps_give_the_1_ms_Ip(paper_runs):
    fine = track(TrackRequest(T=3.0, physics_dt=1e-3)).Ip
    assert paper_runs[3.0].Ip == pytest.approx(fine, rel=1e-5)


# --------------------------------------------------------------------------- requests
@pytest.mark.parametrize("fields, match", [
    ({"no_mfcs": True, "T": 3.0}, "choose one controller"),
    ({"baseline": "pid", "variant": "dob"}, "--variant applies to --T"),
    ({"T": -1.0}, "each > 0"),
    ({"plant": "urdf", "gravity_residual": 0.3}, "gravity-compensation"),
    ({"payload": 0.1}, "urdf only"),
    ({"plant": "ur5"}, "eq19"),
    ({"periods": 0.0}, "periods"),
])
def test_bad_requests_name_the_problem(fields, match):
    with pytest.raises(ConfigError, match=match):
        TrackRequest(**fields).validate()


def test_an_unreachable_circle_is_a_clear_error():
    with pytest.raises(ConfigError, match="out of reach"):
        track(TrackRequest(centre=(0.6, 0.0, 0.0)))
