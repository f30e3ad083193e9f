#!/usr/bin/env python3
"""Simulator speed: real-time factor and the cost of one forward-dynamics call.

Prints, for the paper's arm:
  * the real-time factor (simulated s per wall s) of 60 s at 1 kHz physics with the
    16 ms computer (the excitation tracker in the loop), noise on;
  * the time per ``aba`` call as the plant makes it, beside a bare Pinocchio ``aba`` loop
    (the floor: what the C++ costs through the Python binding with nothing around it);
  * the time per full physics step (RK4 + stick-slip bookkeeping).

Run: ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_simulator.py``
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from robot import load_robot  # noqa: E402
from sim.integrator import PlantState, step  # noqa: E402
from sim.plant import RigidBodyPlant  # noqa: E402
from sim.simulate import SimulateRequest, simulate  # noqa: E402


def per_call(fn, repeat: int) -> float:
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    arm = load_robot(Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf")
    plant = RigidBodyPlant(arm)
    q, dq, tau = arm.home.copy(), np.array([0.1, -0.2, 0.3]), np.array([0.1, 0.2, 0.05])
    model, data = arm.model, arm.data

    bare = per_call(lambda: pin.aba(model, data, q, dq, tau), 100_000)
    wrapped = per_call(lambda: plant.free_acceleration(q, dq, tau), 100_000)
    moving = PlantState(q.copy(), dq.copy(), np.zeros(3, bool))
    u = np.array([1.0, 1.0, 1.0])
    full_step = per_call(lambda: step(plant, moving, u, 1e-3), 20_000)

    t0 = time.perf_counter()
    log, res = simulate(SimulateRequest(duration=60.0, rate=62.5, physics_dt=1e-3, noise=True, seed=0))
    wall = time.perf_counter() - t0
    print("simulator benchmark (paper's arm)")
    print(f"  bare pin.aba loop                 : {bare * 1e6:8.2f} us/call  (floor)")
    print(f"  plant.free_acceleration (aba)     : {wrapped * 1e6:8.2f} us/call  ({wrapped / bare:.2f} x floor)")
    print(f"  one physics step (RK4, 4 aba)     : {full_step * 1e6:8.2f} us/step ({full_step / bare:.1f} x floor)")
    print(f"  60 s, 1 kHz physics, 16 ms control: {wall:8.2f} s wall, real-time factor {60.0 / wall:.1f}"
          f" ({log.n_samples} samples, diverged={res.diverged})")


if __name__ == "__main__":
    main()
