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
    million) against the memory of the log itself, to show the fit adds no O(N p) matrix;
  * with ``--robot ur5 [--rate 62.5]``: instead, a third-party arm (the UR5 of
    example-robot-data) from 60 s logs at ``--rate`` with potentiometer noise and no velocity
    column, per seed (``--seeds N``): the saturated fraction of the recorded log, the least-
    squares identification's errors against the simulator's truth (base parameters, friction,
    ``M(q)``, ``g(q)``) beside the plain stacked-regressor ``lstsq`` on the same equations.
    ``--friction`` gives the simulated UR5 a joint friction (its URDF has none, so relative
    friction errors are otherwise meaningless and absolute values are printed); ``--before``
    adds the saturation and error of the former tracker (diagonal gains on ``M(q0)``).

Run: ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_identify.py [--long 10000000]``
or ``... benchmarks/bench_identify.py --robot ur5 --rate 62.5 --seeds 5 [--friction] [--before]``
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

import sim.simulate  # noqa: E402
from ident.conditioning import condition, condition_long  # noqa: E402
from ident.identify import IdentifyRequest, identify  # noqa: E402
from ident.log import JointLog  # noqa: E402
from ident.log_files import write_log  # noqa: E402
from ident.regressor import regressor  # noqa: E402
from ident.rigid_fit import fit_rigid  # noqa: E402
from robot import load_robot  # noqa: E402
from sim.excitation import TrajectoryTracker, random_fourier_trajectory  # noqa: E402
from sim.plant import RigidBodyPlant  # noqa: E402
from sim.simulate import SimulateRequest, simulate  # noqa: E402

URDF = str(Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf")
UR5 = "example:ur5"
#: an illustrative UR5 joint friction for ``--friction`` (N m s/rad, N m; the URDF has none)
UR5_FRICTION = {"viscous": (5.0, 5.0, 3.0, 1.0, 1.0, 1.0), "coulomb": (6.0, 6.0, 4.0, 1.5, 1.5, 1.5)}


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


class DiagonalTracker(TrajectoryTracker):
    """The tracker ``simulate`` used before (for ``--before``): diagonal gains on ``M(q0)``,
    the feedforward at ``t_k``, the lagged velocity estimate against the exact reference."""

    def reset(self, q0: np.ndarray) -> None:
        super().reset(q0)
        m = np.diag(self.plant.mass_matrix(self.trajectory.q0))
        D = self.plant.input_gain
        self.kp = m * self.w**2 / D
        self.kd = np.maximum(2 * self.damping_ratio * m * self.w - self.plant.viscous, 0.0) / D

    def step(self, k: int, t: float, q_meas: np.ndarray) -> np.ndarray:
        qd, dqd, ddqd = self.trajectory.sample(t)
        if k > 0:
            raw = (q_meas - self._q_prev) / self.sample_period
            self._dq_hat = self._dq_hat + self._alpha * (raw - self._dq_hat)
        self._q_prev = q_meas.copy()
        p = self.plant
        tau_ff = p.inverse_dynamics(qd, dqd, ddqd) - p.gravity(qd)
        tau_ff += p.viscous * dqd + p.coulomb * np.tanh(dqd / 1e-2)
        return tau_ff / p.input_gain + self.kp * (qd - q_meas) + self.kd * (dqd - self._dq_hat)


@contextlib.contextmanager
def tracker(cls):
    """``simulate`` with another tracker class, for the ``--before`` comparison."""
    saved = sim.simulate.TrajectoryTracker
    sim.simulate.TrajectoryTracker = cls
    try:
        yield
    finally:
        sim.simulate.TrajectoryTracker = saved


def _ur5_run(seed: int, rate: float, friction: bool, tmp: Path) -> dict:
    """Simulate one UR5 log, identify it by least squares, score both fits against the truth."""
    request = SimulateRequest(urdf=UR5, plant="urdf", duration=60.0, rate=rate, noise=True, velocity=False,
                              seed=seed, **(UR5_FRICTION if friction else {}))
    t0 = time.perf_counter()
    log, _ = simulate(request)
    wall_sim = time.perf_counter() - t0
    path = tmp / f"ur5_{rate:g}hz_seed{seed}{'_friction' if friction else ''}.parquet"
    write_log(log, path, overwrite=True)
    t0 = time.perf_counter()
    result = identify(IdentifyRequest(logs=(str(path),), urdf=UR5, method="least-squares"))
    wall_id = time.perf_counter() - t0
    robot, fit, eq = result.robot, result.rigid, result.train[0]
    beta_plain, wall_plain, _ = plain_least_squares(robot, fit, eq)
    truth = log.metadata["truth"]
    theta_true = np.concatenate([truth["inertial_parameters"], truth["armature"], truth["viscous"], truth["coulomb"]])
    beta_true = fit.base.of(theta_true)
    sig = np.abs(beta_true) > 1e-4
    names = list(fit.base.names)
    out = {"seed": seed, "saturated": float(log.metadata["saturated_fraction"]), "sim_s": wall_sim,
           "identify_s": wall_id, "plain_s": wall_plain, "cutoff": eq.cutoff_hz,
           "base_ls": result.truth["base_median_rel_error_ls"],
           "base_consistent": result.truth["base_median_rel_error_consistent"],
           "base_plain": float(np.median(np.abs(beta_plain - beta_true)[sig] / np.abs(beta_true[sig]))),
           "M": result.truth["mass_matrix_median_rel_error"], "g": result.truth["gravity_median_rel_error"]}
    for kind in ("viscous", "coulomb"):
        cols = [names.index(f"{j}.{kind}") for j in robot.joint_names]
        true = np.asarray(truth[kind], float)
        ls, plain, cons = fit.beta[cols], beta_plain[cols], fit.theta[fit.layout.blocks[kind]]
        if friction:   # largest relative error over the joints
            out[kind] = tuple(float(np.max(np.abs(x / true - 1.0))) for x in (ls, plain, cons))
        else:          # the truth is zero: largest absolute value
            out[kind] = tuple(float(np.max(np.abs(x - true))) for x in (ls, plain, cons))
    return out


def ur5_section(args: argparse.Namespace, tmp: Path) -> None:
    rate = args.rate or 62.5
    unit = "max rel. error" if args.friction else "max |estimate| (truth 0)"
    print(f"UR5 identification (example-robot-data), 60 s at {rate:g} Hz, potentiometer noise, no velocity "
          f"column{', with joint friction ' + str(UR5_FRICTION) if args.friction else ''}")
    print("  per seed: saturated samples; base median rel. error: ours LS / consistent / plain lstsq; "
          f"M(q), g(q) median rel. error; viscous, Coulomb {unit}: ours LS / plain / consistent")
    rows = []
    for seed in range(args.seeds):
        r = _ur5_run(seed, rate, args.friction, tmp)
        rows.append(r)
        print(f"  seed {seed}: sat {r['saturated']:6.2%}  base {r['base_ls']:6.2%} / {r['base_consistent']:6.2%} / "
              f"{r['base_plain']:6.2%}  M {r['M']:6.2%}  g {r['g']:6.3%}  "
              + "  ".join(f"{k} " + " / ".join(f"{x:.3g}" for x in r[k]) for k in ("viscous", "coulomb"))
              + f"  (simulate {r['sim_s']:.1f} s, identify {r['identify_s']:.1f} s, plain lstsq "
              f"{r['plain_s']:.2f} s; cutoff {r['cutoff']:.2f} Hz)", flush=True)
        if args.before:
            with tracker(DiagonalTracker):
                b = _ur5_run(seed, rate, args.friction, tmp)
            print(f"    former tracker (diagonal gains on M(q0)): sat {b['saturated']:6.2%}  base {b['base_ls']:6.2%}"
                  f"  M {b['M']:6.2%}  g {b['g']:6.3%}", flush=True)
    if len(rows) > 1:
        def span(key, fmt="6.2%"):
            v = np.array([r[key] for r in rows])
            return f"{np.median(v):{fmt}} ({v.min():{fmt}} - {v.max():{fmt}})"
        print(f"  median (range) over {len(rows)} seeds: sat {span('saturated')}; base LS {span('base_ls')}, "
              f"consistent {span('base_consistent')}, plain lstsq {span('base_plain')}; M {span('M')}; "
              f"g {span('g', '6.3%')}")
        for kind in ("viscous", "coulomb"):
            v = np.array([r[kind] for r in rows])
            print(f"  {kind} {unit}, worst seed: ours LS {v[:, 0].max():.3g}, plain {v[:, 1].max():.3g}, "
                  f"consistent {v[:, 2].max():.3g}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--long", type=int, default=0, help="also fit an N-sample log (e.g. 10000000)")
    parser.add_argument("--tmp", default="/tmp/bench_identify")
    parser.add_argument("--robot", choices=("dd_arm", "ur5"), default="dd_arm",
                        help="dd_arm: speed and memory on the paper's arm (default); ur5: the UR5 figures")
    parser.add_argument("--rate", type=float, default=None, help="Hz, the UR5 log's rate (default 62.5)")
    parser.add_argument("--seeds", type=int, default=3, help="UR5: seeds 0..N-1")
    parser.add_argument("--friction", action="store_true", help="UR5: simulate it with joint friction")
    parser.add_argument("--before", action="store_true", help="UR5: also the former tracker's log")
    args = parser.parse_args()
    tmp = Path(args.tmp)
    tmp.mkdir(parents=True, exist_ok=True)
    if args.robot == "ur5":
        ur5_section(args, tmp)
        return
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
        eq_big = condition_long(big)  # conditioned piece by piece as the fit reads it
        fit_big = fit_rigid(robot, [eq_big], robot.actuators.input_gain, consistent=True)
        wall_big = time.perf_counter() - t0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        stacked = eq_big.n_equations * fit_big.base.r * 8
        print(f"  {args.long:,} samples: fit in {wall_big:.0f} s; process peak {peak / 1e9:.2f} GB "
              f"(was {before / 1e9:.2f} GB before; the log itself {log_bytes / 1e9:.2f} GB); a stacked "
              f"regressor alone would be {stacked / 1e9:.1f} GB")


if __name__ == "__main__":
    main()
