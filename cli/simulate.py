"""``pipeline.py simulate``: an exciting motion of an arm, written as a joint log."""

from __future__ import annotations

import argparse
import sys

import numpy as np

HELP = "drive an arm (URDF or the paper's eq. 19) along an exciting trajectory -> joint log"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help=HELP,
                       description="Drive the arm along a Fourier trajectory (tracked by a simple "
                                   "controller, sampled like the paper's computer) and write the log. "
                                   "The log's metadata holds the plant's true parameters.")
    p.add_argument("--urdf", default=None, help="URDF file or example:NAME (ur5, panda); default: the paper's arm")
    p.add_argument("--plant", choices=("urdf", "eq19"), default="urdf",
                   help="rigid-body plant from the URDF (eq. 15) or the paper's identified eq. 19")
    p.add_argument("--duration", type=float, default=30.0, help="seconds to simulate (default 30)")
    p.add_argument("--rate", type=float, default=1000.0,
                   help="sample and control rate in Hz (default 1000; the paper's computer: 62.5)")
    p.add_argument("--noise", action="store_true",
                   help="potentiometer angles: 12-bit quantisation and 0.5 mrad noise")
    p.add_argument("--no-velocity", action="store_true", help="omit the dq columns (angles only)")
    p.add_argument("--seed", type=int, default=0, help="seed of the trajectory and the noise")
    p.add_argument("--trajectory", default=None, help="play this Fourier trajectory file (from `excite`)")
    p.add_argument("--payload", type=float, default=0.0, help="kg at the tool frame (urdf plant)")
    p.add_argument("--inertia-scale", type=float, default=1.0, help="factor on every link's inertials")
    p.add_argument("--gravity-compensation", type=float, default=None,
                   help="fraction of g(q) cancelled per eq. 16 (default 1 for urdf, 0 for eq19)")
    p.add_argument("--static-ratio", type=float, default=1.0, help="breakaway / sliding Coulomb friction")
    p.add_argument("--delay", action="store_true", help="one-sample computation delay")
    p.add_argument("--format", default=None, choices=("csv", "parquet", "ros2-sqlite3", "ros2-mcap"),
                   help="log format (default: from the output's extension)")
    p.add_argument("-o", "--output", required=True, help="log to write (.csv, .parquet, or a bag folder)")
    p.add_argument("--force", action="store_true", help="replace the output if it exists")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ident.log_files import write_log
    from sim.simulate import DEFAULT_URDF, SimulateRequest, simulate

    request = SimulateRequest(
        urdf=args.urdf or str(DEFAULT_URDF), plant=args.plant, duration=args.duration, rate=args.rate,
        noise=args.noise, velocity=not args.no_velocity, seed=args.seed, trajectory=args.trajectory,
        payload=args.payload, inertia_scale=args.inertia_scale,
        gravity_compensation=args.gravity_compensation, delay=args.delay, static_ratio=args.static_ratio)
    log, result = simulate(request, progress=sys.stderr.isatty())
    path = write_log(log, args.output, fmt=args.format, overwrite=args.force)
    u_peak = np.abs(log.input).max(axis=0)
    print(f"wrote {path}: {log.n_samples} samples of {log.n_joints} joints at {args.rate:g} Hz "
          f"({log.t[-1]:.1f} s, plant {args.plant}, {log.input_kind} input)")
    print(f"  angle range (rad): {np.ptp(result.q, axis=0).round(3).tolist()}")
    print(f"  peak |input|     : {u_peak.round(3).tolist()} "
          f"(saturated {100 * log.metadata['saturated_fraction']:.2f} % of samples)")
    if result.diverged:
        print("  warning: the run diverged and stopped early", file=sys.stderr)
        return 1
    return 0
