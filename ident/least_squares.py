"""Least squares that never holds the whole regressor: an accumulated R factor.

Rows ``[A | b]`` arrive in chunks; ``R`` of the augmented matrix is updated by a QR of
``[R; chunk]``, so memory is ``O(p^2)`` whatever the log length, and the normal equations
(which square the condition number) are never formed. From ``R`` follow the solution, the
residual sum of squares of any candidate ``x``, and the covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular


@dataclass
class RFactor:
    """Upper-triangular ``R`` (p+1, p+1) of ``[A | b]``, and the row count."""

    p: int
    R: np.ndarray = field(init=False)
    rows: int = 0

    def __post_init__(self) -> None:
        self.R = np.zeros((0, self.p + 1))

    def add(self, A: np.ndarray, b: np.ndarray) -> None:
        """Append rows ``A: (m, p)``, ``b: (m,)``."""
        if A.shape[0] == 0:
            return
        stacked = np.vstack([self.R, np.column_stack([A, b])])
        self.R = np.linalg.qr(stacked, mode="r")
        self.rows += A.shape[0]

    def scaled(self, weight: float) -> np.ndarray:
        return weight * self.R

    def rss(self, x: np.ndarray) -> float:
        """Residual sum of squares ``||A x - b||^2``."""
        return float(np.sum((self.R @ np.append(x, -1.0)) ** 2))


def gaussian_factor(x: np.ndarray, information: np.ndarray, rows: int, rss: float) -> RFactor:
    """The factor of a Gaussian estimate: ``||R [y; -1]||^2 = (y - x)' I (y - x) + rss``.

    Lets an estimate found another way (output error: ``x`` and its information ``I``, the
    inverse covariance) enter every stage that takes an R factor, as the quadratic it stands
    for. ``I`` may be singular (directions the data do not see stay free); its square root
    comes from an eigendecomposition, so rounding below zero does no harm.

    Args:
        x: (p,) the estimate.
        information: (p, p) symmetric positive semidefinite.
        rows: measurements behind it (for per-row normalisation).
        rss: the cost at ``x`` (for a chi-square scaled estimate, its degrees of freedom).
    """
    p = x.size
    lam, V = np.linalg.eigh(0.5 * (information + information.T))
    U = (V * np.sqrt(np.maximum(lam, 0.0))).T  # U' U = I
    stacked = np.vstack([np.column_stack([U, U @ x]), np.append(np.zeros(p), np.sqrt(max(rss, 0.0)))])
    out = RFactor(p)
    out.R = np.linalg.qr(stacked, mode="r")
    out.rows = int(rows)
    return out


def combine(factors: list[tuple[RFactor, float]]) -> RFactor:
    """One ``R`` for the union of weighted row sets: ``sum_j w_j^2 ||R_j [x; -1]||^2``."""
    p = factors[0][0].p
    out = RFactor(p)
    for f, w in factors:
        if f.rows:
            out.R = np.linalg.qr(np.vstack([out.R, w * f.R]), mode="r")
            out.rows += f.rows
    return out


@dataclass(frozen=True)
class LeastSquaresFit:
    """``x`` minimising ``||A x - b||^2``, with ``sigma^2 (A^T A)^-1`` as its covariance.

    Attributes:
        x: (p,).
        cov: (p, p), from the residual variance ``rss / (rows - p)``.
        rss: residual sum of squares.
        rows: equations used.
        condition: 2-norm condition number of ``A``.
    """

    x: np.ndarray
    cov: np.ndarray
    rss: float
    rows: int
    condition: float

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.cov), 0.0))


def solve(factor: RFactor) -> LeastSquaresFit:
    """Solve from an accumulated factor (needs ``rows > p`` and full column rank)."""
    p = factor.p
    R = factor.R
    if R.shape[0] < p + 1:
        R = np.vstack([R, np.zeros((p + 1 - R.shape[0], p + 1))])
    Ra, rb = R[:p, :p], R[:p, p]
    s = np.linalg.svd(Ra, compute_uv=False)
    condition = float(s[0] / s[-1]) if s[-1] > 0 else np.inf
    if not np.isfinite(condition) or condition > 1e12:
        raise np.linalg.LinAlgError(f"the data do not determine all {p} parameters (condition {condition:.3g})")
    x = solve_triangular(Ra, rb)
    rss = float(R[p, p] ** 2) if R.shape[0] > p else 0.0
    dof = max(factor.rows - p, 1)
    Rinv = solve_triangular(Ra, np.eye(p))
    cov = (rss / dof) * (Rinv @ Rinv.T)
    return LeastSquaresFit(x, cov, rss, factor.rows, condition)
