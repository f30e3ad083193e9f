"""``pipeline.py excite``: an optimised exciting trajectory for identification, as a file
``simulate --trajectory`` plays and a real arm's tracking controller can follow."""

from __future__ import annotations

import argparse
import json

import numpy as np

HELP = "optimise a Fourier exciting trajectory (condition number or D-optimality) -> trajectory JSON"


def register(sub: argparse._SubParsersAction) -> None:
    from ident.excitation_design import DEFAULT_HARMONICS, DEFAULT_PERIOD

    p = sub.add_parser("excite", help=HELP,
                       description="Optimise the Fourier coefficients (and centre) of a periodic joint "
                                   "trajectory with CasADi/IPOPT so the base parameters of the rigid-body "
                                   "model are well determined, within the position, velocity, (acceleration) "
                                   "and input limits. Play it with `simulate --trajectory`.")
    p.add_argument("--urdf", default=None, help="URDF file or example:NAME (ur5, panda); default: the paper's arm")
    p.add_argument("-o", "--output", required=True, help="trajectory file to write (.json)")
    p.add_argument("--harmonics", type=int, default=DEFAULT_HARMONICS,
                   help=f"harmonics per joint (default {DEFAULT_HARMONICS})")
    p.add_argument("--period", type=float, default=DEFAULT_PERIOD,
                   help=f"period in s; harmonics at l/period Hz (default {DEFAULT_PERIOD:g})")
    p.add_argument("--criterion", choices=("cond", "dopt"), default="dopt",
                   help="dopt: -log det of the information matrix (default); cond: its condition number")
    p.add_argument("--seed", type=int, default=0, help="seed of the first random start (default 0)")
    p.add_argument("--starts", type=int, default=4, help="random starts; the best is kept (default 4)")
    p.add_argument("--position-margin", type=float, default=0.05, help="rad kept from every joint limit (default 0.05)")
    p.add_argument("--velocity-fraction", type=float, default=0.9,
                   help="peak velocity as a fraction of the URDF's limit (default 0.9)")
    p.add_argument("--input-fraction", type=float, default=0.85,
                   help="peak feedforward input as a fraction of the input limit, room for feedback (default 0.85)")
    p.add_argument("--acceleration-limit", type=float, default=None, help="rad/s^2 bound on every joint (default none)")
    p.add_argument("--fixed-centre", action="store_true", help="keep the centre at the arm's home posture")
    p.add_argument("--force", action="store_true", help="replace the output if it exists")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from atomic_io import check_writable, write_text_atomic
    from ident.excitation_design import design_excitation
    from robot.model import load_robot
    from sim.simulate import DEFAULT_URDF

    check_writable(args.output, args.force)   # fail before the optimisation, not after
    robot = load_robot(args.urdf or str(DEFAULT_URDF))
    traj, report = design_excitation(
        robot, args.harmonics, args.period, args.criterion, free_centre=not args.fixed_centre,
        position_margin=args.position_margin, velocity_fraction=args.velocity_fraction,
        input_fraction=args.input_fraction, acceleration_limit=args.acceleration_limit,
        starts=args.starts, seed=args.seed)
    doc = traj.to_dict()
    doc["design"] = report.to_dict()   # extra key: FourierTrajectory.from_dict reads only its own
    path = write_text_atomic(args.output, json.dumps(doc, indent=1) + "\n", overwrite=args.force)

    label = "log cond" if report.criterion == "cond" else "-log det(W'W/N)"
    span = report.position_range[:, 1] - report.position_range[:, 0]
    room = np.minimum(report.position_range[:, 0] - report.lower, report.upper - report.position_range[:, 1])
    print(f"wrote {path}: {robot.n} joints, {args.harmonics} harmonics, period {args.period:g} s "
          f"({report.seconds:.1f} s, {len(report.starts)} starts)")
    print(f"  criterion {report.criterion}: {label} = {report.value:.4g}")
    print(f"  condition number : {report.condition:.4g} scaled, {report.raw_condition:.4g} raw "
          f"(random start: {report.start_condition:.4g})")
    print(f"  position range   : {np.round(span, 3).tolist()} rad, closest to a limit {np.round(room, 3).tolist()} rad")
    print(f"  peak velocity    : {np.round(100 * report.velocity_usage, 1).tolist()} % of the limit")
    print(f"  peak input       : {np.round(100 * report.input_usage, 1).tolist()} % of the limit")
    print(f"  peak acceleration: {np.round(report.acceleration_peak, 3).tolist()} rad/s^2")
    return 0
