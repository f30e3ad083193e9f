#!/usr/bin/env python3
"""Output error (CasADi multiple shooting) beside least squares, on the paper's arm.

For each seed: a 60 s closed-loop log at 16 ms (62.5 Hz) with potentiometer noise and no
velocity column, playing ``urdf/dd_arm.excitation.json`` on the rigid-body plant; then the
project's least squares (``fit_rigid``) and ``identify_output_error`` warm-started from it.
Prints per method the median relative base-parameter error, the per-joint Coulomb error and
the wall time, then the medians over seeds.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_output_error.py [--seeds 3 4] [--duration 60]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from ident.conditioning import condition  # noqa: E402
from ident.output_error import ExcitationWarning, identify_output_error  # noqa: E402
from ident.rigid_fit import fit_rigid  # noqa: E402
from robot.model import load_robot  # noqa: E402
from sim.simulate import SimulateRequest, simulate  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[3, 4])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--eps", type=float, default=0.01, help="friction smoothing, rad/s")
    args = parser.parse_args()
    robot = load_robot(ROOT / "urdf" / "dd_arm.urdf")
    rows = {"least squares": [], "output error": []}
    print(f"paper's arm, {args.duration:g} s at 16 ms, potentiometer noise, no velocity, closed loop")
    for seed in args.seeds:
        log, _ = simulate(SimulateRequest(rate=62.5, noise=True, velocity=False, duration=args.duration,
                                          trajectory=str(ROOT / "urdf" / "dd_arm.excitation.json"),
                                          plant="urdf", seed=seed))
        t0 = time.perf_counter()
        fit = fit_rigid(robot, [condition(log)], robot.actuators.input_gain)
        t_ls = time.perf_counter() - t0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExcitationWarning)
            oe = identify_output_error(robot, [log], fit, friction_smoothing=args.eps)
        truth = log.metadata["truth"]
        theta = np.concatenate([truth["inertial_parameters"], truth["armature"], truth["viscous"], truth["coulomb"]])
        bt = fit.base.of(theta)
        sig = np.abs(bt) > 1e-4
        ci = [fit.base.names.index(f"{j}.coulomb") for j in robot.joint_names]
        for name, beta, wall in (("least squares", fit.beta, t_ls), ("output error", oe.values, oe.seconds)):
            med = float(np.median(np.abs(beta - bt)[sig] / np.abs(bt[sig])))
            coul = np.abs(beta[ci] - bt[ci]) / bt[ci]
            rows[name].append((med, coul))
            print(f"  seed {seed}  {name:13s}: median base error {med:6.2%}   Coulomb error "
                  + "  ".join(f"{c:6.1%}" for c in coul) + f"   {wall:5.1f} s")
        print(f"  seed {seed}  output error IPOPT {oe.ipopt['status']} in {oe.ipopt['iterations']} iterations, "
              f"angle rms {np.round(oe.rms * 1e3, 3).tolist()} mrad")
    print("median over seeds")
    for name, r in rows.items():
        med = np.median([x[0] for x in r])
        coul = np.median(np.array([x[1] for x in r]), axis=0)
        print(f"  {name:13s}: median base error {med:6.2%}   Coulomb error " + "  ".join(f"{c:6.1%}" for c in coul))


if __name__ == "__main__":
    main()
