#!/usr/bin/env python3
"""Identification speed and memory, beside a plain least-squares fit.

Prints:
  * wall time of ``identify`` (library call: conditioning, compact fit, rigid-body least
    squares, physically consistent IPOPT, validation) on a 60 s, 1 kHz, 3-joint log of the
    paper's arm, and of its stages;
  * a plain least-squares reference on the same equations: the full stacked base
    regressor handed to ``numpy.linalg.lstsq`` (what most toolboxes do), its time and peak
    memory;
  * with ``--long N``: peak memory of the rigid-body fit on an N-sample log (default 10
    million) against the memory of the log itself, to show the fit adds no O(N p) matrix.

Run: ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_identify.py [--long 10000000]``
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from ident.conditioning import condition  # noqa: E402
from ident.identify import IdentifyRequest, identify  # noqa: E402
from ident.log import JointLog  # noqa: E402
from ident.log_files import write_log  # noqa: E402
from ident.regressor import regressor  # noqa: E402
from ident.rigid_fit import fit_rigid  # noqa: E402
from robot import load_robot  # noqa: E402
from sim.excitation import random_fourier_trajectory  # noqa: E402
from sim.plant import RigidBodyPlant  # noqa: E402
from sim.simulate import SimulateRequest, simulate  # noqa: E402

URDF = str(Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf")


def plain_least_squares(robot, fit, eq):
    """The reference: stack every equation of the base regressor, then lstsq."""
    tracemalloc.start()
    t0 = time.perf_counter()
    Y = regressor(robot, fit.layout, eq.q, eq.dq, eq.ddq)[..., fit.base.independent]
    A = np.concatenate([Y[eq.mask[:, i], i, :] for i in range(robot.n)])
    b = np.concatenate([(eq.u * robot.actuators.input_gain)[eq.mask[:, i], i] for i in range(robot.n)])
    beta = np.linalg.lstsq(A, b, rcond=None)[0]
    wall = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return beta, wall, peak


def analytic_log(n_samples: int, rate: float = 1000.0) -> JointLog:
    """A long log without simulating it: the exact motion of a Fourier trajectory and the
    input eq. 15 needs for it (a benchmark of the fit, not of the simulator)."""
    robot = load_robot(URDF)
    plant = RigidBodyPlant(robot)
    traj = random_fourier_trajectory(robot.home, 5, 10.0, seed=0).scaled(0.15)
    t = np.arange(n_samples) / rate
    q = np.empty((n_samples, 3))
    dq = np.empty_like(q)
    u = np.empty_like(q)
    chunk = 200_000
    for s in range(0, n_samples, chunk):
        sl = slice(s, min(s + chunk, n_samples))
        qq, vv, aa = traj.sample(t[sl])
        q[sl], dq[sl] = qq, vv
        for k in range(qq.shape[0]):
            tau = plant.inverse_dynamics(qq[k], vv[k], aa[k]) + plant.viscous * vv[k] + plant.coulomb * np.sign(vv[k])
            u[sl.start + k] = tau / plant.input_gain
    return JointLog(t, q, robot.joint_names, u, "voltage", dq, metadata={"source": "analytic"})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--long", type=int, default=0, help="also fit an N-sample log (e.g. 10000000)")
    parser.add_argument("--tmp", default="/tmp/bench_identify")
    args = parser.parse_args()
    tmp = Path(args.tmp)
    tmp.mkdir(parents=True, exist_ok=True)
    log, _ = simulate(SimulateRequest(duration=60.0, rate=1000.0, seed=1))
    path = tmp / "train.parquet"
    write_log(log, path, overwrite=True)

    robot = load_robot(URDF)
    t0 = time.perf_counter()
    result = identify(IdentifyRequest(logs=(str(path),), urdf=URDF))
    wall_identify = time.perf_counter() - t0
    eq = condition(log)
    t0 = time.perf_counter()
    fit = fit_rigid(robot, [eq], robot.actuators.input_gain, consistent=False)
    wall_ls = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit_rigid(robot, [eq], robot.actuators.input_gain, consistent=True)
    wall_consistent = time.perf_counter() - t0
    beta_plain, wall_plain, peak_plain = plain_least_squares(robot, fit, eq)
    print("identification benchmark (paper's arm, 60 s at 1 kHz, 3 joints)")
    print(f"  identify (read, condition, compact, rigid LS + IPOPT, validate): {wall_identify:6.2f} s")
    print(f"  rigid-body least squares (accumulated R)                        : {wall_ls:6.2f} s")
    print(f"  rigid-body least squares + physically consistent IPOPT          : {wall_consistent:6.2f} s")
    truth = log.metadata["truth"]
    theta_true = np.concatenate([truth["inertial_parameters"], truth["armature"], truth["viscous"], truth["coulomb"]])
    beta_true = fit.base.of(theta_true)
    sig = np.abs(beta_true) > 1e-4

    def med(beta):
        return float(np.median(np.abs(beta - beta_true)[sig] / np.abs(beta_true[sig])))

    print(f"  plain least squares (stacked regressor + lstsq), reference      : {wall_plain:6.2f} s, "
          f"peak {peak_plain / 1e6:.0f} MB; base median rel. error {med(beta_plain):.3%} (ours {med(fit.beta):.3%})")
    t = result.truth or {}
    if t:
        print(f"  against the truth: base median rel. error {t['base_median_rel_error_consistent']:.3%}")

    if args.long:
        big = analytic_log(args.long)
        log_bytes = sum(a.nbytes for a in (big.t, big.q, big.dq, big.input))
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        t0 = time.perf_counter()
        eq_big = condition(big)
        fit_big = fit_rigid(robot, [eq_big], robot.actuators.input_gain, consistent=True)
        wall_big = time.perf_counter() - t0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        stacked = eq_big.mask.sum() * fit_big.base.r * 8
        print(f"  {args.long:,} samples: fit in {wall_big:.0f} s; process peak {peak / 1e9:.2f} GB "
              f"(was {before / 1e9:.2f} GB before; the log itself {log_bytes / 1e9:.2f} GB); a stacked "
              f"regressor alone would be {stacked / 1e9:.1f} GB")


if __name__ == "__main__":
    main()
