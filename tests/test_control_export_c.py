"""The generated C runtime against the Python one (golden sequences), and controller.json's
difference equations against eq. 23 by hand."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from control.controller_file import controller_document, difference_equation, read_controller_file
from control.design import DesignRequest, synthesize
from control.export_c import check_c_dir, compile_replay, export_c
from control.runtime import mfcs_reset, mfcs_step, task_reset, task_step
from errors import ConfigError, OutputExistsError
from ident.model_file import ModelFile, paper_model_file

FAST = dict(angles=4, radii=(0.0, 1.0), freq_points=120)


@pytest.fixture(scope="module")
def model():
    mf = paper_model_file()
    return ModelFile("voltage", mf.joint_names, mf.compact, mf.nominal_K)


def golden_inputs(seed: int = 7, N: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A deterministic sequence: a smooth path with noise, commands that saturate, NaN and inf."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) * 0.016
    q0 = np.array([0.3217, 0.9117, 1.8235])
    q = q0 + 0.05 * np.sin(np.outer(t, [0.7, 1.1, 1.9])) + rng.normal(0, 5e-4, (N, 3))
    u = rng.normal(0, 1.0, (N, 3))
    u[150:190] += 30.0                                  # drives every joint into saturation
    u[260:280] -= 25.0
    q[100, 1] = np.nan
    u[200, 2] = np.inf
    q[201:203, 0] = np.nan
    return t, q0, q, u


def run_c(exe, mode: str, q0: np.ndarray, rows: np.ndarray) -> np.ndarray:
    lines = [" ".join(repr(float(x)) for x in q0)] + [" ".join(repr(float(x)) for x in r) for r in rows]
    out = subprocess.run([str(exe), mode], input="\n".join(lines) + "\n", capture_output=True, text=True,
                         check=True, timeout=60)
    return np.array([[float(x) for x in line.split()] for line in out.stdout.strip().splitlines()])


@pytest.mark.parametrize("variant, delay", [("paper", 0), ("exact", 0), ("dob", 1), ("none", 0)])
def test_c_inner_loop_matches_python_on_a_golden_sequence(tmp_path, model, variant, delay):
    design = synthesize(model, DesignRequest(T=[5.0, 8.0, 3.0], variant=variant, delay_samples=delay,
                                             force=True, **FAST))
    doc = controller_document(design, None, None)
    path = tmp_path / "controller.json"
    path.write_text(json.dumps(doc, default=float))
    params = read_controller_file(path).mfcs_params()
    exe = compile_replay(export_c(doc, tmp_path / "c"))
    t, q0, q, u = golden_inputs()
    c = run_c(exe, "inner", q0, np.column_stack([t, q, u]))
    state = mfcs_reset(params, q0)
    py = np.array([[*mfcs_step(params, state, u[k], q[k]), float(state.fault)] for k in range(len(t))])
    assert c.shape == py.shape
    np.testing.assert_allclose(c[:, :3], py[:, :3], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(c[:, 3], py[:, 3])
    assert py[:, 3].any() and not py[:99, 3].any()      # the fault was raised at the first NaN, and latched
    if variant != "none":
        assert np.abs(py[:, :3]).max() == pytest.approx(10.0)    # and the sequence saturated


def test_c_outer_and_inner_loop_match_python_along_the_circle(tmp_path, model):
    design = synthesize(model, DesignRequest(T=[20.0, 20.0, 15.0], **FAST))
    doc = controller_document(design, None, None)
    path = tmp_path / "controller.json"
    path.write_text(json.dumps(doc, default=float))
    cf = read_controller_file(path)
    mp, tp = cf.mfcs_params(), cf.task_params()
    exe = compile_replay(export_c(doc, tmp_path / "c"))
    rng = np.random.default_rng(3)
    t = np.arange(300) * 0.016
    x, _ = tp.task.reference(t)
    q = tp.kin.inverse(x) + rng.normal(0, 2e-3, (t.size, 3))
    q[120] = np.nan
    q0 = q[0]
    c = run_c(exe, "full", q0, np.column_stack([t, q]))
    ms, ts = mfcs_reset(mp, q0), task_reset(tp)
    rows = []
    for k in range(t.size):
        uk = task_step(tp, ts, t[k], q[k])
        vk = mfcs_step(mp, ms, uk, q[k])
        rows.append([*uk, *vk, float(ms.fault or ts.fault)])
    py = np.array(rows)
    np.testing.assert_allclose(c[:, :6], py[:, :6], rtol=1e-10, atol=1e-11)
    np.testing.assert_array_equal(c[:, 6], py[:, 6])


def test_difference_equation_is_eq23_by_hand():
    K, T, Ts = 15.5, 3.0, 0.016
    de = difference_equation("paper", K, T, Ts)
    np.testing.assert_allclose(de["a"], [1.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(de["b_u"], [1 + T * Ts, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(de["b_q"], -K / Ts * np.array([1 + T * Ts, -(2 + T * Ts), 1.0]), rtol=1e-12)
    ex = difference_equation("exact", K, T, Ts)     # v_k - v_k-1 = (1 + T Ts) u_k - u_k-1 - T K (th_k - th_k-1)
    np.testing.assert_allclose(ex["b_u"][:2], [1 + T * Ts, -1.0], atol=1e-12)
    np.testing.assert_allclose(ex["b_q"][:2], [-T * K, T * K], rtol=1e-12)


def test_export_refuses_to_replace_a_folder_or_to_touch_a_foreign_one(tmp_path, model):
    design = synthesize(model, DesignRequest(T=3.0, **FAST))
    doc = controller_document(design, None, None)
    out = export_c(doc, tmp_path / "c")
    with pytest.raises(OutputExistsError, match="--force"):
        export_c(doc, out)
    export_c(doc, out, overwrite=True)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not a C export"):
        check_c_dir(mine, overwrite=True)
    assert (mine / "notes.txt").read_text() == "keep me"
