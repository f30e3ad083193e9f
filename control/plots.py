"""Plots of a design (matplotlib, Agg): Bode, Nyquist, Gershgorin bands.

* ``bode.png``: per joint, the sampled loop's ``|S_ii|`` and ``|Gn_ii|`` (eqs. 6-7 as the
  loop runs) for every member of the family (thin) and the nominal eq. 19 member (bold),
  the continuous-time nominal (dashed) and the ``Ms_max`` bound.
* ``nyquist.png``: per joint, the sampled ``l_ii(e^jwTs)`` (loop at the plant input, the
  other joints closed through the MIMO loop's ``S_ii = 1/(1 + l_ii)``), the -1 point and the
  circle ``|1 + l| = 1/Ms_max`` it must stay out of.
* ``gershgorin.png``: per joint, the continuous ``l_ii(jw)`` of the worst-coupled member with
  the Gershgorin bands of ``I + L`` (row discs, and the Perron-Frobenius scaled discs where
  those are tighter) at frequencies along the locus.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from atomic_io import atomic_path
from control.design import Design
from control.discrete import inv_small, loop_at_input
from control.robust import controller_tf, gershgorin, perron_frobenius_dominance


PLOT_NAMES = ("bode.png", "nyquist.png", "gershgorin.png")


def _save(fig, path: Path, overwrite: bool) -> Path:
    """Save atomically (the figure appears complete or not at all)."""
    with atomic_path(path, overwrite) as tmp:
        fig.savefig(tmp, dpi=110)
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_plots(design: Design, out_dir: str | Path, overwrite: bool = False) -> list[Path]:
    """Write :data:`PLOT_NAMES` into ``out_dir`` (created); returns their paths.

    Raises:
        OutputExistsError: a figure exists and ``overwrite`` is False.
    """
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ev = design.evaluator
    names = design.joint_names
    n = len(names)
    sf = ev.sampled
    ctrl = ev.controller(design.T)
    L = loop_at_input(sf, ctrl, ev.U)
    S = inv_small(np.eye(n) + L)
    Gn = np.eye(n) - S
    nominal = next((a for a, m in enumerate(sf.members) if m.source == "compact"), 0)
    w = sf.omega
    Ms = ev.max_sensitivity
    paths = []

    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 6.5), sharex=True, squeeze=False)
    wc = np.logspace(np.log10(w[0]), np.log10(w[-1]), 300)
    mem = sf.members[nominal]
    Cc = controller_tf(ev.variant, ev.K, design.T, ev.U, 1j * wc)
    Lc = Cc[:, :, None] * mem.frequency_response(1j * wc)
    Sc = np.linalg.inv(np.eye(n) + Lc)
    for i in range(n):
        rows = ((S, Sc, "|S_ii|  (eq. 6)"), (Gn, np.eye(n) - Sc, "|Gn_ii|  (eq. 7)"))
        for row, (arr, cont, label) in enumerate(rows):
            ax = axes[row, i]
            mags = 20 * np.log10(np.abs(arr[:, :, i, i]))
            ax.semilogx(w, mags.T, color="0.75", lw=0.5)
            ax.semilogx(w, mags[nominal], color="C0", lw=1.8, label="sampled, eq. 19 nominal")
            ax.semilogx(wc, 20 * np.log10(np.abs(cont[:, i, i])), "C1--", lw=1.2, label="continuous, nominal")
            if row == 0:
                ax.axhline(20 * np.log10(Ms), color="C3", lw=1, label=f"Ms_max = {Ms:g}")
                ax.set_title(f"{names[i]}: T = {design.T[i]:.3g} 1/s")
            ax.axvline(np.pi / sf.Ts, color="k", lw=0.6, ls=":")
            ax.set_ylabel(f"{label} [dB]")
            ax.grid(True, which="both", lw=0.3)
            if row == 1:
                ax.set_xlabel("omega [rad/s]")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"MFCS ({ev.variant}), Ts = {sf.Ts * 1e3:g} ms, delay {sf.delay_samples}: family of "
                 f"{len(sf.members)} plants (grey)")
    fig.tight_layout()
    paths.append(_save(fig, out / "bode.png", overwrite))
    plt.close(fig)

    fig, axes = plt.subplots(1, n, figsize=(4.4 * n, 4.4), squeeze=False)
    for i in range(n):
        ax = axes[0, i]
        lii = 1.0 / S[:, :, i, i] - 1.0
        for a in range(lii.shape[0]):
            ax.plot(lii[a].real, lii[a].imag, color="0.75", lw=0.5)
        ax.plot(lii[nominal].real, lii[nominal].imag, color="C0", lw=1.8)
        th = np.linspace(0, 2 * np.pi, 200)
        ax.plot(-1 + np.cos(th) / Ms, np.sin(th) / Ms, "C3", lw=1)
        ax.plot([-1], [0], "k+", ms=12)
        ax.set_xlim(-3, 1.5)
        ax.set_ylim(-2.5, 2.0)
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3)
        ax.set_title(f"{names[i]}: sampled l_ii, Ms = {design.evaluation.Ms[i]:.2f}")
        ax.set_xlabel("Re")
    axes[0, 0].set_ylabel("Im")
    fig.tight_layout()
    paths.append(_save(fig, out / "nyquist.png", overwrite))
    plt.close(fig)

    # Gershgorin bands (continuous, the paper's Nyquist array) for the most coupled member
    wg = np.logspace(-1, np.log10(np.pi / sf.Ts), 400)
    Cg = controller_tf(ev.variant, ev.K, design.T, ev.U, 1j * wg)
    worst, worst_rho = 0, -1.0
    for a, m in enumerate(sf.members):
        rho = perron_frobenius_dominance(Cg[:, :, None] * m.frequency_response(1j * wg)).max()
        if rho > worst_rho:
            worst, worst_rho = a, rho
    m = sf.members[worst]
    Lg = Cg[:, :, None] * m.frequency_response(1j * wg)
    d, rr, _ = gershgorin(Lg)
    rho = perron_frobenius_dominance(Lg)
    fig, axes = plt.subplots(1, n, figsize=(4.4 * n, 4.4), squeeze=False)
    th = np.linspace(0, 2 * np.pi, 80)
    for i in range(n):
        ax = axes[0, i]
        ax.plot(d[:, i].real, d[:, i].imag, "C0", lw=1.5, label="l_ii(jw)")
        for k in range(0, wg.size, 12):
            c = d[k, i]
            ax.plot(c.real + rr[k, i] * np.cos(th), c.imag + rr[k, i] * np.sin(th), color="C2", lw=0.5)
            rs = rho[k] * abs(1 + c)
            if rs < rr[k, i]:
                ax.plot(c.real + rs * np.cos(th), c.imag + rs * np.sin(th), color="C4", lw=0.5)
        ax.plot([-1], [0], "k+", ms=12)
        ax.set_xlim(-4, 2)
        ax.set_ylim(-4, 2)
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3)
        ax.set_title(f"{names[i]}: Gershgorin bands")
        ax.set_xlabel("Re")
    axes[0, 0].plot([], [], color="C2", lw=0.8, label="row bands")
    axes[0, 0].plot([], [], color="C4", lw=0.8, label="scaled bands")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Continuous Nyquist array of I + L, member {m.name} (most coupled)")
    fig.tight_layout()
    paths.append(_save(fig, out / "gershgorin.png", overwrite))
    plt.close(fig)
    return paths
