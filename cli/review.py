"""``pipeline.py review``: a log in Meshcat -- the arm moving, the desired and actual tool paths."""

from __future__ import annotations

import argparse
import sys
import webbrowser
from pathlib import Path

HELP = "show a log in Meshcat: the arm's motion, the desired and actual tool paths, the error"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("review", help=HELP, description=(
        "Show a joint log in Meshcat: the arm (its URDF visuals) moving as logged, the desired "
        "tool path (green) and the actual one coloured by the error, red balls where the error "
        "is largest. --html writes a self-contained page that opens offline, --png a picture "
        "(headless Chromium); without either, a live viewer is served on localhost until Ctrl-C. "
        "Paths: the log's x, y, z and x_ref, y_ref, z_ref columns when it has them, else forward "
        "kinematics of q and q_ref1..n (see docs/review.md)."))
    p.add_argument("log", help="joint log: .csv, .parquet or a ROS 2 bag folder")
    p.add_argument("--urdf", default=None,
                   help="URDF file or example:NAME (ur5, panda); default: the log's own, else the paper's arm")
    p.add_argument("--frame", default=None, help="tool frame for the paths (default: 'tool', else the last frame)")
    p.add_argument("--html", metavar="OUT", default=None, help="write the animated review page here")
    p.add_argument("--png", metavar="OUT", default=None, help="write a picture here (needs Chromium)")
    p.add_argument("--at", type=float, metavar="SECONDS", default=None,
                   help="pose of the picture, s from the log's start (default: where the error is largest)")
    p.add_argument("--fps", type=float, default=30.0,
                   help="animation frames per second (default 30; long logs get fewer, at most 3000 frames)")
    p.add_argument("--open", action="store_true", help="open the page (or the live viewer) in a browser")
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(func=run)


def _mm(metres: float) -> str:
    return f"{1e3 * metres:.2f} mm"


def _print_summary(review) -> None:  # noqa: ANN001 - a viz.Review
    s = review.summary()
    print(f"review of {review.source} on {review.robot.name} ({s['urdf']}), frame {s['frame']!r}: "
          f"{s['samples']} samples, {s['duration']:.2f} s; animation {s['frames']} frames at {s['fps']:.3g} fps")
    print(f"  actual path : {s['actual_source']}")
    print(f"  desired path: {s['desired_source'] or 'none in the log (no x_ref, y_ref, z_ref; no q_ref columns)'}")
    if "error_max" in s:
        print(f"  error |actual - desired|: rms {_mm(s['error_rms'])}, max {_mm(s['error_max'])} at "
              f"t = {s['t_error_max'] - float(review.paths.t[0]):.2f} s")
    for note in s["notes"]:
        print(f"  note: {note}")


def run(args: argparse.Namespace) -> int:
    from atomic_io import check_writable
    from errors import ConfigError
    from viz.review import ReviewOptions, load_review, write_review_html, write_review_png
    from viz.screenshot import find_chromium

    if args.fps <= 0:
        raise ConfigError(f"--fps {args.fps:g}: must be > 0")
    if args.at is not None and args.png is None:
        raise ConfigError("--at chooses the pose of the picture: use it with --png")
    for out in (args.html, args.png):  # fail before the work, not after it
        if out is not None:
            check_writable(out, args.force)
    if args.png is not None:
        find_chromium()
    review = load_review(args.log, args.urdf, ReviewOptions(frame=args.frame, fps=args.fps))
    _print_summary(review)
    if args.html is None and args.png is None:
        return _serve(review, args.open)
    if args.html is not None:
        path = write_review_html(review, args.html, overwrite=args.force)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB; opens offline in any browser)")
    if args.png is not None:
        k = review.pose_index(args.at)
        path = write_review_png(review, args.png, at=args.at, overwrite=args.force)
        print(f"wrote {path} (pose at t = {float(review.paths.t[k] - review.paths.t[0]):.2f} s)")
    if args.open:
        webbrowser.open(Path(args.html or args.png).resolve().as_uri())
    return 0


def _serve(review, open_browser: bool) -> int:  # noqa: ANN001 - a viz.Review
    from viz.live import LiveViewer, signals_as_interrupt, wait_forever
    from viz.review import draw_review

    serving = False
    with signals_as_interrupt() as received:
        try:
            with LiveViewer() as viewer:
                draw_review(viewer.vis, review)
                serving = True
                print(f"viewer: {viewer.url}  (localhost only; Ctrl-C to stop)")
                print(f"  meshcat server pid {viewer.pid}, commands on {viewer.zmq_url}", flush=True)
                if open_browser:
                    webbrowser.open(viewer.url)
                wait_forever()
        except KeyboardInterrupt:
            why = received[0] if received else "Ctrl-C"
            print(f"stopped ({why}): the meshcat server is shut down", file=sys.stderr)
    return 0 if serving else 130
