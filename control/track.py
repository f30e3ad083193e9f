"""``track``: the paper's experiment -- a controller drives the arm round the circle, scored by ``Ip``.

One verb, :func:`track` (a :class:`TrackRequest` -> a :class:`TrackResult`: the run log, its
summary and the loop's samples). The defaults are the paper's case as PAPER_NOTES section 5
fixes it: the eq. 19 plant, the circle ``X = a + r sin(w t)``, ``Y = b``, ``Z = c + r cos(w t)``
with ``(a, b, c) = (0.30, 0.10, 0.00) m`` in the shoulder frame, ``r = 0.05 m``,
``w = 0.2 rad/s``, eq. 22 with ``U = -0.8 1/s``, eq. 23 as printed with ``T = 3`` (Fig. 5 (c)),
``Ts = 16 ms``, the arm at rest at the top of the circle (elbow ``th3 > 0``), the amplifier's
+-10 V limit on, ideal potentiometers (``noise=True``: 12 bits over 340 degrees, 0.5 mrad).

**The score, exactly the paper's** (section 4)::

    Ip = sum_{k=0..N} [(x(k Ts) - a - r sin(w k Ts))^2 + (z(k Ts) - c - r cos(w k Ts))^2],
    N = floor(2 pi / (w Ts))   (1963 for the paper's case: 1964 samples, one turn)

in m^2, ``x, z`` the *true* tool position (what the pen draws), shoulder frame. ``Ip`` ignores
``Y``; the summary adds the 3-D task error. ``sqrt(Ip / (N + 1))`` is the RMS X-Z error.

**Divergence is a verdict, not a number.** A run is ``diverged`` (and ``Ip`` is None) when the
state blew up (``sim.loop``: a velocity beyond 1e3 rad/s), the tool got farther than
``diverge_error`` (0.05 m, the radius) from its reference, a controller latched a fault
(singular Jacobian, non-finite value), or an input rang rail to rail (at both limits on at
least 5 % of the last quarter's samples each: an instability the saturation bounds).

**Plants.** ``eq19`` is the paper's eq. 19 (``sim.plant.CompactPlant``; its configuration
terms are what the counterbalance leaves, so ``gravity_compensation`` defaults to 0), ``urdf``
Pinocchio's rigid arm (eq. 15, ``gravity_compensation`` 1). Parameter changes
(:class:`PlantChange`, ``payload``, ``inertia_scale``) change the *true* plant only: eq. 16's
cancellation, like every controller, keeps the nominal model's gravity, so a payload's weight
is not cancelled. ``gravity_residual`` (eq. 19 only) adds that fraction of the bundled rigid
arm's gravity ``g(q)/D`` to eq. 19, uncancelled: an imperfect counterbalance.

**Physics step.** 4 ms RK4 steps (four per 16 ms sample) by default; docs/tracking.md shows
``Ip`` unchanged from 1 ms steps (noise-free: 1e-7 relative; with noise: within the scatter
between seeds).
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np

from control.runtime import MFCSController, MFCSParams, TaskParams
from control.tracking import ArmKinematics, CircleTask, kinematics_from_robot
from errors import ConfigError
from ident.log import JointLog
from robot.compact import PAPER_EQ20_K, CompactModel, compile_config_torque, paper_eq19
from robot.model import RobotModel, load_robot
from sim.loop import PAPER_POTENTIOMETER, LoopConfig, LoopResult, Potentiometer, run_loop
from sim.plant import CompactPlant, Plant, RigidBodyPlant

DEFAULT_URDF = Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf"
#: The paper's printed ``Ip`` (m^2) by ``T`` (None: without MFCS), section 4.
PAPER_IP: dict[float | None, float] = {None: 0.1456296, 2.0: 0.004825857, 3.0: 0.00285276}
PAPER_TS, PAPER_U, PAPER_T = 0.016, -0.8, 3.0
PHYSICS_DT = 4e-3
BASELINES = ("pid", "ct", "ct-rigid", "ct-compact")
VARIANTS = ("paper", "exact", "dob")


@dataclass(frozen=True)
class PlantChange:
    """Multiplicative changes of the true plant, per joint (the Monte Carlo's perturbations).

    Attributes:
        inertia: eq. 19: ``A_i``; urdf: body ``i``'s inertial parameters (mass, first and
            second moments together).
        armature: urdf only, the rotor inertia ``Jo``.
        viscous, coulomb: ``K``/``B`` and ``F``/``C``.
        input_gain: ``D`` (eq. 19: a gain on the voltage).
        config: eq. 19 only, one factor on every configuration-term weight.
    """

    inertia: tuple[float, float, float] = (1.0, 1.0, 1.0)
    armature: tuple[float, float, float] = (1.0, 1.0, 1.0)
    viscous: tuple[float, float, float] = (1.0, 1.0, 1.0)
    coulomb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    input_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    config: float = 1.0

    def is_identity(self) -> bool:
        return all(np.all(np.asarray(getattr(self, f)) == 1.0) for f in self.__dataclass_fields__)

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class TrackRequest:
    """One run of the tracking experiment (the flags of ``pipeline.py track``).

    The controller is one of: ``controller`` (a controller.json; ``controller_json``: its text,
    for a backend without a shared file system), ``no_mfcs`` (``v = u``),
    ``T`` (eq. 23 or a variant with this ``T``; ``"auto"`` synthesizes it on ``model``),
    ``baseline`` (``pid``, ``ct``; ``ct`` uses model.json's rigid body on the urdf plant and its
    eq. 19 part on the eq19 plant, ``ct-rigid``/``ct-compact`` choose). None of them: ``T = 3``.
    Fields left None take the controller file's value, else the paper's.

    Attributes:
        plant: ``"eq19"`` or ``"urdf"``; urdf: the arm (its kinematics serve both plants).
        model: model.json for ``K`` (eq. 20), the baselines and ``T = "auto"``; None: the
            paper's (eq. 19/20 with the URDF's rigid body, ``ident.model_file.paper_model_file``).
        variant: ``paper`` (eq. 23), ``exact``, ``dob``.
        U: 1/s; omega: rad/s; radius: m; centre: (3,) m, shoulder frame; Ts: s.
        periods: turns of the circle simulated (``Ip`` is the first turn's, as the paper's).
        noise: the paper's potentiometers (quantisation and noise) instead of ideal angles.
        delay: one-sample computation delay (0 or 1).
        seed: the noise.
        gravity_compensation: fraction of the nominal gravity eq. 16 cancels (None: 0 on eq19,
            1 on urdf).
        gravity_residual: eq19 only, fraction of the rigid arm's ``g(q)/D`` added, uncancelled.
        payload: kg at the tool (urdf); inertia_scale: factor on the links' inertials (urdf) or
            eq. 19's inertia.
        static_ratio: breakaway over sliding Coulomb friction.
        change: per-joint parameter changes of the true plant.
        vmax: V, the controller's output limit (None: the controller file's, else the
            amplifier's 10 V); the amplifier's own limit always applies.
        physics_dt: s, the largest RK4 step.
        diverge_error: m, the task error that counts as divergence.
    """

    plant: str = "eq19"
    urdf: str = str(DEFAULT_URDF)
    controller: str | None = None
    controller_json: str | None = None
    no_mfcs: bool = False
    T: float | tuple[float, ...] | str | None = None
    baseline: str | None = None
    model: str | None = None
    variant: str | None = None
    U: float | None = None
    omega: float | None = None
    radius: float | None = None
    centre: tuple[float, float, float] | None = None
    Ts: float | None = None
    periods: float = 1.0
    noise: bool = False
    delay: int | None = None
    seed: int = 0
    gravity_compensation: float | None = None
    gravity_residual: float = 0.0
    payload: float = 0.0
    inertia_scale: float = 1.0
    static_ratio: float = 1.0
    change: PlantChange = field(default_factory=PlantChange)
    vmax: float | None = None
    physics_dt: float = PHYSICS_DT
    diverge_error: float = 0.05

    def validate(self) -> None:
        """Raise ``ConfigError`` naming the bad field and what to use instead."""
        chosen = [name for name, on in (("--controller", self.controller is not None),
                                        ("controller_json", self.controller_json is not None), ("--no-mfcs", self.no_mfcs),
                                        ("--T", self.T is not None), ("--baseline", self.baseline is not None)) if on]
        if len(chosen) > 1:
            raise ConfigError(f"choose one controller: {' and '.join(chosen)} were both given")
        if self.plant not in ("eq19", "urdf"):
            raise ConfigError(f"--plant {self.plant!r}: choose 'eq19' (the paper's eq. 19) or 'urdf' (the rigid arm)")
        if self.variant is not None and self.variant not in VARIANTS:
            raise ConfigError(f"--variant {self.variant!r}: choose one of {list(VARIANTS)} (--no-mfcs for v = u)")
        if self.variant is not None and (self.controller or self.controller_json or self.no_mfcs or self.baseline):
            raise ConfigError("--variant applies to --T (the controller file fixes its own variant; --no-mfcs and "
                              "the baselines have none)")
        if self.baseline is not None and self.baseline not in BASELINES:
            raise ConfigError(f"--baseline {self.baseline!r}: choose one of {list(BASELINES)}")
        if isinstance(self.T, str) and self.T != "auto":
            raise ConfigError(f"--T {self.T!r}: give 'auto', a number or one number per joint (1/s)")
        if self.T is not None and not isinstance(self.T, str):
            T = np.atleast_1d(np.asarray(self.T, float))
            if T.size not in (1, 3) or not np.all(np.isfinite(T)) or np.any(T <= 0):
                raise ConfigError(f"--T {self.T}: one value or three, each > 0 (1/s); --no-mfcs runs without MFCS")
        for name, value in (("--omega", self.omega), ("--radius", self.radius), ("--Ts", self.Ts)):
            if value is not None and not value > 0:
                raise ConfigError(f"{name} {value} must be > 0")
        if self.U is not None and not np.isfinite(self.U):
            raise ConfigError(f"--U {self.U} must be a finite number (1/s; < 0 for a stable outer loop)")
        if not self.periods > 0:
            raise ConfigError(f"--periods {self.periods} must be > 0 (turns of the circle)")
        if self.delay not in (None, 0, 1):
            raise ConfigError(f"--delay {self.delay}: 0 or 1 sample")
        if self.gravity_residual and self.plant != "eq19":
            raise ConfigError("--gravity-residual adds uncancelled gravity to the eq. 19 plant; on --plant urdf "
                              "use --gravity-compensation < 1")
        if self.payload < 0 or (self.payload and self.plant != "urdf"):
            raise ConfigError(f"--payload {self.payload} kg: >= 0, and on --plant urdf only")
        if not self.inertia_scale > 0:
            raise ConfigError(f"--inertia-scale {self.inertia_scale} must be > 0")
        if self.vmax is not None and not self.vmax > 0:
            raise ConfigError(f"--vmax {self.vmax} V must be > 0")
        if not 0 < self.physics_dt <= 0.016 or not self.diverge_error > 0:
            raise ConfigError("physics_dt must be in (0, 16 ms] and diverge_error > 0")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["change"] = self.change.to_dict()
        if self.controller_json is not None:   # the text is in the controller description; keep its hash
            out["controller_json"] = "sha256:" + hashlib.sha256(self.controller_json.encode()).hexdigest()
        out["centre"] = None if self.centre is None else list(self.centre)
        if isinstance(self.T, tuple):
            out["T"] = list(self.T)
        return out


@dataclass(frozen=True)
class ControllerSetup:
    """The controller of a run and what it is.

    Attributes:
        controller: a ``sim.loop`` Controller (``reset``, ``step``, ``fault``).
        label: short text (``MFCS paper T=3``).
        task: the circle the controller tracks; Ts: s; delay: samples.
        v_limit: (3,) V, the controller's output limit.
        description: JSON-ready facts (kind, variant, T, K, U, gains, certificate verdict...).
        warnings: what the user should know (certificate covering another setting...).
    """

    controller: Any
    label: str
    task: CircleTask
    Ts: float
    delay: int
    v_limit: np.ndarray
    description: dict[str, Any]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class TrackResult:
    """A run: the run log (what ``review`` reads), the summary (also in the log's metadata),
    the loop's samples and the request."""

    log: JointLog
    summary: dict[str, Any]
    loop: LoopResult
    request: TrackRequest

    @property
    def Ip(self) -> float | None:
        """m^2, the paper's index, None when the run diverged."""
        return self.summary["Ip"]

    @property
    def diverged(self) -> bool:
        return bool(self.summary["diverged"])


# --------------------------------------------------------------------------- the score
def performance_index(x: np.ndarray, task: CircleTask, Ts: float, start: int = 0) -> float:
    """The paper's ``Ip`` (module docstring), m^2.

    Args:
        x: (M, 3) m, tool positions in the shoulder (task) frame at ``t_k = k Ts``, k = 0..M-1.
        task: the circle (``a, c, r, w``).
        Ts: s, the sample period.
        start: first sample of the turn scored (``j N`` for turn ``j``); the reference phase
            runs on (``w k Ts`` with the absolute ``k``).

    Raises:
        ConfigError: fewer than ``start + N + 1`` samples.
    """
    N = task.samples(Ts)
    x = np.asarray(x, float)
    if x.ndim != 2 or x.shape[0] < start + N + 1:
        raise ConfigError(f"Ip needs samples k = {start}..{start + N} (N = floor(2 pi/(w Ts)) = {N}); "
                          f"got {x.shape[0]}")
    k = np.arange(start, start + N + 1)
    phase = task.omega * k * Ts
    a, _, c = task.centre
    ex = x[k, 0] - a - task.radius * np.sin(phase)
    ez = x[k, 2] - c - task.radius * np.cos(phase)
    return float(np.sum(ex**2 + ez**2))


def chattering(v: np.ndarray) -> np.ndarray:
    """(n,) V: RMS of the second difference of the input, ``v_k+1 - 2 v_k + v_k-1``.

    Blind to the slow task input (the circle's input changes by ~1e-5 V per sample squared);
    white input noise of RMS ``s`` gives ``sqrt(6) s``; a rail-to-rail alternation at +-10 V gives 40.
    """
    v = np.asarray(v, float)
    if v.shape[0] < 3:
        return np.zeros(v.shape[1])
    return np.sqrt(np.mean(np.diff(v, 2, axis=0) ** 2, axis=0))


# --------------------------------------------------------------------------- plants


class Eq19Plant(CompactPlant):
    """Eq. 19 as a plant (``sim.plant.CompactPlant``), fast, with a changed truth and a residual.

    Args:
        model: the *true* eq. 19 model (changed by :class:`PlantChange`).
        nominal: the eq. 19 model eq. 16 believes in (``gravity``, what ``sim.loop`` cancels).
        input_limit: (n,) V; static_ratio: breakaway / sliding friction.
        input_gain: (n,) the voltage gain ``D`` of the true plant (1 nominally).
        residual: q (n,) -> (n,) V, extra configuration torque no one cancels, or None.
    """

    def __init__(self, model: CompactModel, nominal: CompactModel, input_limit: np.ndarray | None,
                 static_ratio: float = 1.0, input_gain: np.ndarray | None = None,
                 residual: Callable[[np.ndarray], np.ndarray] | None = None):
        super().__init__(model, input_limit, static_ratio)
        if input_gain is not None:
            self.input_gain = np.asarray(input_gain, float).copy()
        self._c = compile_config_torque(model)
        self._c_nominal = compile_config_torque(nominal)
        self._residual = residual
        self._M = np.diag(model.inertia)
        self._inertia = model.inertia.copy()
        self.nominal = nominal

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return self._M

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        c = self._c(q)
        return c if self._residual is None else c + self._residual(q)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        # eq. 16 cancels what the nominal model says, in the true plant's torque units
        return self._c_nominal(q) * self.input_gain

    def free_acceleration(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return (tau - self.bias(q, dq)) / self._inertia

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        return self._inertia * ddq + self.bias(q, dq)

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out.update(input_gain=self.input_gain.tolist(), nominal=self.nominal.to_dict(),
                   residual=self._residual is not None)
        return out


class NominalCancellation:
    """A rigid-body plant whose eq. 16 cancellation uses the nominal model's gravity.

    ``sim.loop`` adds ``alpha * plant.gravity(q) / plant.input_gain``; the real computer
    computes eq. 16 from its model, so ``gravity`` here is ``g_nominal(q) D_true / D_nominal``
    and the loop adds ``alpha g_nominal / D_nominal``. Everything else is the true plant's.
    """

    def __init__(self, truth: RigidBodyPlant, nominal: RigidBodyPlant):
        self.truth = truth
        for name in ("joint_names", "input_kind", "input_gain", "viscous", "coulomb", "static_coulomb",
                     "input_limit"):
            setattr(self, name, getattr(truth, name))
        # bound methods straight through: the integrator calls them thousands of times a second
        self.mass_matrix = truth.mass_matrix
        self.bias = truth.bias
        self.free_acceleration = truth.free_acceleration
        self.inverse_dynamics = truth.inverse_dynamics
        self._g = nominal.gravity
        self._scale = truth.input_gain / nominal.input_gain

    @property
    def n(self) -> int:
        return self.truth.n

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return self._g(q) * self._scale

    def describe(self) -> dict[str, Any]:
        out = self.truth.describe()
        out["eq16"] = "cancels alpha x the nominal (unchanged) arm's gravity"
        return out


def build_track_plant(request: TrackRequest, robot: RobotModel) -> Plant:
    """The true plant of ``request`` (module docstring), for ``sim.loop``."""
    ch = request.change
    if request.plant == "urdf":
        scale = np.asarray(ch.inertia, float) * request.inertia_scale
        truth = robot.with_inertia_scale(scale).with_payload(request.payload)
        act = robot.actuators
        truth = truth.with_actuators(replace(act, armature=act.armature * np.asarray(ch.armature),
                                             viscous=act.viscous * np.asarray(ch.viscous),
                                             coulomb=act.coulomb * np.asarray(ch.coulomb),
                                             input_gain=act.input_gain * np.asarray(ch.input_gain)))
        return NominalCancellation(RigidBodyPlant(truth, request.static_ratio), RigidBodyPlant(robot))
    if robot.n != 3:
        raise ConfigError(f"the eq. 19 plant is the paper's 3-joint arm; {robot.name} has {robot.n} joints")
    nominal = paper_eq19(robot.joint_names)
    true = replace(nominal, inertia=nominal.inertia * np.asarray(ch.inertia) * request.inertia_scale,
                   viscous=nominal.viscous * np.asarray(ch.viscous), coulomb=nominal.coulomb * np.asarray(ch.coulomb),
                   terms=tuple(replace(t, weight=t.weight * ch.config) for t in nominal.terms))
    residual = None
    if request.gravity_residual:
        rho, gain = float(request.gravity_residual), robot.actuators.input_gain.copy()
        residual = lambda q: rho * robot.gravity(q) / gain  # noqa: E731 - V, the rigid arm's gravity
    limit = robot.actuators.input_limit if robot.actuators.input_kind == "voltage" else None
    return Eq19Plant(true, nominal, limit, request.static_ratio, np.asarray(ch.input_gain, float), residual)


# --------------------------------------------------------------------------- controllers
def _task(request: TrackRequest, base: CircleTask) -> CircleTask:
    return CircleTask(tuple(float(v) for v in request.centre) if request.centre is not None else base.centre,
                      float(request.radius) if request.radius is not None else base.radius,
                      float(request.omega) if request.omega is not None else base.omega, base.elbow)


def _model_file(request: TrackRequest) -> Any:
    from ident.model_file import paper_model_file, read_model_file

    return read_model_file(request.model) if request.model else paper_model_file(request.urdf)


def _from_controller_file(cf: Any, source: str, request: TrackRequest, robot: RobotModel) -> ControllerSetup:
    """The controller of a controller.json, with the request's overrides (and warnings for them)."""
    if tuple(cf.joint_names) != tuple(robot.joint_names):
        raise ConfigError(f"{source}: the controller's joints {list(cf.joint_names)} are not the arm's "
                          f"{list(robot.joint_names)}")
    inner, outer = cf.mfcs_params(), cf.task_params()
    warnings: list[str] = []
    if request.Ts is not None and abs(request.Ts - inner.Ts) > 1e-12:
        raise ConfigError(f"--Ts {request.Ts}: {source} was designed for Ts = {inner.Ts} s; the computer must run it "
                          "at its own sampling period")
    task = _task(request, outer.task)
    if task != outer.task:
        warnings.append(f"the certificate of {source} covers the circle {outer.task.to_dict()['centre']}, "
                        f"r = {outer.task.radius}, w = {outer.task.omega}; this run uses another")
    U = outer.U if request.U is None else float(request.U)
    if U != outer.U:
        warnings.append(f"{source} was certified with U = {outer.U}; this run uses U = {U}")
    delay = inner.delay_samples if request.delay is None else int(request.delay)
    if delay != inner.delay_samples:
        warnings.append(f"{source} was certified with delay {inner.delay_samples}; this run has delay {delay}")
    v_limit = inner.v_limit if request.vmax is None else np.full(3, float(request.vmax))
    inner = replace(inner, delay_samples=delay, v_limit=v_limit)
    outer = replace(outer, task=task, U=U, u_limit=outer.u_limit if request.vmax is None else v_limit)
    cert = cf.doc.get("certificate", {})
    verdict = cert.get("verdict")
    if verdict != "accepted":
        warnings.append(f"{source}: the certificate's verdict is {verdict!r}, not 'accepted'")
    desc = {"kind": "mfcs", "source": source, "variant": inner.variant, "T": inner.T.tolist(), "K": inner.K.tolist(),
            "U": U, "Ts": inner.Ts, "v_limit": v_limit.tolist(), "anti_windup": inner.anti_windup,
            "delay_samples": delay, "certificate": verdict, "T_choice": cf.doc.get("filter", {}).get("choice")}
    T_txt = ", ".join(f"{x:.3g}" for x in inner.T)
    return ControllerSetup(MFCSController(inner, outer), f"MFCS {inner.variant} T=[{T_txt}] ({Path(source).name})",
                           task, inner.Ts, delay, v_limit, desc, tuple(warnings))


def controller_from_text(text: str) -> Any:
    """A ``ControllerFile`` from controller.json's text, checked as ``read_controller_file`` checks a file."""
    import json

    from control.controller_file import controller_from_document

    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"controller_json: not JSON ({exc})") from exc
    return controller_from_document(doc, "controller_json")


def _auto(request: TrackRequest, robot: RobotModel, task: CircleTask, U: float, Ts: float, delay: int) -> ControllerSetup:
    """``T = "auto"``: synthesize on the request's model.json (docs/control.md section 6)."""
    from control.controller_file import ControllerFile, controller_document
    from control.design import DesignRequest, synthesize
    from ident.model_file import file_sha256

    mf = _model_file(request)
    design = synthesize(mf, DesignRequest(T="auto", U=U, Ts=Ts, delay_samples=delay, variant=request.variant or "paper",
                                          vmax=request.vmax, task=task))
    sha = file_sha256(request.model) if request.model else None
    cf = ControllerFile(controller_document(design, request.model, sha))
    return _from_controller_file(cf, f"synthesize --T auto on {request.model or 'the paper model'}",
                                 replace(request, vmax=None, delay=None), robot)


def _baseline(request: TrackRequest, robot: RobotModel, kin: ArmKinematics, task: CircleTask, Ts: float,
              delay: int, v_limit: np.ndarray) -> ControllerSetup:
    """PID or computed torque tuned on the request's model.json (``control.baselines``)."""
    from control.baselines import ComputedTorque, JointPID, joint_models, joint_reference, tune
    from control.design import sensor_noise_rms

    mf = _model_file(request)
    kind = request.baseline
    if kind == "ct":
        kind = "ct-rigid" if request.plant == "urdf" else "ct-compact"
    if kind == "ct-rigid":
        rigid = mf.rigid_robot()
        if rigid is None:
            raise ConfigError(f"{request.model or 'the model'}: no rigid-body section for computed torque; use "
                              "--baseline ct-compact")
        model: Any = RigidBodyPlant(rigid)
    else:
        model = CompactPlant(mf.compact)
    q_start = kin.inverse(task.reference(0.0)[0], task.elbow)
    A, B = joint_models(model, q_start)
    if kind == "pid":
        A, B = mf.compact.inertia.copy(), mf.compact.viscous.copy()   # the identified joint model (eq. 19)
    # criterion 4's budget: the input limit less the model's own input on the task (and its gravity)
    need = np.zeros(3)
    for q, qd, qdd in zip(*joint_reference(kin, task, np.linspace(0.0, task.period, 64))):
        tau = model.inverse_dynamics(q, qd, qdd) + model.viscous * qd + model.coulomb * np.sign(qd)
        need = np.maximum(need, np.abs(tau / model.input_gain))
    noise = sensor_noise_rms(PAPER_POTENTIOMETER.resolution, PAPER_POTENTIOMETER.noise_std)
    tuning = tune(A, B, Ts, delay, noise_rms=noise, v_budget=v_limit - need)
    if kind == "pid":
        K = mf.nominal_K
        ctrl: Any = JointPID(kin, task, K, tuning, Ts, v_limit)
    else:
        ctrl = ComputedTorque(kin, task, model, tuning, Ts, v_limit)
    desc = {"kind": kind, "model": request.model or "paper model (eq. 19/20, URDF rigid body)",
            "tuning": [g.to_dict() for g in tuning], "wn": [g.wn for g in tuning], "Ts": Ts, "delay_samples": delay,
            "v_limit": v_limit.tolist(), "task_input_V": need.tolist(), "certificate": None,
            "rule": "largest wn with the nominal sampled joint loop stable, |S| <= 2, ||Gn||_2 <= 1, "
                    "3 x noise input within the input left by the task"}
    wn = ", ".join(f"{g.wn:.3g}" for g in tuning)
    label = {"pid": "joint PID", "ct-rigid": "computed torque (rigid)", "ct-compact": "computed torque (eq. 19)"}[kind]
    return ControllerSetup(ctrl, f"{label} wn=[{wn}]", task, Ts, delay, v_limit, desc)


def build_controller(request: TrackRequest, robot: RobotModel, kin: ArmKinematics) -> ControllerSetup:
    """The controller of ``request`` (see :class:`TrackRequest`)."""
    from control.controller_file import read_controller_file

    if request.controller is not None:
        return _from_controller_file(read_controller_file(request.controller), str(request.controller), request, robot)
    if request.controller_json is not None:
        return _from_controller_file(controller_from_text(request.controller_json), "controller_json", request, robot)
    task = _task(request, CircleTask())
    U = PAPER_U if request.U is None else float(request.U)
    Ts = PAPER_TS if request.Ts is None else float(request.Ts)
    delay = 0 if request.delay is None else int(request.delay)
    v_limit = (np.asarray(robot.actuators.input_limit, float) if request.vmax is None
               else np.full(3, float(request.vmax)))
    if request.T == "auto":
        return _auto(request, robot, task, U, Ts, delay)
    if request.baseline is not None:
        return _baseline(request, robot, kin, task, Ts, delay, v_limit)
    K = _model_file(request).nominal_K if request.model else PAPER_EQ20_K.copy()
    if request.no_mfcs:
        variant, T = "none", np.zeros(3)
    else:
        variant = request.variant or "paper"
        T = np.broadcast_to(np.asarray(PAPER_T if request.T is None else request.T, float), (3,)).copy()
    inner = MFCSParams(np.asarray(K, float), T, Ts, v_limit, variant, "clamp", delay)
    outer = TaskParams(ArmKinematics(kin.l2, kin.l3, kin.shoulder), task, np.asarray(K, float), U, v_limit)
    T_txt = ", ".join(f"{x:.3g}" for x in T) if len(set(T.tolist())) > 1 else f"{T[0]:.3g}"
    label = "no MFCS (v = u)" if variant == "none" else f"MFCS {variant} T={T_txt}"
    desc = {"kind": "mfcs", "source": "--no-mfcs" if variant == "none" else "--T", "variant": variant,
            "T": T.tolist(), "K": np.asarray(K, float).tolist(), "U": U, "Ts": Ts, "v_limit": v_limit.tolist(),
            "anti_windup": "clamp", "delay_samples": delay, "certificate": None}
    return ControllerSetup(MFCSController(inner, outer), label, task, Ts, delay, v_limit, desc)


class _Recorder:
    """Wraps a controller to keep eq. 22's ``u`` (or the baseline's raw output) per sample."""

    def __init__(self, inner: Any):
        self.inner = inner
        self.u: list[np.ndarray] = []

    def reset(self, q0: np.ndarray) -> None:
        self.inner.reset(q0)
        self.u = []

    def step(self, k: int, t: float, q_meas: np.ndarray) -> np.ndarray:
        v = self.inner.step(k, t, q_meas)
        last = getattr(self.inner, "last_u", None)
        self.u.append(np.full(v.shape, np.nan) if last is None else np.asarray(last, float).copy())
        return v


# --------------------------------------------------------------------------- the run
def _divergence(loop: LoopResult, err: np.ndarray, v_limit: np.ndarray, fault: bool,
                bound: float) -> tuple[str | None, float | None]:
    """Why the run counts as diverged and when (module docstring), or ``(None, None)``."""
    if loop.diverged:
        return "the state blew up (a joint velocity beyond 1e3 rad/s)", float(loop.t[-1])
    far = np.flatnonzero(err > bound)
    if far.size:
        return f"the tool left the path (task error > {bound:g} m)", float(loop.t[far[0]])
    if fault:
        return "a controller fault (singular Jacobian or a non-finite value)", None
    tail = loop.u[3 * len(loop.u) // 4:]
    if tail.shape[0] >= 8:
        lim = np.asarray(v_limit, float) * (1.0 - 1e-9)
        hi, lo = np.mean(tail >= lim, axis=0), np.mean(tail <= -lim, axis=0)
        ring = np.flatnonzero((hi >= 0.05) & (lo >= 0.05))
        if ring.size:
            return f"joint {int(ring[0]) + 1}'s input rings between the limits (a saturated instability)", None
    return None, None


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def summarise(loop: LoopResult, kin: ArmKinematics, task: CircleTask, Ts: float, v_limit: np.ndarray,
              amp_limit: np.ndarray, fault: bool, diverge_error: float) -> dict[str, Any]:
    """The run's numbers (JSON-ready): Ip, errors, input, chattering, saturation, divergence."""
    x = kin.position(loop.q)
    x_ref, _ = task.reference(loop.t)
    err = np.linalg.norm(x - x_ref, axis=1)
    reason, t_div = _divergence(loop, err, np.minimum(v_limit, amp_limit), fault, diverge_error)
    N = task.samples(Ts)
    turns = int(np.floor((loop.t.size - 1) / N + 1e-9))
    Ip = performance_index(x, task, Ts) if reason is None and turns >= 1 else None
    Ip_meas = (performance_index(kin.position(loop.q_meas), task, Ts) if Ip is not None else None)
    at_limit = np.abs(loop.u) >= np.minimum(v_limit, amp_limit) * (1.0 - 1e-9)
    sat = loop.saturated | at_limit | (np.abs(loop.u_cmd) >= v_limit * (1.0 - 1e-9))
    k = int(np.argmax(err))
    out: dict[str, Any] = {
        "Ip": Ip,
        "Ip_units": "m^2",
        "Ip_definition": f"sum over k = 0..N of (x_k - a - r sin(w k Ts))^2 + (z_k - c - r cos(w k Ts))^2, "
                         f"N = floor(2 pi/(w Ts)) = {N}; true tool position, shoulder frame",
        "Ip_samples": N + 1,
        "Ip_rms_error_m": None if Ip is None else float(np.sqrt(Ip / (N + 1))),
        "Ip_measured": Ip_meas,
        "Ip_turns": ([performance_index(x, task, Ts, j * N) for j in range(turns)] if Ip is not None else None),
        "task_error_rms_m": float(np.sqrt(np.mean(err**2))),
        "task_error_max_m": float(err[k]),
        "t_task_error_max_s": float(loop.t[k]),
        "y_error_rms_m": float(np.sqrt(np.mean((x[:, 1] - x_ref[:, 1]) ** 2))),
        "input_peak_V": np.max(np.abs(loop.u), axis=0).tolist(),
        "input_rms_V": np.sqrt(np.mean(loop.u**2, axis=0)).tolist(),
        "input_limit_V": np.minimum(v_limit, amp_limit).tolist(),
        "chattering_V": chattering(loop.u).tolist(),
        "chattering_definition": "RMS of the input's second difference v_k+1 - 2 v_k + v_k-1 (V)",
        "saturated": bool(sat.any()),
        "saturated_fraction": float(sat.any(axis=1).mean()),
        "diverged": reason is not None,
        "diverged_reason": reason,
        "t_diverged_s": t_div,
        "controller_fault": bool(fault),
        "samples": int(loop.t.size),
        "duration_s": float(loop.t[-1]),
    }
    return _jsonable(out)


def _sha256(path: Path | None) -> str | None:
    if path is None or not Path(path).is_file():
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _paper_value(request: TrackRequest, setup: ControllerSetup) -> float | None:
    """The paper's printed Ip when this run is one of its three cases (noise-free, no delay, defaults)."""
    d = setup.description
    default_task = setup.task == CircleTask()
    if not (default_task and setup.Ts == PAPER_TS and d.get("U") == PAPER_U and setup.delay == 0 and request.periods >= 1):
        return None
    if d.get("kind") != "mfcs" or request.controller or request.controller_json or request.T == "auto":
        return None
    if d["variant"] == "none":
        return PAPER_IP[None]
    T = set(d["T"])
    if d["variant"] == "paper" and len(T) == 1 and T.pop() in (2.0, 3.0):
        return PAPER_IP[float(d["T"][0])]
    return None


def track(request: TrackRequest, progress: bool = False) -> TrackResult:
    """Run the experiment (module docstring).

    Args:
        request: what to run.
        progress: a progress bar on stderr.

    Returns:
        The run log (``t``; ``q1..3`` the measured angles; ``dq1..3`` the true velocities;
        ``v1..3`` the applied voltage; extras ``x, y, z`` the true tool position and
        ``x_ref, y_ref, z_ref`` the desired one, m, world frame; ``q_ref1..3`` rad;
        ``q_true1..3`` rad; ``u1..3`` eq. 22's model input or the baseline's raw output, V;
        ``error`` m), the summary (also ``log.metadata["summary"]``), the loop result.

    Raises:
        ConfigError: a bad request (the message says which field and what to use).
    """
    request.validate()
    robot = load_robot(request.urdf)
    kin = kinematics_from_robot(robot)
    setup = build_controller(request, robot, kin)
    task, Ts = setup.task, setup.Ts
    kin_c = setup.controller.outer.kin if isinstance(setup.controller, MFCSController) and \
        isinstance(setup.controller.outer, TaskParams) else kin
    plant = build_track_plant(request, robot)
    alpha = request.gravity_compensation
    if alpha is None:
        alpha = 1.0 if request.plant == "urdf" else 0.0   # eq. 19 is the counterbalanced arm already
    config = LoopConfig(sample_period=Ts, physics_dt=min(request.physics_dt, Ts), delay_samples=setup.delay,
                        gravity_compensation=float(alpha), saturate=True,
                        sensor=PAPER_POTENTIOMETER if request.noise else Potentiometer())
    try:
        q0 = kin.inverse(task.reference(0.0)[0], task.elbow)
    except ConfigError as exc:
        raise ConfigError(f"the circle's top {task.reference(0.0)[0].tolist()} m: {exc}") from exc
    duration = request.periods * task.samples(Ts) * Ts
    recorder = _Recorder(setup.controller)
    loop = run_loop(plant, recorder, q0, duration, config, np.random.default_rng(request.seed), progress=progress)
    fault = bool(getattr(setup.controller, "fault", False))
    summary = summarise(loop, kin, task, Ts, setup.v_limit, plant.input_limit, fault, request.diverge_error)
    paper = _paper_value(request, setup)
    summary.update(controller=setup.label, paper_Ip=paper,
                   Ip_over_paper=(None if paper is None or summary["Ip"] is None else summary["Ip"] / paper),
                   warnings=list(setup.warnings))
    log = _run_log(request, robot, kin, kin_c, task, loop, recorder, setup, plant, config, summary)
    return TrackResult(log, summary, loop, request)


def _run_log(request: TrackRequest, robot: RobotModel, kin: ArmKinematics, kin_c: ArmKinematics, task: CircleTask,
             loop: LoopResult, recorder: _Recorder, setup: ControllerSetup, plant: Plant, config: LoopConfig,
             summary: dict[str, Any]) -> JointLog:
    """The run log of DESIGN.md: measured angles, input, task-space columns, summary in metadata."""
    shoulder = np.asarray(kin.shoulder, float)
    x = kin.position(loop.q) + shoulder
    x_ref, _ = task.reference(loop.t)
    x_ref = x_ref + shoulder
    q_ref = kin.inverse(x_ref - shoulder, task.elbow)
    u = np.array(recorder.u[:loop.t.size], float).reshape(loop.t.size, 3)
    extra = {"x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "x_ref": x_ref[:, 0], "y_ref": x_ref[:, 1], "z_ref": x_ref[:, 2]}
    extra.update({f"q_ref{i + 1}": q_ref[:, i] for i in range(3)})
    extra.update({f"q_true{i + 1}": loop.q[:, i] for i in range(3)})
    if np.all(np.isfinite(u)):
        extra.update({f"u{i + 1}": u[:, i] for i in range(3)})
    extra["error"] = np.linalg.norm(x - x_ref, axis=1)
    units = {k: "m" for k in ("x", "y", "z", "x_ref", "y_ref", "z_ref", "error")}
    units.update({f"q_ref{i + 1}": "rad" for i in range(3)})
    units.update({f"q_true{i + 1}": "rad" for i in range(3)})
    units.update({f"u{i + 1}": "V" for i in range(3)})
    urdf = robot.urdf_path
    metadata = _jsonable({
        "source": "track",
        "input_hold": "zoh",
        "sample_period": setup.Ts,
        "joint_names": list(robot.joint_names),
        "units": units,
        "columns": {"q": "measured angles (what the computer read)", "dq": "true velocities (simulator)",
                    "v": "voltage applied over [t_k, t_k+1) (after eq. 16, saturation, delay)",
                    "x, y, z": "true tool position (the pen), world frame = shoulder frame + shoulder",
                    "x_ref, y_ref, z_ref": "the circle, world frame", "q_ref": "inverse kinematics of the circle",
                    "q_true": "true angles", "u": "eq. 22's model input (MFCS) or the baseline's unclipped output",
                    "error": "|x - x_ref|"},
        "frame": {"task": "shoulder (joint-2 axis) origin, Z up", "world_offset_m": shoulder.tolist()},
        "Ip": summary["Ip"],
        "Ip_units": "m^2",
        "summary": summary,
        "request": request.to_dict(),
        "controller": setup.description,
        "task": task.to_dict(),
        "kinematics": {"plant": kin.to_dict(), "controller": kin_c.to_dict()},
        "plant": plant.describe(),
        "loop": config.to_dict(),
        "urdf": str(urdf) if urdf else None,
        "urdf_sha256": _sha256(urdf),
    })
    return JointLog(t=loop.t.copy(), q=loop.q_meas.copy(), joint_names=tuple(robot.joint_names), input=loop.u.copy(),
                    input_kind="voltage", dq=loop.dq.copy(), extra=extra, metadata=metadata)


# --------------------------------------------------------------------------- the Fig. 5 plot
def error_gain(errors: list[float], radius: float) -> float:
    """A 1-2-5 magnification that draws the largest error at about a third of the radius."""
    e = max([v for v in errors if v and np.isfinite(v)] or [radius])
    raw = max(1.0, 0.35 * radius / e)
    mag = 10 ** np.floor(np.log10(raw))
    return float(max(s * mag for s in (1, 2, 5) if s * mag <= raw))


def draw_trace(ax_true: Any, ax_gain: Any, result: TrackResult, title: str, gain: float) -> None:
    """One run as the paper's Fig. 5 draws it: the X-Z trace (bold) over the circle (thin), in cm,
    shoulder frame; and beside or below it the error magnified ``gain`` times around the circle."""
    shoulder = np.asarray(result.log.metadata["frame"]["world_offset_m"], float)
    x = np.column_stack([result.log.extra["x"], result.log.extra["z"]]) - shoulder[[0, 2]]
    xr = np.column_stack([result.log.extra["x_ref"], result.log.extra["z_ref"]]) - shoulder[[0, 2]]
    task = CircleTask.from_dict(result.log.metadata["task"])
    ph = np.linspace(0, 2 * np.pi, 400)
    a, _, c = task.centre
    circle = np.column_stack([a + task.radius * np.sin(ph), c + task.radius * np.cos(ph)])
    s = result.summary
    score = "DIVERGED" if s["diverged"] else f"Ip = {s['Ip']:.4g} m$^2$"
    for ax, pts, sub in ((ax_true, x, "true scale"), (ax_gain, xr + gain * (x - xr), f"error x {gain:g}")):
        if ax is None:
            continue
        ax.plot(100 * circle[:, 0], 100 * circle[:, 1], color="0.55", lw=0.8, label="desired")
        ax.plot(100 * pts[:, 0], 100 * pts[:, 1], color="k", lw=2.0, label="pen (actual)")
        ax.plot(100 * pts[0, 0], 100 * pts[0, 1], "o", color="tab:red", ms=4, label="start")
        ax.set_aspect("equal")
        ax.set_xlabel("X (cm)")
        ax.set_ylabel("Z (cm)")
        ax.set_title(f"{title}\n{score} ({sub})", fontsize=9)
        r = 100 * task.radius
        ax.set_xlim(100 * a - 1.6 * r, 100 * a + 1.6 * r)
        ax.set_ylim(100 * c - 1.6 * r, 100 * c + 1.6 * r)
        ax.grid(alpha=0.3)


def write_trace_plot(result: TrackResult, path: str | Path, overwrite: bool = False) -> Path:
    """The run's X-Z trace like Fig. 5 (true scale and magnified error), PNG, atomically."""
    from atomic_io import atomic_path
    from control.plots import _plt

    plt = _plt()
    gain = error_gain([result.summary["task_error_max_m"]], CircleTask.from_dict(result.log.metadata["task"]).radius)
    if gain > 1:
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.0, 4.6))
    else:   # the error is visible at true scale: one panel
        fig, a1 = plt.subplots(1, 1, figsize=(4.8, 4.6))
        a2 = None
    draw_trace(a1, a2, result, result.summary["controller"], gain)
    a1.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    with atomic_path(path, overwrite) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)
