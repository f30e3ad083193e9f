"""The Model Feedback Control System of sections 2 and 3: eqs. 4-11 on frequency responses.

Fig. 1 of the paper, as eqs. 4-7 define it: an outer compensator ``Gc`` acting on the
error, and the inner model-feedback loop::

    v = F(s) [ Gc (r - y) - Go^-1 y ],    F = 1 / (1 - f),    y = Gp (v + d) (+ n measured)

so the loop gain is ``L = Gp F (Gc + Go^-1)`` and

    Gr = Gp F Gc / (1 + L)        (eq. 4)     r -> y
    Gd = Gp / (1 + L)             (eq. 5)     d (at the plant input) -> y
    S  = 1 / (1 + L)              (eq. 6)     sensitivity
    Gn = L / (1 + L)              (eq. 7)     n -> y (up to its sign)
    Gn + S = 1                    (eq. 8)

The robot loop (eqs. 20-23, docs/control.md derives it): ``Go = 1/(K s)``,
``f = T/(s + T)`` so ``F = (s + T)/s``, and eq. 22 linearised in joint space is
``u = Gc (r - y) + Go^-1 r`` with ``Gc = -U K`` (a gain, V/rad) and the feed-forward
``Go^-1 r = K rdot`` (the ``Q`` term). Its tracking transfer function is therefore
``Gr_ff = Gp F (Gc + Go^-1) / (1 + L)``, which tends to 1 as ``f -> 1``; eq. 4's ``Gr``
tends to ``Go Gc / (1 + Go Gc)``, the model's own closed loop.

All functions take frequency responses evaluated on the same grid: SISO arrays of shape
``(F,)`` or MIMO arrays ``(F, n, n)`` (``Go``, ``Gc``, ``f`` diagonal there, given as
``(F, n)`` diagonals). Nothing here is specific to the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def nominal_model(K: np.ndarray | float, s: np.ndarray) -> np.ndarray:
    """``Go(s) = 1 / (K s)`` (eq. 20): K (n,) V s/rad, s (F,) -> (F, n) rad/V (or (F,))."""
    s = np.asarray(s, complex)
    K = np.asarray(K, float)
    return 1.0 / (np.multiply.outer(s, K) if K.ndim else K * s)


def first_order_filter(T: np.ndarray | float, s: np.ndarray) -> np.ndarray:
    """``f(s) = T / (s + T)`` (eq. 21): T (n,) 1/s, s (F,) -> (F, n) (or (F,))."""
    s = np.asarray(s, complex)
    T = np.asarray(T, float)
    return T / (np.add.outer(s, T) if T.ndim else s + T)


def F_of_f(f: np.ndarray) -> np.ndarray:
    """``F = 1 / (1 - f)``: the inner-loop gain (infinite when ``f = 1``)."""
    return 1.0 / (1.0 - np.asarray(f, complex))


def robot_compensator(K: np.ndarray | float, U: float, s: np.ndarray) -> np.ndarray:
    """``Gc = -U K`` (V/rad): eq. 22's error gain in joint space, (F, n) (or (F,))."""
    s = np.asarray(s, complex)
    K = np.asarray(K, float)
    return np.broadcast_to(-U * K, s.shape + K.shape).astype(complex)


def H_of(F: np.ndarray, Go: np.ndarray, Gc: np.ndarray) -> np.ndarray:
    """``H = F (1 + Go Gc)`` (Prop. 1): the nominal loop gain, since ``1 + L = 1 + H`` when ``Gp = Go``."""
    return F * (1.0 + Go * Gc)


@dataclass(frozen=True)
class ClosedLoop:
    """Eqs. 4-8 (and the robot-loop tracking) on a frequency grid; shapes (F,) or (F, n, n).

    Attributes:
        L: loop gain ``Gp F (Gc + Go^-1)`` (broken at the plant output).
        Gr: eq. 4, ``r -> y`` with the error-driven ``Gc``.
        Gr_ff: ``r -> y`` with eq. 22's feed-forward ``Go^-1 r`` added (the robot loop).
        Gd: eq. 5, plant-input disturbance ``-> y``.
        S: eq. 6.
        Gn: eq. 7.
    """

    L: np.ndarray
    Gr: np.ndarray
    Gr_ff: np.ndarray
    Gd: np.ndarray
    S: np.ndarray
    Gn: np.ndarray


def closed_loop_siso(Gp: np.ndarray, Go: np.ndarray, Gc: np.ndarray, f: np.ndarray) -> ClosedLoop:
    """Eqs. 4-8 for a single loop: every argument (F,) complex."""
    F = F_of_f(f)
    L = Gp * F * (Gc + 1.0 / Go)
    S = 1.0 / (1.0 + L)
    return ClosedLoop(L=L, Gr=Gp * F * Gc * S, Gr_ff=L * S, Gd=Gp * S, S=S, Gn=L * S)


def closed_loop_mimo(Gp: np.ndarray, Go: np.ndarray, Gc: np.ndarray, f: np.ndarray) -> ClosedLoop:
    """Eqs. 4-9 for n joints.

    Args:
        Gp: (F, n, n) plant.
        Go, Gc, f: (F, n) diagonals of the model, compensator and filter.

    Returns:
        ``ClosedLoop`` with (F, n, n) arrays; ``Gr`` equals eq. 9's ``W``.
    """
    F = F_of_f(f)
    n = Gp.shape[-1]
    eye = np.eye(n)
    C = (F * (Gc + 1.0 / Go))[:, None, :] * eye        # diag(F (Gc + Go^-1))
    L = Gp @ C
    S = np.linalg.inv(eye + L)
    Gcd = Gc[:, None, :] * eye
    Fd = F[:, None, :] * eye
    Gr = S @ Gp @ Fd @ Gcd
    return ClosedLoop(L=L, Gr=Gr, Gr_ff=S @ L, Gd=S @ Gp, S=S, Gn=S @ L)


def W_eq9(Gp: np.ndarray, Go: np.ndarray, Gc: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Eq. 9: ``W = Gp [I - f + (Gc + Go^-1) Gp]^-1 Gc``; Gp (F, n, n), the rest (F, n) diagonals."""
    n = Gp.shape[-1]
    eye = np.eye(n)
    d = lambda x: x[:, None, :] * eye  # noqa: E731
    return Gp @ np.linalg.inv(eye - d(f) + d(Gc + 1.0 / Go) @ Gp) @ d(Gc)


def W_eq11(Gp: np.ndarray, Go: np.ndarray, Gc: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Eq. 11: ``W = [I + G + k dG]^-1 G`` with ``G = Go Gc``, ``dG = [I + E Go^-1]^-1 = Go Gp^-1``.

    ``k = 1 - f`` per joint (the paper takes one ``k`` for all joints; a diagonal ``k``
    gives the same formula because ``k`` and ``Go`` are diagonal and commute).
    """
    n = Gp.shape[-1]
    eye = np.eye(n)
    G = (Go * Gc)[:, None, :] * eye
    dG = Go[:, :, None] * np.linalg.inv(Gp)
    return np.linalg.inv(eye + G + k[:, :, None] * dG) @ G


def delta_G(Gp: np.ndarray, Go: np.ndarray) -> np.ndarray:
    """Eq. 11's ``dG = Go Gp^-1`` ((F, n, n)), with ``E = Gp - Go`` the additive mismatch."""
    return Go[:, :, None] * np.linalg.inv(Gp)
