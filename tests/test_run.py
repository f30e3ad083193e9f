"""`pipeline.py run`, the README's main command, completes and writes every file it promises."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

PROMISED = [
    "excitation.parquet", "held_out.parquet", "model.json", "dd_arm_identified.urdf",
    "dd_arm_identified.actuators.json", "identification/prediction.png", "identification/parameters.png",
    "identification/verdict.json", "controller.json", "synthesis/bode.png", "synthesis/nyquist.png",
    "synthesis/gershgorin.png", "track_mfcs.parquet", "track_no_mfcs.parquet", "track_mfcs.png",
    "track_no_mfcs.png", "review_mfcs.html", "review_no_mfcs.html", "review_mfcs.png", "report.md", "report.html",
]


@pytest.mark.slow
def test_run_completes_on_the_bundled_arm(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(ROOT / "pipeline.py"), "run", "-o", str(out), "--png"],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    missing = [name for name in PROMISED if not (out / name).is_file()]
    assert not missing, missing
    report = (out / "report.md").read_text()
    assert "Ip" in report and "certificate" in report and "ACCEPTED" in report
    assert "review_mfcs.html" in (out / "report.html").read_text()


def test_run_refuses_a_folder_with_files_in_it(tmp_path):
    (tmp_path / "precious.txt").write_text("keep me")
    proc = subprocess.run([sys.executable, str(ROOT / "pipeline.py"), "run", "-o", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "not empty" in proc.stderr
    assert (tmp_path / "precious.txt").read_text() == "keep me"
