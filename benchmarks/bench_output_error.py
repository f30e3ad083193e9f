#!/usr/bin/env python3
"""Output error (CasADi multiple shooting) beside least squares, on the paper's arm.

For each seed: a closed-loop log at 16 ms (62.5 Hz) with potentiometer noise and no
velocity column, playing ``urdf/dd_arm.excitation.json`` on the rigid-body plant; then the
project's least squares (``fit_rigid``) and ``identify_output_error`` warm-started from it.
Prints per method the median relative base-parameter error, the per-joint viscous and
Coulomb errors (with output error's own predicted relative std) and the wall time, then
medians over seeds and the empirical spread of the errors against the predicted std.

``--ur5`` adds the UR5 of example-robot-data (60 s at 16 ms, noise, no velocity; its URDF has
no friction, so the base parameters only), and the same UR5 with joint friction, whose smooth
friction is too stiff for RK4 at 16 ms: output error schedules the Coulomb sign instead
(``ident.output_error.choose_friction``) and the Coulomb errors are printed too.

``--friction smooth scheduled`` fits the paper's arm with each friction model in turn
(default: ``auto``, which is smooth there). ``--random-trajectory`` plays ``simulate``'s random
trajectory instead of the designed one (joint 3 then dwells near rest).

``--memory`` also fits logs of growing length (each in its own process, ``batch`` s per
NLP) and prints the peak resident memory: bounded by one batch, not by the log.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_output_error.py [--seeds 3 4 5] [--duration 60] [--memory]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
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

TRAJ = str(ROOT / "urdf" / "dd_arm.excitation.json")


def _log(duration: float, seed: int, trajectory: str | None = TRAJ, noise: bool = True):
    return simulate(SimulateRequest(rate=62.5, noise=noise, velocity=False, duration=duration, trajectory=trajectory,
                                    plant="urdf", seed=seed))[0]


def _fit(robot, log, batch, friction="auto"):
    fit = fit_rigid(robot, [condition(log)], robot.actuators.input_gain, consistent=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExcitationWarning)
        return fit, identify_output_error(robot, [log], fit, batch=batch, friction=friction)


def _peak_rss_kb() -> int:
    """kB, this process image's peak resident set (``VmHWM``: unlike ``ru_maxrss``, which
    Linux carries over ``exec`` from the parent, it starts afresh in the child)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))


def memory_child(path: str, batch: float) -> None:
    from ident.log_files import read_log

    robot = load_robot(ROOT / "urdf" / "dd_arm.urdf")
    log = read_log(path, robot.joint_names)
    duration = log.t[-1] - log.t[0]
    before = _peak_rss_kb()
    _, oe = _fit(robot, log, batch)
    peak = _peak_rss_kb()
    print(f"  {duration:6.0f} s log ({log.n_samples} samples), {oe.ipopt['batches']} batch(es): "
          f"{oe.seconds:6.1f} s wall, peak RSS {peak / 1e3:6.0f} MB (before the fit {before / 1e3:4.0f} MB)")


def ur5_section(seeds: list[int]) -> None:
    from ident.output_error import StiffModelError

    ur5 = load_robot("example:ur5")
    print("UR5 (example-robot-data), 60 s at 16 ms, potentiometer noise, no velocity, closed loop")
    cases = [(f"seed {seed}, {label}", seed, friction) for seed in seeds for label, friction in (
        ("stock URDF (no friction)", {}),
        ("with joint friction", {"viscous": (5.0, 5.0, 3.0, 1.0, 1.0, 1.0), "coulomb": (6.0, 6.0, 4.0, 1.5, 1.5, 1.5)}))]
    for label, seed, friction in cases:
        log = simulate(SimulateRequest(urdf="example:ur5", plant="urdf", rate=62.5, noise=True, velocity=False,
                                       duration=60.0, seed=seed, **friction))[0]
        gain = np.ones(ur5.n)
        fit = fit_rigid(ur5, [condition(log)], gain, consistent=False)
        truth = log.metadata["truth"]
        theta = np.concatenate([truth["inertial_parameters"], truth["armature"], truth["viscous"], truth["coulomb"]])
        bt = fit.base.of(theta)
        sig = np.abs(bt) > 1e-4
        med = lambda beta: float(np.median(np.abs(beta - bt)[sig] / np.abs(bt[sig])))  # noqa: E731
        line = f"  {label:34s}: least squares {med(fit.beta):6.2%}"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ExcitationWarning)
                oe = identify_output_error(ur5, [log], fit, input_gain=gain)
            ci = [fit.base.names.index(f"{j}.coulomb") for j in ur5.joint_names]
            coul = np.abs(oe.values[ci] - bt[ci]) / np.where(bt[ci] > 0, bt[ci], np.nan)
            coul_ls = np.abs(fit.beta[ci] - bt[ci]) / np.where(bt[ci] > 0, bt[ci], np.nan)
            line += (f", output error {med(oe.values):6.2%} ({oe.seconds:.0f} s, {oe.substeps} exponential RK4 step(s) per "
                     f"sample, {oe.friction} friction")
            line += (f": {oe.cut_fraction:.0%} of intervals cut, {oe.sign_violations} sign violation(s))"
                     if oe.friction == "scheduled" else ")")
            if np.all(np.isfinite(coul)):
                line += ("\n  " + " " * 36 + "Coulomb: least squares " + " ".join(f"{c:5.2%}" for c in coul_ls)
                         + "; output error " + " ".join(f"{c:5.2%}" for c in coul))
        except StiffModelError as exc:
            line += f", output error refused: {exc}"
        print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--memory", action="store_true", help="peak memory against log length")
    parser.add_argument("--ur5", action="store_true", help="also the UR5 (third-party arm)")
    parser.add_argument("--ur5-seeds", type=int, nargs="+", default=[0], help="seeds of the UR5 logs")
    parser.add_argument("--batch", type=float, default=60.0, help="s per NLP for --memory")
    parser.add_argument("--clean", action="store_true", help="noise-free angles (model error only)")
    parser.add_argument("--random-trajectory", action="store_true",
                        help="the paper's arm on simulate's random trajectory instead of the designed one")
    parser.add_argument("--trajectory", default=TRAJ,
                        help="the paper's arm's trajectory file (pipeline.py excite); default the bundled design")
    parser.add_argument("--friction", nargs="+", default=["auto"], choices=["auto", "smooth", "scheduled"],
                        help="output error's friction model(s) on the paper's arm")
    parser.add_argument("--memory-child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child is not None:
        memory_child(args.memory_child, args.batch)
        return
    robot = load_robot(ROOT / "urdf" / "dd_arm.urdf")
    oe_names = {fr: "output error" if len(args.friction) == 1 else f"OE {fr}" for fr in args.friction}
    rows = {"least squares": [], **{name: [] for name in oe_names.values()}}
    z_scores = {name: [] for name in oe_names.values()}
    print(f"paper's arm, {args.duration:g} s at 16 ms, " + ("no noise" if args.clean else "potentiometer noise")
          + ", no velocity, closed loop, "
          + ("simulate's random trajectory" if args.random_trajectory else
             "the designed excitation" if args.trajectory == TRAJ else args.trajectory))
    for seed in args.seeds:
        log = _log(args.duration, seed, None if args.random_trajectory else args.trajectory, noise=not args.clean)
        t0 = time.perf_counter()
        fit = fit_rigid(robot, [condition(log)], robot.actuators.input_gain, consistent=False)
        t_ls = time.perf_counter() - t0
        oes = {oe_names[fr]: _fit(robot, log, 120.0, fr)[1] for fr in args.friction}
        truth = log.metadata["truth"]
        theta = np.concatenate([truth["inertial_parameters"], truth["armature"], truth["viscous"], truth["coulomb"]])
        bt = fit.base.of(theta)
        sig = np.abs(bt) > 1e-4
        vi = [fit.base.names.index(f"{j}.viscous") for j in robot.joint_names]
        ci = [fit.base.names.index(f"{j}.coulomb") for j in robot.joint_names]
        for name, beta, std, wall in [("least squares", fit.beta, fit.ls.std, t_ls)] + [
                (name, oe.values, oe.std, oe.seconds) for name, oe in oes.items()]:
            med = float(np.median(np.abs(beta - bt)[sig] / np.abs(bt[sig])))
            visc = np.abs(beta[vi] - bt[vi]) / bt[vi]
            coul = np.abs(beta[ci] - bt[ci]) / bt[ci]
            rows[name].append((med, visc, coul))
            print(f"  seed {seed}  {name:13s}: median base {med:6.2%}  viscous " + " ".join(f"{v:5.2%}" for v in visc)
                  + "  Coulomb " + " ".join(f"{c:6.1%}" for c in coul)
                  + " (std " + " ".join(f"{s:4.1%}" for s in std[ci] / bt[ci]) + f")  {wall:5.1f} s")
        for name, oe in oes.items():
            z_scores[name].append((oe.values - bt)[sig] / oe.std[sig])
            print(f"  seed {seed}  {name}: IPOPT {oe.ipopt['status']} in {oe.ipopt['iterations']} iterations, "
                  f"angle rms {np.round(oe.rms * 1e3, 3).tolist()} mrad, {oe.friction} friction"
                  + (f" ({oe.cut_fraction:.0%} of intervals cut)" if oe.friction == "scheduled" else ""))
    print("median over seeds")
    for name, r in rows.items():
        med = np.median([x[0] for x in r])
        visc = np.median(np.array([x[1] for x in r]), axis=0)
        coul = np.median(np.array([x[2] for x in r]), axis=0)
        print(f"  {name:13s}: median base {med:6.2%}  viscous " + " ".join(f"{v:5.2%}" for v in visc)
              + "  Coulomb " + " ".join(f"{c:6.1%}" for c in coul))
    for name in oe_names.values():
        ratio = np.median([x[0] for x in rows["least squares"]]) / np.median([x[0] for x in rows[name]])
        print(f"  {name} improves the median base error {ratio:.1f}x over least squares")
        z = np.concatenate(z_scores[name])
        print(f"  {name} (estimate - truth) / predicted std over all seeds and base parameters: "
              f"rms {np.sqrt(np.mean(z ** 2)):.2f} (1 if the std is right), median |z| {np.median(np.abs(z)):.2f} (0.67)")
    if args.ur5:
        ur5_section(args.ur5_seeds)
    if args.memory:
        import tempfile

        from ident.log_files import write_log

        print(f"memory, batch = {args.batch:g} s per NLP (each fit in a fresh process that reads the log)")
        with tempfile.TemporaryDirectory() as tmp:
            for duration in (args.batch, 2 * args.batch, 4 * args.batch):
                path = Path(tmp) / f"log_{duration:g}.parquet"
                write_log(_log(duration, 7), path)
                subprocess.run([sys.executable, __file__, "--memory-child", str(path), "--batch", str(args.batch)],
                               check=True)


if __name__ == "__main__":
    main()
