"""``pipeline.py synthesize``: the MFCS controller for an identified model -> controller.json."""

from __future__ import annotations

import argparse
import sys

HELP = "design the MFCS controller on model.json (f(s), certificate, runtime) -> controller.json"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synthesize", help=HELP,
                       description="Choose f(s) = T/(s + T) per joint (--T auto: the largest T the sampled loop "
                                   "accepts with margin), certify robust stability (Props. 1-4, Rosenbrock, and the "
                                   "exact sampled loop over the configuration/parameter family), write "
                                   "controller.json, plots and C code. docs/control.md explains every number.")
    p.add_argument("model", help="model.json from `identify` (or the paper's eq. 19/20 model)")
    p.add_argument("--T", default="auto",
                   help="'auto' (default), one value for every joint, or one per joint 'T1,T2,T3' (1/s)")
    p.add_argument("--U", type=float, default=-0.8, help="outer-loop gain of eq. 22, 1/s, < 0 (default -0.8)")
    p.add_argument("--Ts", type=float, default=0.016, help="sampling period, s (default 0.016)")
    p.add_argument("--vmax", type=float, default=None,
                   help="input bound on the task, V (default: the model's input limit)")
    p.add_argument("--delay", action="store_true", help="one-sample computation delay in the loop")
    p.add_argument("--variant", choices=("paper", "exact", "dob", "none"), default="paper",
                   help="inner loop: eq. 23 as printed (default), v = u + T int(u - K thd), a disturbance "
                        "observer, or none (v = u)")
    p.add_argument("--anti-windup", choices=("clamp", "none"), default="clamp", help="runtime anti-windup")
    p.add_argument("--max-sensitivity", type=float, default=2.0,
                   help="bound on |S| at the plant input (default 2: modulus margin 0.5)")
    p.add_argument("--noise-gain", type=float, default=1.0,
                   help="bound on ||Gn||_2, joint noise over sensor noise (default 1)")
    p.add_argument("--coverage", type=float, default=3.0,
                   help="standard deviations the parameter family spans (default 3)")
    p.add_argument("--family", choices=("both", "compact", "rigid"), default="both",
                   help="plants the certificate covers: eq. 19 and the rigid body (default), or one of them")
    p.add_argument("-o", "--output", required=True, help="controller.json to write")
    p.add_argument("--plots", default=None, help="folder for bode.png, nyquist.png, gershgorin.png")
    p.add_argument("--c-out", default=None, help="folder for the C runtime (mfcs.c, mfcs.h, config, replay)")
    p.add_argument("--force", action="store_true",
                   help="replace existing outputs, and accept a manual T the certificate refuses (loudly)")
    p.set_defaults(func=run)


def _parse_T(text: str):
    from errors import ConfigError

    if text.strip().lower() == "auto":
        return "auto"
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError as exc:
        raise ConfigError(f"--T {text!r}: give 'auto', a number, or 'T1,T2,T3' in 1/s") from exc
    return values[0] if len(values) == 1 else values


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from atomic_io import check_writable
    from control.controller_file import controller_document, write_controller_file
    from control.design import DesignRequest, synthesize
    from control.export_c import check_c_dir, export_c
    from control.plots import PLOT_NAMES, write_plots
    from ident.model_file import file_sha256, read_model_file

    model = read_model_file(args.model)
    # refuse before the work, not after it
    check_writable(args.output, args.force)
    if args.plots:
        for name in PLOT_NAMES:
            check_writable(Path(args.plots) / name, args.force)
    if args.c_out:
        check_c_dir(args.c_out, args.force)
    request = DesignRequest(T=_parse_T(args.T), U=args.U, Ts=args.Ts, vmax=args.vmax,
                            delay_samples=int(args.delay), variant=args.variant, anti_windup=args.anti_windup,
                            max_sensitivity=args.max_sensitivity, noise_gain_max=args.noise_gain,
                            coverage=args.coverage, family=args.family, force=args.force)
    design = synthesize(model, request)
    sha = file_sha256(args.model)
    path = write_controller_file(design, args.output, args.model, sha, overwrite=args.force)
    ev, cont = design.evaluation, design.continuous
    fam = design.family
    print(f"synthesize {args.model} (sha256 {sha[:12]}): variant {request.variant}, Ts {1e3 * request.Ts:g} ms, "
          f"delay {request.delay_samples}, U {request.U:g} 1/s, T {'auto' if isinstance(request.T, str) else 'manual'}")
    print(f"  family: {fam['size']} plants ({fam['members']['compact']} eq. 19, {fam['members']['rigid']} rigid-body) "
          f"on {fam['configuration_grid']['count']} configurations of the circle, +-{request.coverage:g} sigma; "
          f"{design.search['evaluations']} evaluations in {design.search['seconds']:.1f} s")
    print(f"  {'joint':8s} {'T [1/s]':>9s} {'Ms':>6s} {'margin':>7s} {'||Gn||2':>8s} {'peak V':>7s}  binding")
    for i, name in enumerate(design.joint_names):
        ng = "-" if ev.noise_gain is None else f"{ev.noise_gain[i]:.3f}"
        vp = "-" if ev.v_peak is None else f"{ev.v_peak[i]:.2f}"
        print(f"  {name:8s} {design.T[i]:9.3f} {ev.Ms[i]:6.3f} {1 / ev.Ms[i]:7.3f} {ng:>8s} {vp:>7s}  "
              f"{design.binding[i] or ''}")
    pb = design.search.get("pullback")
    if pb:
        print(f"  coupling: all joints pulled back together to b = {pb['b']:.3f} on {pb['path']} ({pb['reason']})")
    print(f"  discrete (the truth): {'stable' if ev.spectral_radius < 1 else 'UNSTABLE'}, spectral radius "
          f"{ev.spectral_radius:.4f}, sigma_max(S) {ev.Ms_mimo:.3f}, least damping ratio {ev.min_damping:.3f}")
    props = cont.props
    p1, p3 = props["prop1"], props["prop3"]
    text = [f"poles Re <= {cont.max_pole_real:.3g} rad/s ({'stable' if cont.stable else 'UNSTABLE'})",
            f"Prop. 1 {'holds' if p1.holds else 'fails'} (margin {np.min(p1.margin):.3g})"]
    if props["prop2"].holds is not None:
        text.append(f"Prop. 2 {'holds' if props['prop2'].holds else 'fails (sufficient only)'}")
        band = p3.band
        text.append("Prop. 3/4 (eq. 14) " + ("holds" if p3.holds else
                                             (f"holds on [{band[0]:.3g}, {band[1]:.3g}] rad/s only" if band
                                              else "fails")))
    text.append(f"Rosenbrock {'holds' if props['rosenbrock'].holds else 'fails'}")
    print("  continuous: " + ", ".join(text))
    verdict = design.certificate()["verdict"].upper()
    print(f"  certificate: {verdict}")
    for w in design.warnings:
        print(f"  WARNING: {w}", file=sys.stderr)
    print(f"wrote {path}")
    if args.plots:
        for p in write_plots(design, args.plots, overwrite=args.force):
            print(f"wrote {p}")
    if args.c_out:
        export_c(controller_document(design, args.model, sha), args.c_out, overwrite=args.force)
        print(f"wrote {args.c_out}/ (mfcs.c, mfcs.h, mfcs_config.[ch], mfcs_replay.c; "
              "gcc -std=c99 -O2 mfcs.c mfcs_config.c mfcs_replay.c -lm)")
    return 0 if design.accepted else 1
