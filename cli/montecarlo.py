"""``pipeline.py montecarlo``: Ip and failures per controller over N perturbed plants -> DIR/montecarlo.{md,json,png}."""

from __future__ import annotations

import argparse
import json
import sys

HELP = "Monte Carlo robustness: Ip and failures per controller over N plants with perturbed parameters"


def register(sub: argparse._SubParsersAction) -> None:
    from control.montecarlo import DEFAULT_CONTROLLERS

    p = sub.add_parser("montecarlo", help=HELP, description=(
        "Draw N true plants with every parameter perturbed uniformly within stated bounds (inertia +-30 %, "
        "armature +-30 %, viscous +-10 %, Coulomb +-50 %, D +-10 % per joint; payload 0-0.2 kg and eq. 16 "
        "cancelling 90-100 % of the gravity on the rigid arm; configuration terms +-50 % and 0-0.5 g of residual "
        "gravity on eq. 19), run each controller round the paper's circle on each, and report the distribution "
        "of Ip and the failures per controller. Runs on all cores (concurrent.futures); the library takes any "
        "map function, so Dask or Ray can be the backend (docs/tracking.md)."))
    p.add_argument("--n", type=int, default=50, help="plants drawn (default 50)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                   help="comma-separated: none, paper:T, exact:T, dob:T (T or T1/T2/T3), auto, exact-auto, dob-auto, "
                        f"pid, ct, ct-rigid, ct-compact, file:controller.json (default {','.join(DEFAULT_CONTROLLERS)})")
    p.add_argument("--plant", choices=("urdf", "eq19"), default="urdf", help="plant family (default urdf)")
    p.add_argument("--model", default=None, metavar="model.json",
                   help="identified model for the auto designs and the baselines (default: the paper's)")
    p.add_argument("--no-noise", action="store_true", help="ideal angle sensors (default: the paper's potentiometers)")
    p.add_argument("--delay", type=int, choices=(0, 1), default=0, help="computation delay, samples")
    p.add_argument("--seed", type=int, default=0, help="seed of the plants and the noise")
    p.add_argument("-o", "--output", default="runs/montecarlo", metavar="DIR", help="output folder (runs/montecarlo)")
    p.add_argument("--json", action="store_true", help="print the per-controller statistics as JSON on stdout")
    p.add_argument("--force", action="store_true", help="replace earlier outputs in DIR")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from atomic_io import check_writable
    from control.montecarlo import MonteCarloRequest, markdown, montecarlo, write_outputs

    for name in ("montecarlo.md", "montecarlo.json", "montecarlo.png"):   # refuse before the work
        check_writable(Path(args.output) / name, args.force)
    request = MonteCarloRequest(n=args.n, controllers=tuple(c.strip() for c in args.controllers.split(",") if c.strip()),
                                plant=args.plant, seed=args.seed, noise=not args.no_noise, delay=args.delay,
                                model=args.model)
    result = montecarlo(request, jobs=args.jobs, progress=sys.stderr.isatty())
    paths = write_outputs(result, args.output, overwrite=args.force)
    if args.json:
        print(json.dumps(result.stats(), indent=2))
    else:
        print(markdown(result).strip())
    for p in paths:
        print(f"wrote {p}", file=sys.stderr if args.json else sys.stdout)
    return 0
