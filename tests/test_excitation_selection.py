"""Excitation chosen by output error's predicted std (issue 7): the bundled output-error
design against the least-squares one, and ``excite --select-by output-error``."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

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


@pytest.mark.slow
def test_output_error_meets_its_targets_on_four_minutes_of_the_output_error_design(arm):
    """Paper's arm, 240 s at 16 ms, noise, no velocity, closed loop, on the bundled output-error
    design: median base error under 1 %, every Coulomb term within 2 %, and three times least
    squares' accuracy on the same log (measured, seed 3: 0.10 % against 0.75 %; Coulomb 0.7,
    0.0, 0.3 %)."""
    from ident.conditioning import condition
    from ident.output_error import identify_output_error
    from ident.rigid_fit import fit_rigid
    from sim.simulate import SimulateRequest, simulate

    log, _ = simulate(SimulateRequest(rate=62.5, noise=True, velocity=False, duration=240.0, seed=3,
                                      trajectory=str(ROOT / "urdf" / "dd_arm.excitation_oe.json")))
    fit = fit_rigid(arm, [condition(log)], arm.actuators.input_gain, consistent=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        oe = identify_output_error(arm, [log], fit)
    t = log.metadata["truth"]
    beta = fit.base.of(np.concatenate([t["inertial_parameters"], t["armature"], t["viscous"], t["coulomb"]]))
    sig = np.abs(beta) > 1e-4

    def median_error(estimate):
        return float(np.median(np.abs(estimate - beta)[sig] / np.abs(beta[sig])))

    assert median_error(oe.values) < 0.01 and median_error(oe.values) < median_error(fit.beta) / 3
    ci = [fit.base.names.index(f"{j}.coulomb") for j in arm.joint_names]
    assert np.all(np.abs(oe.values[ci] - beta[ci]) < 0.02 * beta[ci]), oe.values[ci] / beta[ci] - 1
