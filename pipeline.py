#!/usr/bin/env python3
"""Identification and MFCS control pipeline for a direct-drive arm: the command line.

Each sub-command is one step of the pipeline and reads and writes the files between the
steps (logs, model.json, controller.json, run logs). Each lives in ``cli/<step>.py``,
which only parses, calls the library and prints; the work is in ``robot/``, ``sim/``,
``ident/``, ``control/`` and ``viz/``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

# Multi-threaded BLAS stalls on these small matrices (a 576 x 52 SVD took 0.7 s instead of
# 1.5 ms on a 2-core machine); one thread is faster for everything this project does. Set
# before anything imports numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from errors import PipelineError  # noqa: E402

#: The steps, in pipeline order (module names in ``cli/``).
STEPS: tuple[str, ...] = ("simulate", "excite", "identify", "synthesize", "track", "reproduce", "montecarlo",
                          "review", "run")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pipeline.py", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="STEP", title="steps")
    for step in STEPS:
        importlib.import_module(f"cli.{step}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except PipelineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
