"""Validation of an identified model: prediction error on held-out data, uncertainty,
conditioning, physical consistency, and a pass/fail verdict with its reasons.

The prediction is of the *input* (torque, or voltage for the compact model) from the
measured motion, on the same conditioned equations as the fit (interval midpoints,
moving samples only), so the numbers compare models, not conditioning choices. The
measured input is compared through the same zero-phase low-pass as the angles: a
controller feeding back sensor noise puts high-frequency content into the input that no
model of the (filtered) motion can predict, and that would otherwise dominate the score.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ident.conditioning import Equations
from ident.regressor import RegressorLayout, regressor_chunks
from robot.compact import CompactModel
from robot.model import RobotModel

#: A model passes when every joint's NRMSE on the validation data is at most this.
NRMSE_LIMIT = 0.15
#: Base parameters whose relative standard deviation exceeds this are flagged.
REL_STD_LIMIT = 0.10
#: A condition number of the weighted base regressor above this fails the verdict.
CONDITION_LIMIT = 1e5


def predict_rigid(robot: RobotModel, layout: RegressorLayout, theta: np.ndarray, eq: Equations) -> np.ndarray:
    """(M, n) N m predicted by the full parameter set ``theta`` on the equations' states."""
    out = np.empty_like(eq.u)
    for sl, Y in regressor_chunks(robot, layout, eq.q, eq.dq, eq.ddq):
        out[sl] = Y @ theta
    return out


def errors(predicted: np.ndarray, measured: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint RMSE and NRMSE (RMSE over the measured input's standard deviation), on ``mask``."""
    n = measured.shape[1]
    rmse, nrmse = np.zeros(n), np.zeros(n)
    for i in range(n):
        m = mask[:, i]
        if not m.any():
            rmse[i] = nrmse[i] = np.nan
            continue
        e = predicted[m, i] - measured[m, i]
        rmse[i] = np.sqrt(np.mean(e**2))
        nrmse[i] = rmse[i] / max(np.std(measured[m, i]), 1e-300)
    return rmse, nrmse


@dataclass(frozen=True)
class Validation:
    """What ``model.json``'s ``validation`` section holds.

    Attributes:
        on: ``"held-out"`` (a log not used in the fit) or ``"training"``.
        source: the validation log.
        rmse, nrmse: (n,) of the rigid-body model (N m; NRMSE dimensionless).
        rmse_compact, nrmse_compact: (n,) of the compact model (input units).
        base_rel_std: (r,) relative standard deviation of each base parameter.
        condition: condition number of the weighted base regressor.
        consistent: every body's pseudo-inertia positive definite, friction and armature >= 0.
        verdict: ``"pass"`` or ``"fail"``; reasons: why it failed; warnings: what to look at.
    """

    on: str
    source: str
    rmse: np.ndarray
    nrmse: np.ndarray
    rmse_compact: np.ndarray
    nrmse_compact: np.ndarray
    base_names: tuple[str, ...]
    base_rel_std: np.ndarray
    condition: float
    consistent: bool
    verdict: str
    reasons: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    samples: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        f = lambda a: [None if not np.isfinite(x) else float(x) for x in a]  # noqa: E731
        return {
            "on": self.on, "source": self.source, "samples": self.samples,
            "rigid_body": {"rmse": f(self.rmse), "nrmse": f(self.nrmse), "unit": "N m"},
            "compact": {"rmse": f(self.rmse_compact), "nrmse": f(self.nrmse_compact), "unit": "input"},
            "base_relative_std": dict(zip(self.base_names, f(self.base_rel_std))),
            "condition_number": float(self.condition),
            "physically_consistent": self.consistent,
            "verdict": self.verdict, "reasons": list(self.reasons), "warnings": list(self.warnings),
            "limits": {"nrmse": NRMSE_LIMIT, "relative_std": REL_STD_LIMIT, "condition_number": CONDITION_LIMIT},
            **self.extra,
        }


def validate(robot: RobotModel, layout: RegressorLayout, theta: np.ndarray, compact: CompactModel,
             eq: Equations, input_gain: np.ndarray, base_names: tuple[str, ...], beta: np.ndarray,
             beta_std: np.ndarray, condition: float, consistent: bool, held_out: bool) -> Validation:
    """Score the identified models on ``eq`` and give the verdict."""
    measured = eq.u_lowpass if eq.u_lowpass is not None else eq.u
    rmse, nrmse = errors(predict_rigid(robot, layout, theta, eq), measured * input_gain, eq.mask)
    rmse_c, nrmse_c = errors(compact.input_for(eq.q, eq.dq, eq.ddq), measured, eq.mask)
    rel = beta_std / np.maximum(np.abs(beta), 1e-12)
    reasons, warnings = [], []
    for i, name in enumerate(robot.joint_names):
        if not np.isfinite(nrmse[i]) or nrmse[i] > NRMSE_LIMIT:
            reasons.append(f"{name}: torque NRMSE {nrmse[i]:.3f} > {NRMSE_LIMIT} on the "
                           f"{'held-out' if held_out else 'training'} data")
    if condition > CONDITION_LIMIT:
        reasons.append(f"condition number {condition:.3g} > {CONDITION_LIMIT:.0e}: the motion does not separate "
                       "the parameters; record a richer one (pipeline.py excite)")
    if not consistent:
        reasons.append("the estimate is not physically consistent")
    weak = [name for name, r, s in zip(base_names, rel, beta_std) if r > REL_STD_LIMIT and s > 1e-6]
    if weak:
        warnings.append(f"{len(weak)} base parameters have a relative std above {REL_STD_LIMIT:.0%}: "
                        + "; ".join(weak[:8]) + (" ..." if len(weak) > 8 else ""))
    if not held_out:
        warnings.append("no held-out log: scored on the training data (pass --validate LOG for a real check)")
    return Validation("held-out" if held_out else "training", eq.source, rmse, nrmse, rmse_c, nrmse_c,
                      tuple(base_names), rel, float(condition), bool(consistent),
                      "fail" if reasons else "pass", tuple(reasons), tuple(warnings), int(eq.mask.sum()))
