"""``pipeline.py run``: the whole pipeline on the bundled arm, end to end, with a report.

Steps, each through the same sub-command a user would type (so ``run`` exercises the public
interface and its outputs are the files the steps always write)::

    simulate  excitation log (the arm's designed excitation) and a held-out log
    identify  -> model.json, the identified URDF, the identification report
    synthesize --T auto -> controller.json, Bode / Nyquist / Gershgorin plots
    track     the paper's circle with MFCS and without -> run logs, X-Z traces
    review    -> Meshcat HTML of both runs
    report    -> report.md and report.html linking everything

A failing step says which and why; what earlier steps wrote stays.
"""

from __future__ import annotations

import argparse
import time
from datetime import datetime
from pathlib import Path

HELP = "the whole pipeline on the bundled arm: simulate -> identify -> synthesize -> track -> review -> report"

ROOT = Path(__file__).resolve().parent.parent
URDF = ROOT / "urdf" / "dd_arm.urdf"
EXCITATION = ROOT / "urdf" / "dd_arm.excitation.json"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help=HELP, description=HELP + ". " + __doc__.split("\n\n")[1].strip().splitlines()[0])
    p.add_argument("-o", "--output", default=None,
                   help="folder for everything (default: runs/run-YYYYmmdd-HHMMSS, a new one each time)")
    p.add_argument("--rate", type=float, default=62.5,
                   help="sample rate of the simulated logs, Hz (default 62.5: the paper's 16 ms computer)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds of excitation log (default 60)")
    p.add_argument("--no-noise", action="store_true", help="ideal angle sensors (default: potentiometers)")
    p.add_argument("--png", action="store_true", help="also render review pictures (needs Chromium)")
    p.add_argument("--force", action="store_true", help="reuse an existing output folder, replacing its files")
    p.set_defaults(func=run)


class StepFailed(Exception):
    pass


def run(args: argparse.Namespace) -> int:
    from errors import OutputExistsError, PipelineError
    from pipeline import main as pipeline_main

    out = Path(args.output) if args.output else ROOT / "runs" / datetime.now().strftime("run-%Y%m%d-%H%M%S")
    if out.exists() and any(out.iterdir()) and not args.force:
        raise OutputExistsError(f"{out}: exists and is not empty; choose another folder or pass --force")
    out.mkdir(parents=True, exist_ok=True)
    force = ["--force"]
    noise = [] if args.no_noise else ["--noise", "--no-velocity"]
    rate = [f"--rate={args.rate:g}"]
    steps = [
        ("simulate excitation", ["simulate", "--urdf", str(URDF), "--trajectory", str(EXCITATION),
                                 "--duration", f"{args.duration:g}", *rate, *noise, "--seed", "1",
                                 "-o", str(out / "excitation.parquet"), *force]),
        ("simulate held-out", ["simulate", "--urdf", str(URDF), "--duration", "30", *rate, *noise, "--seed", "2",
                               "-o", str(out / "held_out.parquet"), *force]),
        ("identify", ["identify", str(out / "excitation.parquet"), "--urdf", str(URDF),
                      "--validate", str(out / "held_out.parquet"), "-o", str(out / "model.json"),
                      "--urdf-out", str(out / "dd_arm_identified.urdf"), "--report", str(out / "identification"),
                      *force]),
        ("synthesize", ["synthesize", str(out / "model.json"), "--T", "auto", "-o", str(out / "controller.json"),
                        "--plots", str(out / "synthesis"), *force]),
        ("track with MFCS", ["track", "--plant", "urdf", "--controller", str(out / "controller.json"), *noise[:1],
                             "-o", str(out / "track_mfcs.parquet"), "--plot", str(out / "track_mfcs.png"), *force]),
        ("track without MFCS", ["track", "--plant", "urdf", "--no-mfcs", *noise[:1],
                                "-o", str(out / "track_no_mfcs.parquet"), "--plot", str(out / "track_no_mfcs.png"),
                                *force]),
        ("review with MFCS", ["review", str(out / "track_mfcs.parquet"), "--html", str(out / "review_mfcs.html"),
                              *(["--png", str(out / "review_mfcs.png")] if args.png else []), *force]),
        ("review without MFCS", ["review", str(out / "track_no_mfcs.parquet"),
                                 "--html", str(out / "review_no_mfcs.html"), *force]),
    ]
    timings: list[tuple[str, float, int]] = []
    t_all = time.perf_counter()
    for i, (name, argv) in enumerate(steps, 1):
        print(f"\n[{i}/{len(steps) + 1}] {name}: pipeline.py {' '.join(argv[:1])} ...", flush=True)
        t0 = time.perf_counter()
        try:
            rc = pipeline_main(argv)
        except PipelineError as exc:  # main() prints these itself; other exceptions are bugs
            rc = 2
            print(f"error: {exc}")
        except SystemExit as exc:  # argparse refusing the step's arguments
            rc = exc.code if isinstance(exc.code, int) else 2
        timings.append((name, time.perf_counter() - t0, rc))
        # identify returns 1 for a failed verdict, synthesize for a refused certificate:
        # the report shows both; only a step that produced nothing stops the run
        if rc == 2 or (rc == 1 and name.startswith(("simulate", "track", "review"))):
            print(f"\nrun stopped: step '{name}' failed (exit {rc}); what earlier steps wrote is in {out}")
            _write_report(out, timings, failed=name)
            return 2
    print(f"\n[{len(steps) + 1}/{len(steps) + 1}] report ...", flush=True)
    report = _write_report(out, timings)
    print(f"\ndone in {time.perf_counter() - t_all:.0f} s: {report}")
    return 0


def _write_report(out: Path, timings: list[tuple[str, float, int]], failed: str | None = None) -> Path:
    from report.run_report import write_run_report

    return write_run_report(out, timings, failed)
