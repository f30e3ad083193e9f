"""``pipeline.py identify``: joint logs -> model.json (compact eq. 19 and rigid-body models)."""

from __future__ import annotations

import argparse
import sys


HELP = "fit the compact eq. 19 model and a physically consistent rigid-body model to logs -> model.json"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identify", help=HELP, description=HELP + ". " +
                       "Logs in any format (CSV, Parquet, ROS 2 bags), several at once, weighted by their noise.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="joint logs to fit")
    p.add_argument("--urdf", required=True, help="the arm's URDF (its inertials are the prior) or example:NAME")
    p.add_argument("--validate", default=None, metavar="LOG", help="held-out log to score the models on")
    p.add_argument("--input", dest="input_kind", choices=("torque", "voltage"), default=None,
                   help="what the logs' input is, when they do not say (bags, bare CSV)")
    p.add_argument("--terms", default=None, help="configuration terms of the compact model (JSON); "
                   "default: <urdf>.compact.json beside the URDF")
    p.add_argument("--cutoff", type=float, default=None, help="low-pass cutoff for the angles, Hz (default: auto)")
    p.add_argument("--velocity", choices=("auto", "log", "differentiate"), default="auto",
                   help="velocity from the log's dq columns or by differentiating the angles")
    p.add_argument("--min-speed", type=float, default=0.02,
                   help="rad/s; slower samples are left out of a joint's equations (stiction)")
    p.add_argument("--offset", action="store_true", help="identify a constant torque offset per joint")
    p.add_argument("--no-consistent", action="store_true", help="skip the physically consistent IPOPT stage")
    p.add_argument("--method", default="auto", choices=("auto", "least-squares", "output-error"),
                   help="estimation method: inverse-dynamics least squares, or output error (CasADi multiple "
                        "shooting on the angles; slower, far more accurate on slow angle-only logs). Default "
                        "auto: output error for logs without velocity sampled every 4 ms or slower, else "
                        "least squares (the choice and its reason are recorded in model.json)")
    p.add_argument("--friction-model", default="auto", choices=("auto", "smooth", "scheduled"),
                   help="output error's Coulomb friction: smooth tanh(dq/eps) through reversals and stops, or "
                        "scheduled (the sign of the measured velocity, unsure intervals cut out: for light links "
                        "with large friction, where the smooth model is too stiff for the integrator). Default auto: "
                        "smooth where the integrator can take it and no joint dwells near rest, else scheduled")
    p.add_argument("-o", "--output", required=True, help="model.json to write")
    p.add_argument("--urdf-out", default=None, help="also write the identified URDF (and its actuator file)")
    p.add_argument("--report", default=None, metavar="DIR", help="write plots and verdict.json into DIR")
    p.add_argument("--force", action="store_true", help="replace outputs that exist")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from atomic_io import check_writable
    from ident.conditioning import Conditioning
    from ident.identify import IdentifyRequest, identify
    from ident.model_file import write_model_file

    # refuse before the work, not after it
    for path in (args.output, args.urdf_out):
        if path:
            check_writable(path, args.force)
    request = IdentifyRequest(
        logs=tuple(args.logs), urdf=args.urdf, validate=args.validate, input_kind=args.input_kind,
        terms=args.terms, conditioning=Conditioning(cutoff_hz=args.cutoff, velocity=args.velocity,
                                                    min_speed=args.min_speed),
        offset=args.offset, consistent=not args.no_consistent, method=args.method,
        friction_model=args.friction_model)
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(desc="identify", unit="sample", leave=False)

    last = [""]

    def progress(stage: str, done: int, total: int) -> None:
        if bar is not None:
            if stage != last[0]:
                bar.set_description(f"identify: {stage}")
                bar.unit = "sample" if stage == "regressor" else "step"
            bar.total = total
            bar.n = done
            bar.refresh()
        elif stage != last[0] and stage != "regressor":
            print(f"identify: {stage} ...", file=sys.stderr, flush=True)  # long stages, in logs too
        last[0] = stage

    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        result = identify(request, progress)
    if bar is not None:
        bar.close()
    # library warnings (weakly determined parameters...) read as part of the summary
    for w in caught:
        if not issubclass(w.category, DeprecationWarning):
            print(f"  warning: {w.message}", file=sys.stderr)
    model = result.model_file
    if args.urdf_out:
        from ident.urdf_export import write_identified_urdf

        lay = result.rigid.layout
        act = result.identified.actuators
        write_identified_urdf(result.robot, result.rigid.theta[lay.blocks["inertial"]], args.urdf_out,
                              armature=act.armature, viscous=act.viscous, coulomb=act.coulomb,
                              input_gain=act.input_gain, input_limit=act.input_limit, overwrite=args.force)
        model = replace(model, urdf=str(args.urdf_out))
    write_model_file(model, args.output, overwrite=args.force)
    _summary(result, args)
    if args.report:
        from ident.report import write_report

        write_report(result, args.report, overwrite=args.force)
        print(f"  report: {args.report}/prediction.png, parameters.png, verdict.json")
    return 0 if result.validation.verdict == "pass" else 1


def _summary(result, args) -> None:
    c = result.compact.model
    v = result.validation
    unit = "V" if c.input_kind == "voltage" else "N m"
    fmt = lambda a: "[" + ", ".join(f"{x:.4g}" for x in a) + "]"  # noqa: E731
    print(f"wrote {args.output}" + (f" and {args.urdf_out}" if args.urdf_out else ""))
    src = result.model_file.source
    print(f"  method: {src['method']}" + (f" (auto: {src['method_reason']})" if src["method_requested"] == "auto" else "")
          + (f"; compact form: {src['compact_method']}" if src["compact_method"] != src["method"] else ""))
    oe = src.get("output_error", {}).get("rigid")
    if oe:
        print(f"  output error: {oe['friction']} Coulomb friction, {oe['substeps']} exponential RK4 step(s) per sample"
              + (f", {oe['cut_fraction']:.0%} of sample intervals cut (direction not sure)"
                 if oe["friction"] == "scheduled" else ""))
    print(f"  compact eq. 19 ({unit}): inertia {fmt(c.inertia)}  viscous {fmt(c.viscous)}  coulomb {fmt(c.coulomb)}")
    print(f"  nominal K (eq. 20): {fmt(c.viscous)}")
    r = result.rigid
    print(f"  rigid body: {r.base.r} base parameters, condition number {r.ls.condition:.3g}, "
          f"physically consistent: {v.consistent} (cost x{r.consistent_cost:.4f} of the unconstrained estimate)")
    print(f"  {v.on} torque NRMSE per joint: {fmt(v.nrmse)}  (compact: {fmt(v.nrmse_compact)})")
    if result.truth:
        t = result.truth
        ls = f"; least squares {t['base_median_rel_error_ls']:.4%}" if src["method"] != "least-squares" else ""
        print(f"  against the simulator's truth: base median rel. error {t['base_median_rel_error']:.4%} "
              f"({src['method']}{ls}), "
              f"{t['base_median_rel_error_consistent']:.4%} (consistent); M(q) {t['mass_matrix_median_rel_error']:.3%}, "
              f"g(q) {t['gravity_median_rel_error']:.3%}")
    print(f"  verdict: {v.verdict.upper()}" + ("" if not v.reasons else " - " + "; ".join(v.reasons)))
    for w in v.warnings:
        print(f"  warning: {w}")
