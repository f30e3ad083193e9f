"""The sampled loop: a computer that reads potentiometers every ``Ts`` and holds its output.

At sample ``k`` (time ``t_k = k Ts``) the computer reads the angles (quantised, noisy),
its controller computes ``u_k``, eq. 16 adds the gravity cancellation
``D^-1 alpha g(q_meas)``, the amplifier saturates, and the result is held over
``[t_k, t_{k+1})`` (zero-order hold) -- or over ``[t_{k+1}, t_{k+2})`` with a one-sample
computation delay. Between samples the plant is integrated with physics steps of at
most ``physics_dt``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from errors import ConfigError
from sim.integrator import PlantState, step
from sim.plant import Plant

#: A velocity beyond this (rad/s) means the loop has diverged.
DIVERGED_VELOCITY = 1e3


@dataclass(frozen=True)
class Potentiometer:
    """An angle sensor: ``round((q + noise) / resolution) * resolution``.

    Attributes:
        resolution: rad per count (0: ideal, no quantisation). A 12-bit converter over
            340 degrees of travel gives about 1.45e-3 rad.
        noise_std: rad, white Gaussian noise before quantisation.
    """

    resolution: float = 0.0
    noise_std: float = 0.0

    def measure(self, q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        y = q + (rng.normal(0.0, self.noise_std, q.shape) if self.noise_std > 0 else 0.0)
        if self.resolution > 0:
            y = np.round(y / self.resolution) * self.resolution
        return y

    def to_dict(self) -> dict[str, float]:
        return {"resolution": self.resolution, "noise_std": self.noise_std}


#: The potentiometers of the paper's arm with ``--noise``: 12 bits over 340 degrees, 0.5 mrad rms.
PAPER_POTENTIOMETER = Potentiometer(resolution=np.deg2rad(340.0) / 4096, noise_std=5e-4)


@dataclass(frozen=True)
class LoopConfig:
    """How the computer samples and drives the plant.

    Attributes:
        sample_period: s, ``Ts`` (1e-3 to 16e-3 in the paper's setting).
        physics_dt: s, the largest integration step; the step used divides ``Ts``.
        delay_samples: 0 or 1, computation delay.
        gravity_compensation: fraction of the plant's ``g(q)`` cancelled per eq. 16
            (1: exact; 0.9: a 10 % residual; 0: none).
        saturate: clip the input to the plant's ``input_limit``.
        sensor: the angle sensor.
    """

    sample_period: float = 0.016
    physics_dt: float = 1e-3
    delay_samples: int = 0
    gravity_compensation: float = 1.0
    saturate: bool = True
    sensor: Potentiometer = field(default_factory=Potentiometer)

    def __post_init__(self) -> None:
        if not 1e-4 <= self.sample_period <= 1.0:
            raise ConfigError(f"sample period {self.sample_period} s is outside 1e-4 .. 1 s")
        if self.delay_samples not in (0, 1):
            raise ConfigError(f"delay_samples must be 0 or 1, got {self.delay_samples}")
        if self.physics_dt <= 0:
            raise ConfigError(f"physics_dt must be > 0, got {self.physics_dt}")

    @property
    def substeps(self) -> int:
        """Physics steps per sample period."""
        return max(1, int(np.ceil(self.sample_period / self.physics_dt - 1e-9)))

    def to_dict(self) -> dict[str, Any]:
        return {"sample_period": self.sample_period, "physics_dt": self.sample_period / self.substeps,
                "delay_samples": self.delay_samples, "gravity_compensation": self.gravity_compensation,
                "saturate": self.saturate, "sensor": self.sensor.to_dict()}


class Controller(Protocol):
    """A sampled controller: called once per sample with the measured angles."""

    def reset(self, q0: np.ndarray) -> None: ...

    def step(self, k: int, t: float, q_meas: np.ndarray) -> np.ndarray:
        """Input ``u_k`` (input units, before eq. 16 and saturation), shape (n,)."""
        ...


@dataclass(frozen=True)
class LoopResult:
    """Samples of a closed-loop run; row ``k`` is time ``t_k``.

    Attributes:
        t: (N,) s.
        q_meas: (N, n) rad, what the computer read.
        q, dq: (N, n) true angles and velocities at ``t_k``.
        u_cmd: (N, n) controller output.
        u: (N, n) input applied over ``[t_k, t_{k+1})`` (after eq. 16, saturation, delay).
        saturated: (N, n) the amplifier clipped.
        diverged: the run stopped early because the state blew up.
    """

    t: np.ndarray
    q_meas: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    u_cmd: np.ndarray
    u: np.ndarray
    saturated: np.ndarray
    diverged: bool


def run_loop(plant: Plant, controller: Controller, q0: np.ndarray, duration: float,
             config: LoopConfig, rng: np.random.Generator | None = None,
             progress: bool = False) -> LoopResult:
    """Run ``controller`` on ``plant`` from rest at ``q0`` for ``duration`` s.

    Args:
        plant: the plant (``sim.plant``).
        controller: the sampled controller.
        q0: (n,) rad, initial angles (the plant starts at rest).
        duration: s; samples ``t_k = k Ts`` for ``k = 0 .. floor(duration / Ts)``.
        config: sampling, delay, gravity cancellation, saturation, sensor.
        rng: noise source (a fixed seed gives the same run).
        progress: show a progress bar on stderr.
    """
    rng = rng or np.random.default_rng(0)
    n = plant.n
    Ts = config.sample_period
    n_sub = config.substeps
    dt = Ts / n_sub
    N = int(np.floor(duration / Ts + 1e-9)) + 1
    t = np.arange(N) * Ts
    out = {name: np.full((N, n), np.nan) for name in ("q_meas", "q", "dq", "u_cmd", "u")}
    saturated = np.zeros((N, n), dtype=bool)
    state = PlantState.at_rest(np.asarray(q0, float))
    controller.reset(state.q.copy())
    limit = plant.input_limit if config.saturate else np.full(n, np.inf)
    pending = None  # the input computed at the previous sample (one-sample delay)
    diverged = False
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=N, desc="simulate", unit="sample", leave=False)
    last = N
    for k in range(N):
        q_meas = config.sensor.measure(state.q, rng)
        u_cmd = np.asarray(controller.step(k, float(t[k]), q_meas), float)
        u_total = u_cmd + config.gravity_compensation * plant.gravity(q_meas) / plant.input_gain
        u_sat = np.clip(u_total, -limit, limit)
        saturated[k] = u_sat != u_total
        if config.delay_samples:
            applied, pending = (np.zeros(n) if pending is None else pending), u_sat
        else:
            applied = u_sat
        out["q_meas"][k], out["q"][k], out["dq"][k] = q_meas, state.q, state.dq
        out["u_cmd"][k], out["u"][k] = u_cmd, applied
        if k < N - 1:
            for _ in range(n_sub):
                state = step(plant, state, applied, dt)
            if not (np.all(np.isfinite(state.q)) and np.all(np.abs(state.dq) < DIVERGED_VELOCITY)):
                diverged, last = True, k + 1
                break
        if bar is not None and k % 256 == 0:
            bar.update(min(256, N - bar.n))
    if bar is not None:
        bar.close()
    return LoopResult(t[:last], *(out[name][:last] for name in ("q_meas", "q", "dq", "u_cmd", "u")),
                      saturated[:last], diverged)
