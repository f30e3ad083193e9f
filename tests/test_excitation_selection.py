"""Excitation chosen by output error's predicted std (issue 7): the bundled output-error
design against the least-squares one, and ``excite --select-by output-error``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from ident.excitation_selection import output_error_score
from sim.excitation import FourierTrajectory

ROOT = Path(__file__).resolve().parent.parent
URDF = str(ROOT / "urdf" / "dd_arm.urdf")


def _load(name: str) -> FourierTrajectory:
    return FourierTrajectory.from_dict(json.loads((ROOT / "urdf" / name).read_text()))


def test_the_output_error_design_determines_the_coulomb_terms_better():
    """The bundled least-squares design leaves joint 1's Coulomb term at 5.3 % (1 sigma) for
    output error on 60 s; the design kept by output error brings every one under 2 %."""
    ls = output_error_score(URDF, _load("dd_arm.excitation.json"))
    oe = output_error_score(URDF, _load("dd_arm.excitation_oe.json"))
    assert ls.value > 0.04 and oe.value < 0.02, (ls.to_dict(), oe.to_dict())
    assert np.all(oe.coulomb_std < ls.coulomb_std[:2].max())
    assert oe.base_median_std < 1.2 * ls.base_median_std   # and the base parameters no worse


def test_excite_keeps_the_start_output_error_scores_best(tmp_path):
    out = tmp_path / "t.json"
    run = subprocess.run([sys.executable, str(ROOT / "pipeline.py"), "excite", "-o", str(out), "--period", "4",
                          "--harmonics", "4", "--starts", "2", "--seed", "3", "--select-by", "output-error"],
                         capture_output=True, text=True, cwd=ROOT, check=False)
    assert run.returncode == 0, run.stderr
    selection = json.loads(out.read_text())["design"]["selection"]
    scores = {int(k): v["value"] for k, v in selection["scores"].items()}
    assert set(scores) == {3, 4} and selection["kept_seed"] == min(scores, key=scores.get)
    assert "kept by output error" in run.stdout
