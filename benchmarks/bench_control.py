#!/usr/bin/env python3
"""MFCS runtime and synthesis speed.

Prints, for the paper's arm (model.json of eq. 19/20 with the bundled URDF's rigid body):
  * the time per runtime step in Python: eq. 23 alone (``mfcs_step``), and eq. 22 + eq. 23;
  * the same in the generated C (gcc -O2), timed inside the C program (no call overhead);
  * the time for ``synthesize --T auto`` (library call, the default request), with the
    number of candidate evaluations and the T it chose, and the whole command
    (``cli.synthesize`` in a fresh interpreter: imports, model.json in, controller.json out).
The 16 ms sample period is the budget each step is measured against.

Run: ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_control.py``
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from control.controller_file import ControllerFile, controller_document  # noqa: E402
from control.design import DesignRequest, synthesize  # noqa: E402
from control.export_c import compile_replay, export_c  # noqa: E402
from control.runtime import mfcs_reset, mfcs_step, task_reset, task_step  # noqa: E402
from ident.model_file import paper_model_file  # noqa: E402


def per_step(fn, repeat: int) -> float:
    t0 = time.perf_counter()
    for k in range(repeat):
        fn(k)
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    model = paper_model_file()
    t0 = time.perf_counter()
    design = synthesize(model, DesignRequest())
    t_synth = time.perf_counter() - t0

    doc = controller_document(design, None, None)
    cf = ControllerFile(doc)
    mp, tp = cf.mfcs_params(), cf.task_params()
    q0 = tp.kin.inverse(np.asarray(tp.task.centre))
    rng = np.random.default_rng(0)
    qs = q0 + rng.normal(0, 1e-3, (4096, 3))
    us = rng.normal(0, 0.5, (4096, 3))
    ms = mfcs_reset(mp, q0)
    inner = per_step(lambda k: mfcs_step(mp, ms, us[k & 4095], qs[k & 4095]), 50_000)
    ms, ts = mfcs_reset(mp, q0), task_reset(tp)
    both = per_step(lambda k: mfcs_step(mp, ms, task_step(tp, ts, 0.016 * k, qs[k & 4095]), qs[k & 4095]), 20_000)

    with tempfile.TemporaryDirectory() as tmp:
        exe = compile_replay(export_c(doc, Path(tmp) / "c"))
        out = subprocess.run([str(exe), "bench", "5000000"], capture_output=True, text=True, check=True)
        c_inner, c_both = (float(x) for x in out.stdout.split()[:2])

    with tempfile.TemporaryDirectory() as tmp:
        from ident.model_file import write_model_file

        write_model_file(model, Path(tmp) / "model.json")
        root = Path(__file__).resolve().parent.parent
        code = ("import argparse, sys, cli.synthesize as s; p = argparse.ArgumentParser(); "
                "s.register(p.add_subparsers()); a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code, "synthesize", str(Path(tmp) / "model.json"), "-o",
                        str(Path(tmp) / "controller.json")], cwd=root, check=True, capture_output=True)
        t_cli = time.perf_counter() - t0

    budget = 16e-3
    print("MFCS control benchmark (paper's arm, variant paper, 3 joints)")
    print(f"  Python eq. 23 step (mfcs_step)          : {inner * 1e6:8.2f} us  ({100 * inner / budget:.3f} % of 16 ms)")
    print(f"  Python eq. 22 + eq. 23 step             : {both * 1e6:8.2f} us  ({100 * both / budget:.3f} % of 16 ms)")
    print(f"  C (gcc -O2) eq. 23 step                 : {c_inner:8.1f} ns  ({inner * 1e9 / c_inner:.0f} x faster)")
    print(f"  C (gcc -O2) eq. 22 + eq. 23 step        : {c_both:8.1f} ns  ({both * 1e9 / c_both:.0f} x faster)")
    print(f"  synthesize --T auto (library call)      : {t_synth:8.2f} s   ({design.search['evaluations']} "
          f"evaluations of a {design.family['size']}-plant family)")
    print(f"    -> T = {np.round(design.T, 2).tolist()} 1/s, Ms = {np.round(design.evaluation.Ms, 3).tolist()}, "
          f"verdict {design.certificate()['verdict']}")
    print(f"  synthesize --T auto (whole command)     : {t_cli:8.2f} s   (fresh interpreter, model.json -> "
          "controller.json)")


if __name__ == "__main__":
    main()
