"""`synthesize` as a user meets it: the summary, controller.json, plots, C code, refusals, errors."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

import cli.synthesize
from control.controller_file import read_controller_file
from errors import PipelineError
from ident.model_file import ModelFile, file_sha256, paper_model_file, write_model_file


def synthesize(*argv: str, capsys) -> tuple[int, str, str]:
    """What ``pipeline.py synthesize ...`` does (pipeline.main's error handling included)."""
    parser = argparse.ArgumentParser(prog="pipeline.py")
    cli.synthesize.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["synthesize", *argv])
    try:
        code = int(args.func(args) or 0)
    except PipelineError as exc:
        print(f"error: {exc}", file=__import__("sys").stderr)
        code = 2
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def paper_json(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "model.json"
    write_model_file(paper_model_file(), path)
    return path


@pytest.fixture(scope="module")
def compact_json(tmp_path_factory):
    mf = paper_model_file()
    path = tmp_path_factory.mktemp("model") / "compact.json"
    write_model_file(ModelFile("voltage", mf.joint_names, mf.compact, mf.nominal_K), path)
    return path


def test_auto_on_the_paper_arm_writes_everything_and_prints_the_summary(paper_json, tmp_path, capsys):
    out = tmp_path / "controller.json"
    code, stdout, stderr = synthesize(str(paper_json), "-o", str(out), "--plots", str(tmp_path / "plots"),
                                      "--c-out", str(tmp_path / "c"), capsys=capsys)
    assert code == 0, stderr
    for text in ("T [1/s]", "binding", "certificate: ACCEPTED", "discrete (the truth)", "Prop. 1 holds",
                 "Rosenbrock holds", "125 plants"):
        assert text in stdout
    doc = json.loads(out.read_text())
    assert doc["schema"] == "controller/1" and doc["model"]["sha256"] == file_sha256(paper_json)
    T = np.array(doc["filter"]["T"])
    assert doc["filter"]["choice"] == "auto" and np.all((T > 5) & (T < 60))
    for name in doc["joint_names"]:
        assert f"{name:8s} {T[doc['joint_names'].index(name)]:9.3f}" in stdout
    assert doc["sampling"] == {"Ts": 0.016, "units": "s", "hold": "zero-order", "delay_samples": 0,
                               "velocity": "thd_k = (th_k - th_k-1) / Ts from the sampled angles"}
    de = doc["inner_loop"]["difference_equation"]["joints"]["joint1"]
    np.testing.assert_allclose(de["b_u"][:2], [1 + T[0] * 0.016, -1.0], rtol=1e-12)
    cert = doc["certificate"]
    assert cert["verdict"] == "accepted"
    assert cert["discrete"]["stable"] and cert["discrete"]["spectral_radius"] < 1
    assert cert["family"]["size"] == 125 and cert["family"]["configuration_grid"]["count"] == 25
    assert cert["criteria"]["max_sensitivity"] == 2.0
    assert set(cert["continuous"]) >= {"prop1", "prop2", "prop3", "prop4", "rosenbrock", "stable"}
    assert all(doc["limits"][k] for k in ("v_max", "anti_windup", "rule", "fault"))
    for name in ("bode.png", "nyquist.png", "gershgorin.png"):
        assert (tmp_path / "plots" / name).read_bytes()[:4] == b"\x89PNG"
    assert {p.name for p in (tmp_path / "c").iterdir()} >= {"mfcs.c", "mfcs.h", "mfcs_config.c", "mfcs_replay.c"}
    cf = read_controller_file(out)
    assert cf.accepted and cf.mfcs_params().T.tolist() == T.tolist()


def test_outputs_are_not_overwritten_without_force(compact_json, tmp_path, capsys):
    out = tmp_path / "controller.json"
    out.write_text("precious")
    code, _, stderr = synthesize(str(compact_json), "-o", str(out), capsys=capsys)
    assert code == 2 and "already exists" in stderr and "--force" in stderr
    assert out.read_text() == "precious"


def test_a_refused_manual_T_exits_2_and_writes_nothing_unless_forced(compact_json, tmp_path, capsys):
    out = tmp_path / "controller.json"
    code, _, stderr = synthesize(str(compact_json), "--T", "80", "-o", str(out), capsys=capsys)
    assert code == 2 and "refused by the certificate" in stderr and "Traceback" not in stderr
    assert not out.exists()
    code, stdout, stderr = synthesize(str(compact_json), "--T", "80", "--force", "-o", str(out), capsys=capsys)
    assert code == 1 and "WARNING: FORCED" in stderr and "certificate: FORCED" in stdout
    assert json.loads(out.read_text())["certificate"]["verdict"] == "forced"


def test_a_manual_T_per_joint_is_checked_and_written(compact_json, tmp_path, capsys):
    out = tmp_path / "controller.json"
    code, stdout, _ = synthesize(str(compact_json), "--T", "2,3,4", "-o", str(out), capsys=capsys)
    assert code == 0 and "T manual" in stdout
    assert json.loads(out.read_text())["filter"]["T"] == [2.0, 3.0, 4.0]


@pytest.mark.parametrize("content, message", [
    (None, "no such model file"),
    ("{not json", "cannot read the model file"),
    ('{"schema": "other"}', "'schema' must be 'model/1'"),
])
def test_bad_model_files_are_clear_errors(tmp_path, capsys, content, message):
    path = tmp_path / "model.json"
    if content is not None:
        path.write_text(content)
    code, _, stderr = synthesize(str(path), "-o", str(tmp_path / "c.json"), capsys=capsys)
    assert code == 2 and message in stderr and "Traceback" not in stderr


def test_bad_flags_are_clear_errors(compact_json, tmp_path, capsys):
    for flags, message in ((["--U", "0.5"], "U < 0"), (["--T", "x"], "--T 'x'"), (["--Ts", "0"], "--Ts 0")):
        code, _, stderr = synthesize(str(compact_json), *flags, "-o", str(tmp_path / "c.json"), capsys=capsys)
        assert code == 2 and message in stderr, stderr
