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
    p.add_argument("--select-by", choices=("criterion", "output-error"), default="criterion",
                   help="which start is kept: the best criterion (default), or output-error: each start "
                        "simulated as a 60 s log at 16 ms with potentiometer noise on the URDF's own model and "
                        "fitted by output error, the one with the smallest worst Coulomb std kept (about 10 s "
                        "per start on the paper's arm)")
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

    def design(starts: int, seed: int):
        return design_excitation(
            robot, args.harmonics, args.period, args.criterion, free_centre=not args.fixed_centre,
            position_margin=args.position_margin, velocity_fraction=args.velocity_fraction,
            input_fraction=args.input_fraction, acceleration_limit=args.acceleration_limit,
            starts=starts, seed=seed)

    selection = None
    if args.select_by == "output-error":
        from ident.excitation_selection import select_for_output_error

        designs = [design(1, args.seed + s) for s in range(args.starts)]
        best, scores = select_for_output_error(
            args.urdf or str(DEFAULT_URDF), [t for t, _ in designs],
            progress=lambda done, total: print(f"  output error scored {done}/{total} starts", flush=True))
        for s, score in enumerate(scores):
            worst = np.nanmax(score.coulomb_std) if np.any(np.isfinite(score.coulomb_std)) else None
            print(f"  start {args.seed + s}: worst Coulomb std " + ("none (no Coulomb friction)" if worst is None
                                                                     else f"{worst:.2%}")
                  + f", median base std {score.base_median_std:.2%}" + ("  <- kept" if s == best else ""))
        traj, report = designs[best]
        selection = {"by": "output-error", "kept_seed": args.seed + best,
                     "scores": {str(args.seed + s): sc.to_dict() for s, sc in enumerate(scores)}}
    else:
        traj, report = design(args.starts, args.seed)
    doc = traj.to_dict()
    doc["design"] = report.to_dict()   # extra key: FourierTrajectory.from_dict reads only its own
    if selection is not None:
        doc["design"]["selection"] = selection
    path = write_text_atomic(args.output, json.dumps(doc, indent=1) + "\n", overwrite=args.force)

    label = "log cond" if report.criterion == "cond" else "-log det(W'W/N)"
    span = report.position_range[:, 1] - report.position_range[:, 0]
    room = np.minimum(report.position_range[:, 0] - report.lower, report.upper - report.position_range[:, 1])
    how = (f"start {selection['kept_seed']} of seeds {args.seed}-{args.seed + args.starts - 1}, kept by output error"
           if selection is not None
           else f"{report.seconds:.1f} s, {len(report.starts)} starts")
    print(f"wrote {path}: {robot.n} joints, {args.harmonics} harmonics, period {args.period:g} s ({how})")
    print(f"  criterion {report.criterion}: {label} = {report.value:.4g}")
    print(f"  condition number : {report.condition:.4g} scaled, {report.raw_condition:.4g} raw "
          f"(random start: {report.start_condition:.4g})")
    print(f"  position range   : {np.round(span, 3).tolist()} rad, closest to a limit {np.round(room, 3).tolist()} rad")
    print(f"  peak velocity    : {np.round(100 * report.velocity_usage, 1).tolist()} % of the limit")
    print(f"  peak input       : {np.round(100 * report.input_usage, 1).tolist()} % of the limit")
    print(f"  peak acceleration: {np.round(report.acceleration_peak, 3).tolist()} rad/s^2")
    return 0
