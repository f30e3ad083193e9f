"""Robust stability in continuous time: Propositions 1-4, Rosenbrock's criterion, exact poles.

For the robot loop (docs/control.md): ``Go = 1/(K s)``, ``Gc = -U K``, ``f = T/(s + T)``,
and the controller from the angle to the input ``v = -C(s) th`` with

* ``paper``: ``C = F (Gc + Go^-1) = K (1 + T/s)(s - U)``;
* ``exact`` and ``dob`` (identical in continuous time): ``C = K (-U + T (s - U)/s)``;
* ``none``: ``C = -U K``.

Evaluated per member of the plant family on a frequency grid ``omega`` (rad/s):

* **Prop. 1** (SISO, per joint, the joint's own plant ``gp = 1/(M_ii s^2 + B_ii s + Kq_ii)``):
  ``|1 + H| > |dG Go^-1 H|`` with ``H = Go C`` (for the paper's loop ``H = F (1 + Go Gc)``)
  and ``dG = gp - Go``; condition (i) compares the unstable poles of ``gp`` and ``Go``.
  Margin: ``min_w |1 + H| / |dG Go^-1 H|`` (> 1 holds).
* **Prop. 2** (paper loop only): ``|1 + Go Gc| > |F^-1 (1 + dG Go^-1)^-1|``; fails at high
  frequency whenever the plant has inertia (``Go/gp`` grows like ``s``): sufficient only.
* **Prop. 3** (eq. 14, paper loop only): ``|k| < min_i |1 + g_i| / max_i sum_k |dG_ik|`` with
  ``k = 1 - f``, ``G = Go Gc``, ``dG = Go Gp^-1`` (eq. 11). ``dG`` is improper (``Gp`` has
  relative degree 2, ``Go`` 1), so eq. 14 fails above some frequency: reported with the band
  where it holds. **Prop. 4** needs (i) = eq. 14 and (ii) ``sum_i N(g_ii) = -p0``.
* **Rosenbrock** (the Lemma, applied where it is decisive): the return difference
  ``I + L(s)``, ``L = C Gp`` (broken at the plant input, proper), diagonally dominant by
  rows or by columns on the contour (Gershgorin bands exclude -1), and
  ``sum_i N_cw(-1, l_ii) = -p0`` with ``p0`` the open-loop poles right of the contour.
* **poles**: the exact closed-loop eigenvalues of the linear loop (the continuous truth).

The Nyquist contour runs along ``Re s = sigma`` (a small shift to the right of the
integrators at ``s = 0``), so poles at the origin are not counted as unstable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from control.mfcs import delta_G, first_order_filter, nominal_model, robot_compensator
from control.uncertainty import PlantFamily, PlantMember


def frequency_grid_continuous(points: int = 400, lowest: float = 1e-3, highest: float = 1e3) -> np.ndarray:
    """Log-spaced rad/s grid for the continuous checks."""
    return np.logspace(np.log10(lowest), np.log10(highest), points)


def controller_tf(variant: str, K: np.ndarray, T: np.ndarray, U: float, s: np.ndarray) -> np.ndarray:
    """``C(s)`` (diagonal, V/rad) with ``v = -C th``: s (F,) -> (F, n)."""
    s = np.asarray(s, complex)[:, None]
    K, T = np.asarray(K, float), np.asarray(T, float)
    if variant == "paper":
        return K * (1 + T / s) * (s - U)
    if variant in ("exact", "dob"):
        return K * (-U + T * (s - U) / s)
    if variant == "none":
        return np.broadcast_to(-U * K, (s.shape[0], K.size)).astype(complex)
    raise ValueError(f"unknown variant {variant!r}")


def continuous_closed_loop_poles(member: PlantMember, variant: str, K: np.ndarray, T: np.ndarray,
                                 U: float) -> np.ndarray:
    """Eigenvalues (rad/s) of the continuous linear loop: plant, eq. 22 (``u = U K th``), inner loop."""
    n = member.n
    A, B = member.state_space()
    Kd, Td = np.diag(K), np.diag(T)
    Cq = np.hstack([np.eye(n), np.zeros((n, n))])
    Cw = np.hstack([np.zeros((n, n)), np.eye(n)])
    u = U * Kd @ Cq
    if variant == "none":
        return np.linalg.eigvals(A + B @ u)
    # xi' = u - K dq (the integral of eq. 23); v = e + T xi (paper) or u + T xi (exact/dob)
    e = u - Kd @ Cw
    v_x = (e if variant == "paper" else u)
    top = np.hstack([A + B @ v_x, B @ Td])
    bottom = np.hstack([e, np.zeros((n, n))])
    return np.linalg.eigvals(np.vstack([top, bottom]))


def nyquist_count(one_plus_l: np.ndarray) -> int:
    """Clockwise encirclements of the origin by ``1 + l`` along the contour.

    Args:
        one_plus_l: ``1 + l(sigma + j w)`` on ``w = 0 .. W`` (starting at ``w = 0``, where it
            is real; ``l -> 0`` at ``W``). The negative frequencies mirror it.
    """
    ph = np.unwrap(np.angle(one_plus_l))
    winding = 2.0 * (ph[-1] - ph[0]) / (2 * np.pi)   # counter-clockwise, whole contour
    return int(-np.round(winding))


def contour_grid(sigma: float, highest: float = 1e4, per_decade: int = 60) -> np.ndarray:
    """``w`` from 0 to ``highest``, dense around ``sigma`` where an origin pole turns the phase."""
    lo = sigma * 1e-3
    w = np.logspace(np.log10(lo), np.log10(highest), int(per_decade * np.log10(highest / lo)))
    return np.concatenate([[0.0], w])


@dataclass(frozen=True)
class PropResult:
    """One proposition over the family, per joint where it is per joint.

    Attributes:
        name: ``prop1`` ...
        holds: the condition holds for every member (None: not applicable).
        margin: (n,) or scalar, worst ratio over members and frequencies (> 1: holds).
        worst_omega: rad/s where the worst ratio is; worst_member: its name.
        band: for eq. 14, ``[w_lo, w_hi]`` rad/s where it holds for every member.
        note: why it fails or does not apply.
    """

    name: str
    holds: bool | None
    margin: Any = None
    worst_omega: Any = None
    worst_member: Any = None
    band: Any = None
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        conv = lambda x: np.asarray(x).tolist() if isinstance(x, np.ndarray) else x  # noqa: E731
        return {"holds": self.holds, "margin": conv(self.margin), "worst_omega_rad_s": conv(self.worst_omega),
                "worst_member": conv(self.worst_member), "band_rad_s": conv(self.band), "note": self.note}


@dataclass(frozen=True)
class ContinuousCertificate:
    """The continuous-time verdict (see the module docstring).

    Attributes:
        stable: every member's linear loop has all poles in Re s < 0 (the exact check).
        max_pole_real: rad/s, the rightmost closed-loop pole over the family.
        props: prop1, prop2, prop3, prop4, rosenbrock.
        omega: the frequency grid (rad/s) the propositions were evaluated on.
    """

    stable: bool
    max_pole_real: float
    props: dict[str, PropResult] = field(default_factory=dict)
    omega: np.ndarray | None = None
    sigma: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        w = self.omega
        return {"stable": self.stable, "max_pole_real_rad_s": self.max_pole_real,
                "grid": {"omega_min_rad_s": float(w[0]), "omega_max_rad_s": float(w[-1]), "points": int(w.size),
                         "spacing": "log", "contour_shift_sigma_rad_s": self.sigma},
                **{k: v.to_dict() for k, v in self.props.items()}}


def _worst(ratio: np.ndarray, omega: np.ndarray, names: list[str]) -> tuple[np.ndarray, np.ndarray, list]:
    """ratio (N, F, n): per joint min over members and frequencies, where."""
    N, F, n = ratio.shape
    flat = ratio.transpose(2, 0, 1).reshape(n, -1)
    idx = np.argmin(flat, axis=1)
    return flat[np.arange(n), idx], omega[idx % F], [names[i // F] for i in idx]


def certify_continuous(family: PlantFamily, variant: str, K: np.ndarray, T: np.ndarray, U: float,
                       omega: np.ndarray | None = None) -> ContinuousCertificate:
    """Evaluate Props. 1-4, Rosenbrock's criterion and the exact poles over ``family``."""
    omega = frequency_grid_continuous() if omega is None else np.asarray(omega, float)
    K, T = np.asarray(K, float), np.broadcast_to(np.asarray(T, float), np.shape(K)).copy()
    n = K.size
    names = [m.name for m in family.members]
    s = 1j * omega
    Go = nominal_model(K, s)                       # (F, n)
    C = controller_tf(variant, K, T, U, s)         # (F, n)
    H = Go * C
    props: dict[str, PropResult] = {}

    # Prop. 1 per joint with the joint's own plant
    r1 = np.empty((len(family), omega.size, n))
    cond_i = True
    for a, mem in enumerate(family.members):
        gp = 1.0 / (np.diag(mem.M) * s[:, None] ** 2 + np.diag(mem.B) * s[:, None] + np.diag(mem.Kq))
        with np.errstate(divide="ignore", over="ignore"):
            r1[a] = np.abs(1 + H) / np.abs((gp - Go) / Go * H)
        # (i): same unstable poles as Go (none: its pole is at the origin)
        roots = [np.roots([mem.M[i, i], mem.B[i, i], mem.Kq[i, i]]) for i in range(n)]
        cond_i &= all(np.all(r.real <= 1e-9) for r in roots)
    m1, w1, who1 = _worst(r1, omega, names)
    props["prop1"] = PropResult("prop1", bool(cond_i and np.all(m1 > 1)), m1, w1, who1,
                                note="" if cond_i else "condition (i) fails: a joint's own plant has an unstable pole")

    if variant == "paper":
        f = first_order_filter(T, s)
        Finv = 1 - f
        Gc = robot_compensator(K, U, s)
        r2 = np.empty_like(r1)
        r3 = np.empty((len(family), omega.size))
        for a, mem in enumerate(family.members):
            gp = 1.0 / (np.diag(mem.M) * s[:, None] ** 2 + np.diag(mem.B) * s[:, None] + np.diag(mem.Kq))
            r2[a] = np.abs(1 + Go * Gc) / np.abs(Finv * Go / gp)
            dG = delta_G(mem.frequency_response(s), Go)                     # (F, n, n)
            g = Go * Gc
            r3[a] = np.abs(1 + g).min(axis=1) / (np.abs(Finv) * np.abs(dG).sum(axis=2)).max(axis=1)
        m2, w2, who2 = _worst(r2, omega, names)
        props["prop2"] = PropResult("prop2", bool(np.all(m2 > 1)), m2, w2, who2,
                                    note="" if np.all(m2 > 1) else
                                    "sufficient only: fails where |Go/gp| = |M s + B|/K outgrows |1 + Go Gc|, "
                                    "i.e. at high frequency for any plant with inertia")
        holds3 = np.all(r3 > 1, axis=0)
        band = _band(omega, holds3)
        a3 = int(np.argmin(r3.min(axis=1)))
        props["prop3"] = PropResult("prop3", bool(holds3.all()), float(r3.min()),
                                    float(omega[int(np.argmin(r3[a3]))]), names[a3], band,
                                    "" if holds3.all() else
                                    "eq. 14 fails outside the band: dG = Go Gp^-1 is improper (grows like s), "
                                    "while |k| -> 1; inconclusive there, Rosenbrock's test below decides")
        # Prop. 4 (ii): g_i = Go Gc = -U/s has no encirclement of -1 and p0 = 0
        props["prop4"] = PropResult("prop4", bool(holds3.all()), float(r3.min()), None, None, band,
                                    "(ii) sum N(g_ii) = 0 = -p0 holds (g_i = -U/s); (i) is eq. 14 above")
    else:
        for key in ("prop2", "prop3", "prop4"):
            props[key] = PropResult(key, None, note=f"variant {variant!r} is not of the form of Fig. 1 "
                                                    "(v = F (Gc e - Go^-1 y)); see Prop. 1 and Rosenbrock")

    props["rosenbrock"], sigma = _rosenbrock(family, variant, K, T, U, omega)
    poles = [continuous_closed_loop_poles(m, variant, K, T, U) for m in family.members]
    max_real = float(max(p.real.max() for p in poles))
    return ContinuousCertificate(bool(max_real < 0), max_real, props, omega, sigma)


def _band(omega: np.ndarray, ok: np.ndarray) -> list[float] | None:
    """The contiguous band containing the lowest frequency where ``ok`` holds."""
    if not ok[0]:
        return None
    last = int(np.argmin(ok)) - 1 if not ok.all() else omega.size - 1
    return [float(omega[0]), float(omega[last])]


def gershgorin(L: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gershgorin data of ``I + L``: L (..., n, n) -> centres ``l_ii``, row radii, column radii (..., n)."""
    absL = np.abs(L)
    diag = np.diagonal(L, axis1=-2, axis2=-1)
    off = absL - np.abs(diag)[..., None] * np.eye(L.shape[-1])
    return diag, off.sum(axis=-1), off.sum(axis=-2)


def perron_frobenius_dominance(L: np.ndarray) -> np.ndarray:
    """``rho(Lambda)``, ``Lambda_ij = |L_ij| / |1 + L_ii|`` (i != j): (..., n, n) -> (...).

    ``I + L`` can be made diagonally dominant by a diagonal similarity ``D (I + L) D^-1``
    (which keeps the diagonal and the determinant, so Rosenbrock's theorem applies to it)
    exactly when this Perron-Frobenius eigenvalue is below 1; the scaled Gershgorin band of
    row ``i`` then has radius ``rho |1 + l_ii|``.
    """
    n = L.shape[-1]
    one = np.abs(1 + np.diagonal(L, axis1=-2, axis2=-1))
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        Lam = np.nan_to_num(np.abs(L) * (1 - np.eye(n)) / one[..., :, None], nan=0.0, posinf=1e300)
    return np.abs(np.linalg.eigvals(Lam)).max(axis=-1)


def _rosenbrock(family: PlantFamily, variant: str, K: np.ndarray, T: np.ndarray, U: float,
                omega: np.ndarray) -> tuple[PropResult, float]:
    """Diagonal dominance of ``I + L`` and the Nyquist counts of the diagonal.

    Dominance is shown per member by the plain Gershgorin bands (rows or columns, the
    paper's form) when they exclude -1 on the whole grid, else by the Perron-Frobenius
    scaled bands; the margin reported per joint is the worst ``|1 + l_ii| / radius`` of
    the bands used (> 1 holds).
    """
    n = K.size
    positive = [x for x in (-U, *T) if x > 0]
    sigma = 1e-3 * min(positive) if positive else 1e-3
    wc = contour_grid(sigma, highest=max(1e4, omega[-1]))
    sc = sigma + 1j * wc
    Cc = controller_tf(variant, K, T, U, sc)
    Cj = controller_tf(variant, K, T, U, 1j * omega)
    worst_ratio, worst_w, worst_m = np.full(n, np.inf), np.zeros(n), [""] * n
    ok = True
    problems = []
    kinds: dict[str, int] = {"rows": 0, "columns": 0, "scaled": 0, "none": 0}
    for mem in family.members:
        L = Cj[:, :, None] * mem.frequency_response(1j * omega)      # rows scaled: C Gp
        d, rr, cr = gershgorin(L)
        dist = np.abs(1 + d)
        rho = perron_frobenius_dominance(L)
        with np.errstate(divide="ignore", over="ignore"):   # a decoupled row has radius 0: ratio inf
            ratio_r = dist / rr
            ratio_c = dist / cr
            ratio_s = np.broadcast_to((1.0 / rho)[:, None], dist.shape)
        # the paper's plain bands when they suffice; the scaled ones only when the plain ones fail
        if ratio_r.min() > 1 or ratio_c.min() > 1:
            kind, ratio = max([("rows", ratio_r), ("columns", ratio_c)], key=lambda kv: kv[1].min())
        else:
            kind, ratio = ("scaled", ratio_s) if ratio_s.min() > 1 else ("none", ratio_s)
        kinds[kind] += 1
        jm = ratio.min(axis=0)
        for i in range(n):
            if jm[i] < worst_ratio[i]:
                worst_ratio[i], worst_w[i], worst_m[i] = jm[i], omega[int(np.argmin(ratio[:, i]))], mem.name
        Lc = Cc[:, :, None] * mem.frequency_response(sc)
        N_cw = [nyquist_count(1 + Lc[:, i, i]) for i in range(n)]
        A, _ = mem.state_space()
        p0 = int(np.sum(np.linalg.eigvals(A).real > sigma))
        if sum(N_cw) != -p0:
            problems.append(f"{mem.name}: sum N_cw = {sum(N_cw)} but -p0 = {-p0}")
        if kind == "none":
            w_bad = omega[int(np.argmin(ratio.min(axis=1)))]
            problems.append(f"{mem.name}: no dominance (even scaled) at {w_bad:.3g} rad/s")
        ok &= kind != "none" and sum(N_cw) == -p0
    note = (f"dominance shown by rows for {kinds['rows']}, columns for {kinds['columns']}, Perron-Frobenius "
            f"scaled bands for {kinds['scaled']} of {len(family)} members; "
            + ("sum_i N_cw(-1, l_ii) = -p0 for every member" if ok else "; ".join(problems[:4])))
    return PropResult("rosenbrock", bool(ok), worst_ratio, worst_w, worst_m, None, note), sigma
