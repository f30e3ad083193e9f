#!/usr/bin/env python3
"""Tracking speed: one period of the paper's experiment (1964 samples of 16 ms, 31.4 s of arm time).

Prints, best of ``--repeat`` runs, the wall time of ``control.track.track`` (request -> run log and
summary, the robot loaded, the controller built, the loop run, the log assembled) for:
  * the paper's case (eq. 19 plant, eq. 23 with T = 3, noise-free) at the default 4 ms RK4 step,
    and at 1, 8 and 16 ms with the Ip each gives (the 4 ms default's accuracy against 1 ms);
  * the rigid arm (Pinocchio), noise on;
  * the parts: the controller alone (eq. 22 + eq. 23 on 1964 samples) and the plant integration;
  * with ``--noise-check``: the default step's accuracy with noise, where one Ip is a random
    number: the mean and spread of Ip over ``--seeds`` noise seeds at 1 ms and at 4 ms steps, on
    both plants, for the certified auto-T design (the high-gain case, where the stick-slip
    events the noise triggers are most frequent).

Run: ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_track.py``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from control.track import TrackRequest, build_controller, build_track_plant, track  # noqa: E402
from control.tracking import kinematics_from_robot  # noqa: E402
from robot.model import load_robot  # noqa: E402
from sim.integrator import PlantState, step  # noqa: E402


def best(fn, repeat: int) -> tuple[float, object]:
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--noise-check", action="store_true", help="also compare 1 and 4 ms steps over noise seeds")
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    track(TrackRequest())  # warm up imports and caches

    print("Tracking benchmark: one period of the circle (1964 samples at 16 ms = 31.4 s of arm time)")
    rows = []
    for dt in (4e-3, 1e-3, 8e-3, 16e-3):
        t, r = best(lambda dt=dt: track(TrackRequest(physics_dt=dt)), args.repeat if dt != 1e-3 else 2)
        rows.append((dt, t, r.Ip))
    ref = rows[1][2]
    for dt, t, ip in rows:
        tag = "  (default)" if dt == 4e-3 else ""
        print(f"  paper's case, eq. 19, T = 3, RK4 step {1e3 * dt:4.0f} ms : {t:6.3f} s   Ip {ip:.9g} m^2 "
              f"({(ip - ref) / ref:+.1e} vs 1 ms){tag}")
    t, r = best(lambda: track(TrackRequest(plant="urdf", noise=True)), args.repeat)
    print(f"  rigid arm (Pinocchio), T = 3, noise, 4 ms           : {t:6.3f} s   Ip {r.Ip:.4g} m^2")

    # the parts, on the default request
    robot = load_robot(TrackRequest().urdf)
    kin = kinematics_from_robot(robot)
    req = TrackRequest()
    setup = build_controller(req, robot, kin)
    q0 = kin.inverse(setup.task.reference(0.0)[0])
    qs = q0 + np.random.default_rng(0).normal(0, 1e-4, (1964, 3))

    def controller_only() -> None:
        c = setup.controller
        c.reset(q0)
        for k in range(1964):
            c.step(k, 0.016 * k, qs[k])

    t_ctrl, _ = best(controller_only, args.repeat)
    plant = build_track_plant(req, robot)

    u_run = track(req).loop.u          # the input the paper's case really applies, replayed open loop

    def plant_only() -> None:
        s = PlantState.at_rest(q0)
        for u in u_run[:-1]:
            for _ in range(4):
                s = step(plant, s, u, 4e-3)

    t_plant, _ = best(plant_only, args.repeat)
    print(f"  parts: controller (control.runtime eq. 22 + 23, 1964 steps) {t_ctrl:.3f} s; "
          f"plant (sim.integrator, 7852 RK4 steps, the run's input replayed) {t_plant:.3f} s")
    print(f"  budget: the paper's computer had 16 ms per sample; this runs {31.4 / rows[0][1]:.0f} x faster than "
          "real time at the default step")
    if args.noise_check:
        noise_check(args.seeds)


def noise_check(seeds: int) -> None:
    """Ip with noise over seeds, 1 ms against 4 ms physics steps (auto-T design on the paper's model)."""
    import tempfile

    from control.controller_file import write_controller_file
    from control.design import DesignRequest, synthesize
    from control.montecarlo import process_mapper
    from ident.model_file import paper_model_file

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "auto.json"
        write_controller_file(synthesize(paper_model_file(), DesignRequest()), path)
        print(f"  noise check: auto-T design, {seeds} noise seeds, mean +- standard error of the mean (m^2)")
        for plant in ("eq19", "urdf"):
            means = {}
            for dt in (1e-3, 4e-3):
                reqs = [TrackRequest(controller=str(path), plant=plant, noise=True, seed=s, physics_dt=dt)
                        for s in range(seeds)]
                ips = np.array([r.Ip for r in process_mapper(None, False)(track, reqs)])
                means[dt] = ips.mean()
                print(f"    {plant:4s} step {1e3 * dt:.0f} ms: Ip {ips.mean():.4g} +- {ips.std(ddof=1) / np.sqrt(seeds):.2g}"
                      f" (one run's spread {ips.std(ddof=1):.2g})")
            print(f"    {plant:4s} 4 ms / 1 ms - 1 = {means[4e-3] / means[1e-3] - 1:+.2%}")


if __name__ == "__main__":
    main()
