"""``simulate``: drive an arm along an exciting trajectory and return its joint log.

The library call behind ``python pipeline.py simulate``. The log holds what a real
recording would (measured angles, optionally velocities, the applied input), and its
metadata holds the truth (the plant's parameters) so identification can be scored.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from errors import ConfigError
from ident.log import JointLog
from robot.compact import paper_eq19
from robot.model import RobotModel, load_robot
from sim.excitation import (FourierTrajectory, TrajectoryLimits, TrajectoryTracker, fit_to_limits,
                            random_fourier_trajectory)
from sim.loop import PAPER_POTENTIOMETER, LoopConfig, LoopResult, Potentiometer, run_loop
from sim.plant import CompactPlant, Plant, RigidBodyPlant

#: rad/s rms on the logged velocities with ``noise`` (a tachometer-grade signal).
VELOCITY_NOISE_STD = 0.01
DEFAULT_URDF = Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf"


@dataclass(frozen=True)
class SimulateRequest:
    """What to simulate (the flags of ``pipeline.py simulate``).

    Attributes:
        urdf: URDF path or ``example:NAME``.
        plant: ``"urdf"`` (rigid body, eq. 15) or ``"eq19"`` (the paper's compact model).
        duration: s.
        rate: Hz, the sample (and control) rate; ``Ts = 1 / rate``.
        noise: potentiometer quantisation and noise on the angles (and noise on velocities).
        velocity: write the ``dq`` columns (true velocities, noisy with ``noise``).
        seed: seeds the trajectory and the noise.
        trajectory: a Fourier trajectory file to play instead of a random one.
        payload: kg at the tool frame; inertia_scale: factor on every link's inertials.
        gravity_compensation: fraction of ``g`` cancelled per eq. 16.
        delay: one-sample computation delay.
        static_ratio: breakaway over sliding friction.
        physics_dt: s, the largest integration step.
        viscous, coulomb: (n,) the plant's viscous (N m s/rad, or per input unit's torque)
            and sliding Coulomb friction (N m) instead of the URDF's ``<dynamics>`` values
            (e.g. to give a third-party arm whose URDF has none, like the UR5 of
            example-robot-data, a friction to identify); ``--plant urdf`` only.
    """

    urdf: str = str(DEFAULT_URDF)
    plant: str = "urdf"
    duration: float = 30.0
    rate: float = 1000.0
    noise: bool = False
    velocity: bool = True
    seed: int = 0
    trajectory: str | None = None
    payload: float = 0.0
    inertia_scale: float = 1.0
    gravity_compensation: float | None = None
    delay: bool = False
    static_ratio: float = 1.0
    physics_dt: float = 1e-3
    harmonics: int = 5
    period: float = 10.0
    viscous: tuple[float, ...] | None = None
    coulomb: tuple[float, ...] | None = None


def build_plant(robot: RobotModel, kind: str, payload: float = 0.0, inertia_scale: float = 1.0,
                static_ratio: float = 1.0) -> Plant:
    """The plant of kind ``"urdf"`` or ``"eq19"`` for ``robot``, with the requested changes."""
    if kind == "urdf":
        truth = robot.with_inertia_scale(inertia_scale).with_payload(payload)
        return RigidBodyPlant(truth, static_ratio)
    if kind == "eq19":
        if robot.n != 3:
            raise ConfigError(f"the eq. 19 plant is the paper's 3-joint arm; {robot.name} has {robot.n} joints")
        if payload or inertia_scale != 1.0:
            raise ConfigError("payload and inertia scaling apply to --plant urdf only")
        return CompactPlant(paper_eq19(robot.joint_names), robot.actuators.input_limit
                            if robot.actuators.input_kind == "voltage" else None, static_ratio)
    raise ConfigError(f"unknown plant {kind!r}; choose 'urdf' or 'eq19'")


def _with_friction(robot: RobotModel, request: SimulateRequest) -> RobotModel:
    """``robot`` with the request's viscous and Coulomb friction, if it gives any."""
    if request.viscous is None and request.coulomb is None:
        return robot
    if request.plant != "urdf":
        raise ConfigError("viscous and coulomb friction overrides apply to --plant urdf only")
    values = {}
    for name in ("viscous", "coulomb"):
        given = getattr(request, name)
        if given is None:
            values[name] = getattr(robot.actuators, name).copy()
            continue
        arr = np.asarray(given, float)
        if arr.shape != (robot.n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ConfigError(f"{name} friction {list(given)}: give {robot.n} finite values >= 0, one per joint "
                              f"of {robot.name}")
        values[name] = arr
    return robot.with_actuators(replace(robot.actuators, **values))


def _file_sha256(path: Path | None) -> str | None:
    if path is None or not Path(path).is_file():
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def simulate(request: SimulateRequest, progress: bool = False) -> tuple[JointLog, LoopResult]:
    """Run the request; returns the log (as a file would hold it) and the full loop result."""
    if request.rate <= 0 or not 1.0 <= request.rate <= 10000.0:
        raise ConfigError(f"--rate {request.rate:g} Hz: choose between 1 and 10000 Hz (the paper's arm: 62.5)")
    if request.duration <= 0:
        raise ConfigError(f"--duration {request.duration} s must be > 0")
    robot = _with_friction(load_robot(request.urdf), request)
    plant = build_plant(robot, request.plant, request.payload, request.inertia_scale, request.static_ratio)
    Ts = 1.0 / request.rate
    alpha = request.gravity_compensation
    if alpha is None:
        alpha = 1.0 if request.plant == "urdf" else 0.0  # eq. 19 already is the counterbalanced arm
    config = LoopConfig(sample_period=Ts, physics_dt=min(request.physics_dt, Ts),
                        delay_samples=int(request.delay), gravity_compensation=alpha,
                        sensor=PAPER_POTENTIOMETER if request.noise else Potentiometer())
    if request.trajectory:
        traj = FourierTrajectory.load(request.trajectory)
        if traj.n != robot.n:
            raise ConfigError(f"{request.trajectory}: the trajectory has {traj.n} joints, {robot.name} has {robot.n}")
    else:
        raw = random_fourier_trajectory(robot.home, request.harmonics, request.period, request.seed)
        margin = np.minimum(0.02, 0.1 * (robot.upper_limits - robot.lower_limits))  # kept from the limits
        limits = TrajectoryLimits(robot.lower_limits + margin, robot.upper_limits - margin,
                                  robot.velocity_limits, plant.input_limit)
        traj = fit_to_limits(raw, plant, limits, min(request.duration, 2 * request.period), margin=0.8)
    controller = TrajectoryTracker(plant, traj, Ts)
    rng = np.random.default_rng(request.seed + 1)
    result = run_loop(plant, controller, traj.q0, request.duration, config, rng, progress=progress)

    dq = None
    if request.velocity:
        dq = result.dq.copy()
        if request.noise:
            dq += rng.normal(0.0, VELOCITY_NOISE_STD, dq.shape)
    q_ref, _, _ = traj.sample(result.t)
    extra = {f"q_ref{i + 1}": q_ref[:, i] for i in range(robot.n)}
    metadata: dict[str, Any] = {
        "source": "simulator",
        "input_hold": "zoh",
        "sample_period": Ts,
        "joint_names": list(robot.joint_names),
        "units": {f"q_ref{i + 1}": "rad" for i in range(robot.n)},
        "truth": plant.describe(),
        "loop": config.to_dict(),
        "trajectory": traj.to_dict(),
        "request": {k: v for k, v in request.__dict__.items()},
        "urdf_sha256": _file_sha256(robot.urdf_path),
        "diverged": result.diverged,
        "saturated_fraction": float(result.saturated.any(axis=1).mean()),
    }
    log = JointLog(t=result.t.copy(), q=result.q_meas.copy(), joint_names=robot.joint_names,
                   input=result.u.copy(), input_kind=plant.input_kind, dq=dq, extra=extra, metadata=metadata)
    return log, result
