"""``pipeline.py track``: run a controller round the paper's circle, score it (Ip) -> run log + Fig. 5 plot."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "run a controller on the arm round the paper's circle, score it by Ip -> run log and X-Z trace plot"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help=HELP, description=(
        "The paper's experiment (section 4, Fig. 5): the tool draws a 10 cm circle in a vertical plane at "
        "0.2 rad/s under eq. 22 (U = -0.8) and an inner loop, sampled every 16 ms, from rest at the top of the "
        "circle; scored by the paper's Ip (m^2). Defaults are the paper's case (PAPER_NOTES section 5) with "
        "eq. 23 at T = 3 on the eq. 19 plant. A diverging run is reported as such (exit status 1), not scored. "
        "docs/tracking.md explains every number."))
    p.add_argument("--plant", choices=("eq19", "urdf"), default="eq19",
                   help="the paper's eq. 19 (default) or the rigid arm of the URDF (Pinocchio, eq. 15)")
    p.add_argument("--urdf", default=None, help="the arm's URDF (default: the bundled paper's arm)")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--controller", default=None, metavar="controller.json",
                     help="a controller from `synthesize` (its T, variant, U, Ts, limits, circle)")
    who.add_argument("--no-mfcs", action="store_true", help="eq. 22 alone, v = u (Fig. 5 (a))")
    who.add_argument("--T", default=None,
                     help="MFCS with this T: one value, 'T1,T2,T3' (1/s), or 'auto' (synthesize on --model)")
    who.add_argument("--baseline", choices=("pid", "ct", "ct-rigid", "ct-compact"), default=None,
                     help="joint-space PID, or computed torque with the identified model (ct: rigid body on the "
                          "urdf plant, eq. 19 on the eq19 plant)")
    p.add_argument("--model", default=None, metavar="model.json",
                   help="identified model for K (eq. 20), the baselines and --T auto (default: the paper's)")
    p.add_argument("--variant", choices=("paper", "exact", "dob"), default=None,
                   help="inner loop with --T: eq. 23 as printed (default), v = u + T int(u - K thd), or a DOB")
    p.add_argument("--U", type=float, default=None, help="eq. 22's gain, 1/s (default -0.8)")
    p.add_argument("--omega", type=float, default=None, help="angular velocity on the circle, rad/s (default 0.2)")
    p.add_argument("--radius", type=float, default=None, help="circle radius, m (default 0.05)")
    p.add_argument("--centre", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="circle centre in the shoulder frame, m (default 0.30 0.10 0.00)")
    p.add_argument("--Ts", type=float, default=None, help="sample period, s (default 0.016)")
    p.add_argument("--periods", type=float, default=1.0, help="turns of the circle (default 1; Ip is the first's)")
    p.add_argument("--noise", action="store_true", help="the paper's potentiometers: 12-bit, 0.5 mrad noise")
    p.add_argument("--delay", type=int, choices=(0, 1), default=None, help="computation delay, samples (default 0)")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--gravity-compensation", type=float, default=None,
                   help="fraction of the nominal gravity eq. 16 cancels (default 0 on eq19, 1 on urdf)")
    p.add_argument("--gravity-residual", type=float, default=0.0,
                   help="eq19: add this fraction of the rigid arm's gravity g(q)/D, uncancelled")
    p.add_argument("--payload", type=float, default=0.0, help="kg at the tool (urdf plant; eq. 16 does not know it)")
    p.add_argument("--inertia-scale", type=float, default=1.0, help="factor on the true plant's inertia")
    p.add_argument("--static-ratio", type=float, default=1.0, help="breakaway / sliding Coulomb friction")
    p.add_argument("--vmax", type=float, default=None, help="controller output limit, V (default 10, the amplifier's)")
    p.add_argument("--physics-dt", type=float, default=4e-3, help="largest RK4 step, s (default 0.004)")
    p.add_argument("-o", "--output", required=True, metavar="RUN", help="run log to write (.parquet, .csv, bag)")
    p.add_argument("--format", default=None, choices=("csv", "parquet", "ros2-sqlite3", "ros2-mcap"),
                   help="run log format (default: from the extension)")
    p.add_argument("--plot", default=None, metavar="PNG", help="X-Z trace plot (default: RUN's name + .xz.png)")
    p.add_argument("--no-plot", action="store_true", help="do not write the plot")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout (and nothing else)")
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(func=run)


def parse_T(text: str | None):
    """``--T``: None, ``"auto"``, one float, or a tuple of three."""
    from errors import ConfigError

    if text is None:
        return None
    if text.strip().lower() == "auto":
        return "auto"
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError as exc:
        raise ConfigError(f"--T {text!r}: give 'auto', a number, or 'T1,T2,T3' in 1/s") from exc
    return values[0] if len(values) == 1 else values


def plot_path(output: str) -> Path:
    """The default plot beside the run log: ``run.parquet`` -> ``run.xz.png``."""
    p = Path(output)
    return p.with_name(p.name[: len(p.name) - len(p.suffix)] + ".xz.png") if p.suffix else p.with_name(p.name + ".xz.png")


def _mm(x: float | None) -> str:
    return "-" if x is None else f"{1e3 * x:.3g} mm"


def _print(result, wrote: list[str]) -> None:  # noqa: ANN001 - a control.track.TrackResult
    s = result.summary
    meta = result.log.metadata
    task = meta["task"]
    req = result.request
    c = meta["controller"]
    outer = f"U {c['U']:g} 1/s" if "U" in c else "joint space (no eq. 22)"
    print(f"track: {s['controller']} on the {req.plant} plant; circle centre {task['centre']} m, r {task['radius']} m, "
          f"w {task['omega']} rad/s; {outer}; Ts {1e3 * meta['sample_period']:g} ms; "
          f"noise {'on' if req.noise else 'off'}; delay {c.get('delay_samples', 0)}")
    if s["diverged"]:
        when = "" if s["t_diverged_s"] is None else f" at t = {s['t_diverged_s']:.2f} s"
        print(f"  DIVERGED: {s['diverged_reason']}{when}; no Ip")
    else:
        print(f"  Ip = {s['Ip']:.7g} m^2  (paper's definition: sum over k = 0..{s['Ip_samples'] - 1} of the squared "
              f"X-Z error of the tool, 16 ms samples; RMS X-Z error {_mm(s['Ip_rms_error_m'])})")
        if s.get("paper_Ip") is not None:
            print(f"       the paper: {s['paper_Ip']:.7g} m^2 (ours / paper's = {s['Ip_over_paper']:.3g})")
    print(f"  task error |x - x_d|: rms {_mm(s['task_error_rms_m'])}, max {_mm(s['task_error_max_m'])} at "
          f"t = {s['t_task_error_max_s']:.2f} s; Y rms {_mm(s['y_error_rms_m'])}")
    peak = ", ".join(f"{v:.3g}" for v in s["input_peak_V"])
    chat = ", ".join(f"{v:.3g}" for v in s["chattering_V"])
    lim = max(s["input_limit_V"])
    sat = (f"SATURATED on {100 * s['saturated_fraction']:.1f} % of samples" if s["saturated"] else "not saturated")
    print(f"  input: peak [{peak}] V of +-{lim:g} V ({sat}); chattering [{chat}] V rms of the 2nd difference")
    cert = c.get("certificate")
    if cert is not None:
        print(f"  certificate of the controller: {cert}")
    for w in s.get("warnings", []):
        print(f"  WARNING: {w}", file=sys.stderr)
    for line in wrote:
        print(f"wrote {line}")


def run(args: argparse.Namespace) -> int:
    from atomic_io import check_writable
    from control.track import DEFAULT_URDF, TrackRequest, track, write_trace_plot
    from ident.log_files import write_log

    request = TrackRequest(
        plant=args.plant, urdf=args.urdf or str(DEFAULT_URDF), controller=args.controller, no_mfcs=args.no_mfcs,
        T=parse_T(args.T), baseline=args.baseline, model=args.model, variant=args.variant, U=args.U,
        omega=args.omega, radius=args.radius, centre=None if args.centre is None else tuple(args.centre), Ts=args.Ts,
        periods=args.periods, noise=args.noise, delay=args.delay, seed=args.seed,
        gravity_compensation=args.gravity_compensation, gravity_residual=args.gravity_residual,
        payload=args.payload, inertia_scale=args.inertia_scale, static_ratio=args.static_ratio, vmax=args.vmax,
        physics_dt=args.physics_dt)
    request.validate()
    plot = None if args.no_plot else Path(args.plot) if args.plot else plot_path(args.output)
    check_writable(args.output, args.force)     # refuse before the work, not after it
    if plot is not None:
        check_writable(plot, args.force)
    result = track(request, progress=sys.stderr.isatty() and not args.json)
    wrote = [str(write_log(result.log, args.output, fmt=args.format, overwrite=args.force))]
    if plot is not None:
        wrote.append(str(write_trace_plot(result, plot, overwrite=args.force)))
    if args.json:
        print(json.dumps(result.summary, indent=2))
        for line in wrote:
            print(f"wrote {line}", file=sys.stderr)
    else:
        _print(result, wrote)
    return 1 if result.diverged else 0
