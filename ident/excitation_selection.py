"""Pick among excitation designs by what output error will make of them (issue 7).

:func:`ident.excitation_design.design_excitation` scores a trajectory on the least-squares
regressor. Output error, ``identify``'s method for 16 ms angle-only logs, draws its Coulomb
information from the reversals, which that score does not control: three random starts of
one design of the paper's arm (period 12 s, 16 harmonics) leave output error's worst Coulomb
std at 3.9, 2.5 and 1.6 % on 60 s (README, "Which excitation suits output error").

:func:`output_error_score` records each candidate as a user would (``simulate``: 16 ms,
potentiometer noise, no velocity, the tracking controller in the loop) on the arm's own
model, fits it by least squares then output error, and reads output error's predicted
standard deviations. Nothing is used that the design does not already trust: the model is
the URDF's (the CAD guess), as for the least-squares criterion.
"""

from __future__ import annotations

import json
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.excitation import FourierTrajectory

#: base parameters whose model value is below this (in their own units) are left out of
#: the relative std (the benchmarks' rule): a URDF without friction has no Coulomb to score
NEGLIGIBLE = 1e-4


@dataclass(frozen=True)
class OutputErrorScore:
    """Output error's predicted relative standard deviations on one simulated log.

    Attributes:
        coulomb_std: (n,) each joint's Coulomb term, std over value (nan: no Coulomb term).
        base_median_std: the median over the base parameters of std over |value|.
    """

    coulomb_std: np.ndarray
    base_median_std: float

    @property
    def value(self) -> float:
        """The score, lower is better: the worst Coulomb std (the target output error misses
        first on the paper's arm), or the median base std where there is no Coulomb term."""
        finite = self.coulomb_std[np.isfinite(self.coulomb_std)]
        return float(finite.max()) if finite.size else self.base_median_std

    def to_dict(self) -> dict[str, object]:
        return {"coulomb_std": [None if not np.isfinite(v) else float(v) for v in self.coulomb_std],
                "base_median_std": self.base_median_std, "value": self.value}


def output_error_score(urdf: str, trajectory: FourierTrajectory, *, duration: float = 60.0,
                       rate: float = 62.5, seed: int = 0) -> OutputErrorScore:
    """Score ``trajectory`` by output error's predicted std on a simulated log of it.

    Args:
        urdf: the arm (URDF path or ``example:NAME``); its own parameters are the plant.
        trajectory: the candidate.
        duration: s of log; rate: Hz (default the paper's 16 ms); seed: the noise's.
    """
    from ident.conditioning import condition
    from ident.identify import log_input_gain, true_parameters
    from ident.output_error import ExcitationWarning, identify_output_error
    from ident.rigid_fit import fit_rigid
    from robot.model import load_robot
    from sim.simulate import SimulateRequest, simulate

    robot = load_robot(urdf)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "candidate.json"
        path.write_text(json.dumps(trajectory.to_dict()))
        log, _ = simulate(SimulateRequest(urdf=urdf, plant="urdf", rate=rate, noise=True, velocity=False,
                                          duration=duration, trajectory=str(path), seed=seed))
    gain = log_input_gain(robot, log, "the simulated log")
    fit = fit_rigid(robot, [condition(log)], gain, consistent=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        oe = identify_output_error(robot, [log], fit, input_gain=gain)
    # the plant's parameters: the URDF's own
    beta = fit.base.of(true_parameters(fit.layout, log.metadata["truth"], robot.n))
    significant = np.abs(beta) > NEGLIGIBLE
    rel = np.where(significant, oe.std / np.where(significant, np.abs(beta), 1.0), np.nan)
    coulomb = np.array([rel[fit.base.names.index(f"{j}.coulomb")] if f"{j}.coulomb" in fit.base.names else np.nan
                        for j in robot.joint_names])
    return OutputErrorScore(coulomb, float(np.nanmedian(rel)))


def select_for_output_error(urdf: str, candidates: list[FourierTrajectory], *, duration: float = 60.0,
                            rate: float = 62.5, seed: int = 0,
                            progress: Callable[[int, int], None] | None = None) -> tuple[int, list[OutputErrorScore]]:
    """The index of the candidate with the lowest :attr:`OutputErrorScore.value`, and every
    candidate's score (same arguments as :func:`output_error_score`; ``progress(done, total)``)."""
    scores = []
    for k, trajectory in enumerate(candidates):
        scores.append(output_error_score(urdf, trajectory, duration=duration, rate=rate, seed=seed))
        if progress is not None:
            progress(k + 1, len(candidates))
    return int(np.argmin([s.value for s in scores])), scores
