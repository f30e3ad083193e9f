"""Base parameters: the combinations of the standard parameters that the data can see.

The regressor ``Y`` of a serial arm has dependent columns (a link's mass that only acts
through its first moment, a rotor inertia that adds to a link's ``Izz``...). A
column-pivoted QR of ``Y`` stacked over random states splits the columns into an
independent set ``I`` and a dependent set ``D`` with ``Y_D = Y_I B``, so::

    Y theta = Y_I (theta_I + B theta_D) = Y_I beta,    beta = K theta,  K = [I | B] (permuted)

(Gautier, 1991). ``beta`` is what least squares can identify; its names say which
standard parameters it combines (``link2.mz + 0.3 link3.m``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import qr, solve_triangular

from ident.regressor import RegressorLayout, regressor
from robot.model import RobotModel


@dataclass(frozen=True)
class BaseParameters:
    """The base-parameter map of a regressor layout.

    Attributes:
        independent: (r,) column indices of ``Y`` kept (the base regressor is ``Y[..., independent]``).
        K: (r, p) ``beta = K theta``.
        names: (r,) readable combinations.
        layout: the full regressor's layout.
    """

    independent: np.ndarray
    K: np.ndarray
    names: tuple[str, ...]
    layout: RegressorLayout

    @property
    def r(self) -> int:
        return int(self.independent.shape[0])

    def of(self, theta: np.ndarray) -> np.ndarray:
        """``beta = K theta``: (r,) base parameters of a full parameter vector (p,)."""
        return self.K @ theta

    def lift(self, beta: np.ndarray, theta_ref: np.ndarray) -> np.ndarray:
        """(p,) the full set nearest ``theta_ref`` (least-norm move) whose base parameters
        are ``beta``: what the data fix, moved; the rest left at the reference."""
        theta_ref = np.asarray(theta_ref, float)
        return theta_ref + np.linalg.pinv(self.K) @ (np.asarray(beta, float) - self.K @ theta_ref)

    def to_dict(self) -> dict[str, Any]:
        return {"names": list(self.names), "independent_columns": [self.layout.names[i] for i in self.independent]}


def _combination_name(lead: str, coefs: np.ndarray, names: list[str]) -> str:
    text = lead
    for c, name in sorted(zip(coefs, names), key=lambda x: -abs(x[0])):
        if abs(c) < 1e-9:
            continue
        sign = "-" if c < 0 else "+"
        mag = abs(c)
        text += f" {sign} {name}" if abs(mag - 1) < 1e-9 else f" {sign} {mag:.4g} {name}"
    return text


def base_parameters(robot: RobotModel, layout: RegressorLayout, samples: int | None = None,
                    seed: int = 0, tol: float = 1e-8) -> BaseParameters:
    """Find the base parameters of ``robot`` for ``layout`` from random states.

    Args:
        samples: random states to stack (default ``max(50, 4 p / n)``); positions within
            the joint limits, velocities and accelerations standard normal.
        tol: relative threshold on ``|R_ii| / |R_11|`` for rank.
    """
    rng = np.random.default_rng(seed)
    n, p = robot.n, layout.p
    count = samples or max(50, 4 * p // n)
    lo, hi = robot.lower_limits, robot.upper_limits
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    q = rng.uniform(lo, hi, size=(count, n))
    dq, ddq = rng.normal(size=(count, n)), rng.normal(size=(count, n))
    W = regressor(robot, layout, q, dq, ddq).reshape(count * n, p)
    _, R, perm = qr(W, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    r = int(np.sum(diag > tol * diag[0]))
    ind, dep = perm[:r], perm[r:]
    B = solve_triangular(R[:r, :r], R[:r, r:]) if dep.size else np.zeros((r, 0))
    B[np.abs(B) < 1e-10] = 0.0
    # order the base parameters as the columns appear in the layout (readable)
    order = np.argsort(ind)
    ind, B = ind[order], B[order]
    K = np.zeros((r, p))
    K[np.arange(r), ind] = 1.0
    K[:, dep] = B
    dep_names = [layout.names[j] for j in dep]
    names = tuple(_combination_name(layout.names[i], B[k], dep_names) for k, i in enumerate(ind))
    return BaseParameters(ind, K, names, layout)
