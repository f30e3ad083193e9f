"""The command line as a user meets it: help, a simulated log other tools can read, errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ident.log_files import read_log

ROOT = Path(__file__).resolve().parent.parent


def pipeline(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "pipeline.py"), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def test_help_lists_the_steps():
    out = pipeline("--help")
    assert out.returncode == 0
    assert "simulate" in out.stdout


def test_simulate_writes_a_csv_that_plain_numpy_reads(tmp_path):
    path = tmp_path / "log.csv"
    out = pipeline("simulate", "--duration", "2", "--rate", "62.5", "--noise", "--no-velocity",
                   "--seed", "3", "-o", str(path))
    assert out.returncode == 0, out.stderr
    assert "wrote" in out.stdout
    table = np.genfromtxt(path, delimiter=",", names=True)
    assert table.dtype.names[:4] == ("t", "q1", "q2", "q3")
    assert "dq1" not in table.dtype.names and "v1" in table.dtype.names
    log = read_log(path)
    np.testing.assert_array_equal(log.t, table["t"])
    assert log.dq is None and log.input_kind == "voltage" and log.metadata["source"] == "simulator"


def test_simulate_writes_a_ros2_bag(tmp_path):
    path = tmp_path / "bag.mcap"
    out = pipeline("simulate", "--duration", "1", "--rate", "100", "-o", str(path))
    assert out.returncode == 0, out.stderr
    log = read_log(path)
    assert log.n_samples == 101 and log.joint_names == ("joint1", "joint2", "joint3")


def test_simulate_refuses_to_overwrite_without_force(tmp_path):
    path = tmp_path / "log.parquet"
    path.write_bytes(b"precious")
    out = pipeline("simulate", "--duration", "0.5", "-o", str(path))
    assert out.returncode == 2 and "already exists" in out.stderr and "--force" in out.stderr
    assert path.read_bytes() == b"precious"


@pytest.mark.parametrize("args, message", [
    (["--urdf", "missing.urdf"], "missing.urdf: no such URDF file"),
    (["--urdf", "example:nao"], "unknown example robot 'nao'"),
    (["--rate", "0"], "--rate 0 Hz"),
])
def test_simulate_bad_requests_exit_2_with_a_clear_message(tmp_path, args, message):
    out = pipeline("simulate", *args, "-o", str(tmp_path / "x.csv"))
    assert out.returncode == 2
    assert message in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "x.csv").exists()
