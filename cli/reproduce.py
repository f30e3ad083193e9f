"""``pipeline.py reproduce``: the paper's table, Fig. 5, sweeps, robustness and baselines -> DIR/reproduce.md + PNGs."""

from __future__ import annotations

import argparse
import sys

HELP = "reproduce the paper's experiment: its Ip table, Fig. 5, T and U sweeps, robustness, baselines"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help=HELP, description=(
        "Run the paper's experiment and everything around it (docs/tracking.md): the Ip table (no MFCS, T = 2, "
        "T = 3; the paper's values beside ours, with noise and delay), the certified --T auto design and the whole "
        "loop from data (simulate -> identify -> synthesize -> track), Fig. 5 (a)-(c), an error budget, T and U "
        "sweeps, robustness (gravity cancellation, payload, parameter changes) and the baselines (MFCS variants, "
        "DOB, joint PID, computed torque). Writes DIR/reproduce.md, reproduce.json and the PNGs; every number "
        "comes from this run."))
    p.add_argument("-o", "--output", default="runs/reproduce", metavar="DIR", help="output folder (runs/reproduce)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--model", default=None, metavar="model.json",
                   help="use this identified model for the whole-loop rows instead of simulating and identifying")
    p.add_argument("--seed", type=int, default=0, help="noise seed of every run")
    p.add_argument("--force", action="store_true", help="replace the outputs of an earlier run in DIR")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from control.reproduce import ReproduceRequest, reproduce

    result = reproduce(ReproduceRequest(out_dir=args.output, model=args.model, seed=args.seed, force=args.force),
                       jobs=args.jobs, progress=sys.stderr.isatty())
    table = result.markdown.split("## 1. The paper's table", 1)[1].split("## 2.", 1)[0]
    print(f"reproduce: {len(result.summaries)} runs in {result.facts['seconds']:.0f} s")
    print(table.strip())
    for err in result.facts["errors"].values():
        print(f"  WARNING: a run failed: {err}", file=sys.stderr)
    if "error" in result.facts["loop"]:
        print(f"  WARNING: the whole loop from data failed: {result.facts['loop']['error']}", file=sys.stderr)
    for p in result.paths:
        print(f"wrote {p}")
    return 0
