"""The identification report: plots a person would rather look at, and the verdict as JSON.

Files written into the report folder:

* ``prediction.png``: measured and predicted input per joint on the validation data
  (rigid-body model and compact model), with the residuals below;
* ``parameters.png``: relative standard deviation of each base parameter (log scale);
* ``verdict.json``: the validation section of model.json (machine-readable).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from atomic_io import atomic_path, write_text_atomic
from ident.validation import REL_STD_LIMIT, predict_rigid


def write_report(result, folder: str | Path, overwrite: bool = False) -> list[Path]:
    """Write the report of an :class:`ident.identify.IdentificationResult` into ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    eq = result.check
    robot = result.robot
    gain = robot.actuators.input_gain if result.model_file.input_kind == "voltage" else np.ones(robot.n)
    tau_hat = predict_rigid(robot, result.rigid.layout, result.rigid.theta, eq) / gain
    u_compact = result.compact.model.input_for(eq.q, eq.dq, eq.ddq)
    unit = "V" if result.model_file.input_kind == "voltage" else "N m"
    n = robot.n
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 6), sharex=True, squeeze=False)
    t = eq.t - eq.t[0]
    for i, name in enumerate(robot.joint_names):
        m = eq.mask[:, i]
        ax = axes[0, i]
        ax.plot(t, eq.u[:, i], color="0.6", lw=0.8, label="measured")
        ax.plot(t, np.where(m, tau_hat[:, i], np.nan), lw=1.0, label="rigid body")
        ax.plot(t, np.where(m, u_compact[:, i], np.nan), lw=1.0, ls="--", label="compact eq. 19")
        ax.set_title(f"{name}: NRMSE {result.validation.nrmse[i]:.3f}")
        ax.set_ylabel(f"input ({unit})")
        axes[1, i].plot(t, np.where(m, eq.u[:, i] - tau_hat[:, i], np.nan), lw=0.6)
        axes[1, i].set_ylabel(f"residual ({unit})")
        axes[1, i].set_xlabel("t (s)")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{result.validation.on} data: {eq.source} (verdict: {result.validation.verdict})")
    fig.tight_layout()
    paths = []
    for name, figure in (("prediction.png", fig), ("parameters.png", _parameters_figure(result, plt))):
        with atomic_path(folder / name, overwrite) as tmp:
            figure.savefig(tmp, dpi=110, format="png")
        plt.close(figure)
        paths.append(folder / name)
    paths.append(write_text_atomic(folder / "verdict.json",
                                   json.dumps(result.model_file.validation, indent=2) + "\n", overwrite))
    return paths


def _parameters_figure(result, plt):
    names = result.rigid.base.names
    rel = result.validation.base_rel_std
    fig, ax = plt.subplots(figsize=(8, 0.25 * len(names) + 1.5))
    y = np.arange(len(names))
    colours = ["tab:red" if r > REL_STD_LIMIT else "tab:blue" for r in rel]
    ax.barh(y, np.maximum(rel, 1e-6), color=colours)
    ax.axvline(REL_STD_LIMIT, color="k", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_yticks(y, [nm if len(nm) < 60 else nm[:57] + "..." for nm in names], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("relative standard deviation of the base parameter")
    fig.tight_layout()
    return fig
