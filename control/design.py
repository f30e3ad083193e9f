"""Choosing ``f(s)``: the largest ``T`` per joint that the sampled loop can be trusted with.

A candidate ``T`` (one value per joint) is **accepted** when, for every member of the plant
family (``control.uncertainty``) and the loop exactly as it runs (``control.discrete``):

1. **stability**: the sampled closed loop's spectral radius is below 1;
2. **margin**: the loop broken at the plant input has ``|S_ii(e^jwTs)| <= Ms_max`` on every
   joint (others closed) and ``sigma_max(S) <= Ms_max`` (all joints at once). ``Ms_max = 2``
   is a modulus margin of 0.5: at least 6 dB of gain margin (``[0.67, 2]`` simultaneous
   gain changes) and 29 degrees of phase margin in every loop;
3. **noise through Gn**: the RMS angle that the sensor noise (independent, white per
   sample, the same RMS on every joint) puts on joint ``i`` -- the norm of row ``i`` of the
   sampled ``Gn``, ``||Gn_i||_2`` -- is at most ``noise_gain_max`` times the sensor's own RMS
   (default 1: feedback may not make the arm noisier than the measurement);
4. **input on the task**: ``max |v|`` on one turn of the circle (the linear loop of each
   member driven by the reference, its load and Coulomb friction) plus
   ``noise_peak_factor`` RMS of the noise-driven input, plus eq. 16's gravity feed-forward,
   stays within ``vmax``.

``--T auto`` starts every joint at ``T_lo`` (which must pass), then raises one joint at a
time on a geometric scan (x1.5) up to the first failure of that joint's own criteria and
bisects to 0.5 %, twice round the joints; then, if the joints together violate
``sigma_max(S)`` (or another joint's criteria), it pulls all of them back along one
geometric path to the last passing point (see :func:`_search`). Each ``T_i`` is so the
largest value, with every smaller one also accepted, that its own loop allows, less the
shared pull-back; the constraint that failed just above it is reported as binding. A
manual ``T`` is checked the same way and refused with the reasons (``UnsafeDesign``)
unless forced.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from control.discrete import (VARIANTS, ClosedLoopSS, DiscreteController, SampledFamily, closed_loop,
                              discrete_controller, frequency_grid_discrete, initial_state, inv_small, loop_at_input,
                              max_singular_value, noise_gains, sample_family, simulate_linear)
from control.robust import ContinuousCertificate, certify_continuous, frequency_grid_continuous
from control.tracking import ArmKinematics, CircleTask, kinematics_from_robot
from control.uncertainty import DEFAULT_RADII, PlantFamily, plant_family
from errors import ConfigError

#: bisection tolerance on T (relative) and the scan factor.
REL_TOL = 0.005
SCAN_FACTOR = 1.5


class UnsafeDesign(ConfigError):
    """A requested design the certificate refuses (or no design at all is safe)."""


def sensor_noise_rms(resolution: float, noise_std: float) -> float:
    """rad rms of a potentiometer: white noise plus quantisation (``resolution^2 / 12``)."""
    return float(np.sqrt(noise_std**2 + resolution**2 / 12.0))


def _default_noise() -> float:
    from sim.loop import PAPER_POTENTIOMETER

    return sensor_noise_rms(PAPER_POTENTIOMETER.resolution, PAPER_POTENTIOMETER.noise_std)


@dataclass(frozen=True)
class DesignRequest:
    """What ``synthesize`` is asked for (the CLI flags).

    Attributes:
        T: ``"auto"``, one value for all joints, or one per joint (1/s).
        U: 1/s, eq. 22's gain (< 0).
        Ts: s, sampling period.
        vmax: V, input bound on the task (None: the model's input limit, else 10 V).
        delay_samples: 0 or 1 computation delay.
        variant: inner loop: ``paper`` (eq. 23), ``exact``, ``dob``, ``none``.
        anti_windup: ``clamp`` or ``none`` (runtime).
        max_sensitivity: ``Ms_max`` (criterion 2).
        noise_gain_max: criterion 3.
        noise_rms: rad, sensor noise (None: the paper's potentiometer, 12 bit over 340 deg
            and 0.5 mrad: 0.65 mrad rms).
        noise_peak_factor: criterion 4's multiple of the noise-driven input RMS.
        coverage: parameter std's the family spans.
        family: ``"both"`` (eq. 19 and rigid-body members), ``"compact"`` or ``"rigid"``.
        gravity_compensation: fraction of ``g`` cancelled by eq. 16 on the rigid arm.
        task: the circle. angles, radii: configuration grid.
        freq_points: points of each frequency grid.
        T_range: (lo, hi) 1/s, the auto search's range.
        force: accept a refused manual ``T`` (recorded loudly in the certificate).
    """

    T: Any = "auto"
    U: float = -0.8
    Ts: float = 0.016
    vmax: float | None = None
    delay_samples: int = 0
    variant: str = "paper"
    anti_windup: str = "clamp"
    max_sensitivity: float = 2.0
    noise_gain_max: float = 1.0
    noise_rms: float | None = None
    noise_peak_factor: float = 3.0
    coverage: float = 3.0
    family: str = "both"
    gravity_compensation: float = 1.0
    task: CircleTask = field(default_factory=CircleTask)
    angles: int = 8
    radii: tuple[float, ...] = DEFAULT_RADII
    freq_points: int = 300
    T_range: tuple[float, float] = (0.05, 1000.0)
    force: bool = False

    def validate(self) -> None:
        """Raise ``ConfigError`` naming the bad field and what to use instead."""
        if not self.U < 0:
            raise UnsafeDesign(f"--U {self.U}: eq. 22 gives phidot = U phi, stable only for U < 0 "
                               "(the paper uses -0.8 1/s)")
        if not 1e-4 <= self.Ts <= 1.0:
            raise ConfigError(f"--Ts {self.Ts} s: choose a sampling period between 1e-4 and 1 s (the paper: 0.016)")
        if self.family not in ("both", "compact", "rigid"):
            raise ConfigError(f"--family {self.family!r}: choose 'both', 'compact' or 'rigid'")
        if self.variant not in VARIANTS:
            raise ConfigError(f"--variant {self.variant!r}: choose one of {list(VARIANTS)}")
        if self.delay_samples not in (0, 1):
            raise ConfigError(f"delay_samples must be 0 or 1, got {self.delay_samples}")
        if self.vmax is not None and not self.vmax > 0:
            raise ConfigError(f"--vmax {self.vmax} V must be > 0")
        if not self.max_sensitivity > 1:
            raise ConfigError(f"--max-sensitivity {self.max_sensitivity} must be > 1 (|S| >= 1 somewhere for any "
                              "loop; 2 is the usual bound)")
        if not self.noise_gain_max > 0:
            raise ConfigError(f"--noise-gain {self.noise_gain_max} must be > 0")
        lo, hi = self.T_range
        if not 0 < lo < hi:
            raise ConfigError(f"T range {self.T_range} must satisfy 0 < lo < hi")
        if not isinstance(self.T, str):
            T = np.atleast_1d(np.asarray(self.T, float))
            if not (np.all(np.isfinite(T)) and np.all(T > 0)):
                raise UnsafeDesign(f"--T {self.T}: the filter f = T/(s + T) needs T > 0 on every joint (1/s)")
        elif self.T != "auto":
            raise ConfigError(f"--T {self.T!r}: give 'auto', a number, or one number per joint")


@dataclass(frozen=True)
class Evaluation:
    """The sampled-loop checks of one candidate ``T`` over the family.

    Attributes:
        T: (n,) 1/s.
        spectral_radius: max over members; rho_member: its name.
        Ms: (n,) worst ``|S_ii|``; Ms_omega: (n,) rad/s; Ms_member: (n,) names.
        Ms_mimo: worst ``sigma_max(S)``; Ms_mimo_omega, Ms_mimo_member, Ms_mimo_joint.
        noise_gain: (n,) worst ``||Gn_i||_2`` (row i); noise_v_rms: (n,) V rms of the input the sensor
            noise drives (at ``noise_rms``).
        v_task: (n,) V, worst ``max |v|`` on the task without noise; v_peak: (n,) the
            criterion-4 total; gravity_ff: (n,) V.
        min_damping: smallest damping ratio of a closed-loop pole (z -> ln z / Ts).
        failures: per joint, the violated criteria as text.
        complete: the task check ran (it is skipped when the candidate already failed, and
            for an unstable loop; noise is checked whenever the loop is stable).
    """

    T: np.ndarray
    spectral_radius: float
    rho_member: str
    rho_joint: int
    Ms: np.ndarray
    Ms_omega: np.ndarray
    Ms_member: list[str]
    Ms_mimo: float
    Ms_mimo_omega: float
    Ms_mimo_member: str
    Ms_mimo_joint: int
    noise_gain: np.ndarray | None
    noise_v_rms: np.ndarray | None
    v_task: np.ndarray | None
    v_peak: np.ndarray | None
    gravity_ff: np.ndarray
    min_damping: float
    failures: list[list[str]]
    complete: bool

    @property
    def ok(self) -> bool:
        return not any(self.failures)

    def to_dict(self, names: tuple[str, ...], criteria: dict[str, Any]) -> dict[str, Any]:
        per_joint = {}
        for i, name in enumerate(names):
            per_joint[name] = {
                "T": float(self.T[i]),
                "Ms": float(self.Ms[i]), "Ms_omega_rad_s": float(self.Ms_omega[i]), "Ms_member": self.Ms_member[i],
                "modulus_margin": float(1.0 / self.Ms[i]),
                "noise_gain": None if self.noise_gain is None else float(self.noise_gain[i]),
                "noise_input_rms_V": None if self.noise_v_rms is None else float(self.noise_v_rms[i]),
                "task_input_peak_V": None if self.v_task is None else float(self.v_task[i]),
                "input_bound_total_V": None if self.v_peak is None else float(self.v_peak[i]),
                "gravity_feedforward_V": float(self.gravity_ff[i]),
                "failures": self.failures[i],
            }
        return {
            "stable": bool(self.spectral_radius < 1.0),
            "spectral_radius": self.spectral_radius, "spectral_radius_member": self.rho_member,
            "Ms_mimo": self.Ms_mimo, "Ms_mimo_omega_rad_s": self.Ms_mimo_omega, "Ms_mimo_member": self.Ms_mimo_member,
            "min_damping_ratio": self.min_damping,
            "joints": per_joint,
            "criteria": criteria,
        }


@dataclass
class Evaluator:
    """Checks candidate ``T`` vectors against criteria 1-4 (the module docstring).

    Built once per design: the family is discretised once, the task reference sampled once.
    """

    family: PlantFamily
    sampled: SampledFamily
    K: np.ndarray
    U: float
    variant: str
    vmax: np.ndarray
    max_sensitivity: float
    noise_gain_max: float
    noise_rms: float
    noise_peak_factor: float
    task_inputs: np.ndarray          # (steps, N_task, 4n) exogenous inputs of the task run
    task_members: np.ndarray         # (N_task,) indices of the members on the circle itself
    q_start: np.ndarray              # (n,) rad
    gravity_ff: np.ndarray           # (n,) V
    calls: int = 0

    @property
    def n(self) -> int:
        return int(self.K.size)

    def controller(self, T: np.ndarray) -> DiscreteController:
        return discrete_controller(self.variant, self.K, T, self.sampled.Ts, self.sampled.delay_samples)

    def evaluate(self, T: np.ndarray, full: bool = False, task: bool = True, mimo: bool = True) -> Evaluation:
        """Criteria 1-4 at ``T`` (n,).

        Args:
            T: (n,) 1/s.
            full: compute 3-4 even when 1-2 fail (for reports).
            task: run criterion 4 (the task simulation, the costly part).
            mimo: count ``sigma_max(S) > Ms_max`` as a failure (the per-joint search leaves
                it to its second phase).
        """
        self.calls += 1
        n, names = self.n, [m.name for m in self.family.members]
        T = np.asarray(T, float)
        ctrl = self.controller(T)
        cl = closed_loop(self.sampled, ctrl, self.U)
        eig = np.linalg.eigvals(cl.A)
        rho_m = np.abs(eig).max(axis=-1)
        worst = int(np.argmax(rho_m))
        rho = float(rho_m[worst])
        rho_joint = self._unstable_joint(cl.A[worst], ctrl) if rho >= 1.0 else -1
        zeta = _min_damping(eig, self.sampled.Ts)

        L = loop_at_input(self.sampled, ctrl, self.U)                # (N, F, n, n)
        S = inv_small(np.eye(n) + L)
        absS = np.abs(S)
        Sii = np.diagonal(absS, axis1=-2, axis2=-1)                  # (N, F, n)
        flat = Sii.transpose(2, 0, 1).reshape(n, -1)
        idx = np.argmax(flat, axis=1)
        F = self.sampled.omega.size
        Ms = flat[np.arange(n), idx]
        Ms_w = self.sampled.omega[idx % F]
        Ms_who = [names[i // F] for i in idx]
        Ms_mimo, (a, f) = max_singular_value(S, absS)
        mimo_joint = int(np.argmax(np.linalg.norm(S[a, f], axis=1)))

        failures: list[list[str]] = [[] for _ in range(n)]
        if rho >= 1.0:
            failures[rho_joint].append(f"unstable: spectral radius {rho:.4f} >= 1 ({names[worst]})")
        for i in range(n):
            if Ms[i] > self.max_sensitivity:
                failures[i].append(f"margin: Ms = {Ms[i]:.3f} > {self.max_sensitivity:g} at {Ms_w[i]:.3g} rad/s "
                                   f"({Ms_who[i]})")
        if mimo and Ms_mimo > self.max_sensitivity and not failures[mimo_joint]:
            failures[mimo_joint].append(f"margin: sigma_max(S) = {Ms_mimo:.3f} > {self.max_sensitivity:g} at "
                                        f"{self.sampled.omega[f]:.3g} rad/s ({names[a]}, coupling)")
        # the task run is the costly part: skipped once the candidate has failed anyway, except in
        # the per-joint search (mimo=False), where another joint's failure must not hide this one's
        complete = task and (full or not mimo or not any(failures))
        ng = nv = vtask = vpeak = None
        if rho < 1.0:
            ng, nv = noise_gains(cl, n)
            ng, nv = ng.max(axis=0), self.noise_rms * nv.max(axis=0)      # nv in V rms
            for i in range(n):
                if ng[i] > self.noise_gain_max:
                    failures[i].append(f"noise: ||Gn||_2 = {ng[i]:.3f} > {self.noise_gain_max:g} "
                                       f"(sensor noise {1e3 * self.noise_rms:.3g} mrad rms -> "
                                       f"{1e3 * self.noise_rms * ng[i]:.3g} mrad rms on the joint)")
        if complete and rho < 1.0:
            sub = self.task_members
            cl_task = ClosedLoopSS(cl.A[sub], cl.B[sub], cl.C_q, cl.C_v, cl.D_v)
            z0 = initial_state(self.sampled, ctrl, self.q_start)[sub]
            _, v = simulate_linear(cl_task, z0, self.task_inputs)
            vtask = np.abs(v).max(axis=(0, 1))
            vpeak = vtask + self.noise_peak_factor * nv + self.gravity_ff
            for i in range(n):
                if vpeak[i] > self.vmax[i]:
                    failures[i].append(f"input: task peak {vtask[i]:.2f} V + {self.noise_peak_factor:g} x noise "
                                       f"{nv[i]:.2f} V rms + gravity {self.gravity_ff[i]:.2f} V = "
                                       f"{vpeak[i]:.2f} V > vmax {self.vmax[i]:g} V")
        return Evaluation(T.copy(), rho, names[worst], rho_joint, Ms, Ms_w, Ms_who, Ms_mimo,
                          float(self.sampled.omega[f]), names[a], mimo_joint, ng, nv, vtask, vpeak,
                          self.gravity_ff, zeta, failures, complete)

    def _unstable_joint(self, A: np.ndarray, ctrl: DiscreteController) -> int:
        """The joint whose states carry the unstable mode most."""
        n = self.n
        lam, vec = np.linalg.eig(A)
        w = np.abs(vec[:, int(np.argmax(np.abs(lam)))]) ** 2
        per = np.array([w[i::n].sum() for i in range(n)])  # every state block is ordered by joint
        return int(np.argmax(per))


def _min_damping(eig: np.ndarray, Ts: float) -> float:
    """Smallest ``zeta = -Re(s)/|s|`` of the poles mapped by ``s = ln z / Ts`` (z = 0 skipped)."""
    z = eig[np.abs(eig) > 1e-12]
    s = np.log(z.astype(complex)) / Ts
    mag = np.abs(s)
    ok = mag > 1e-12
    return float(np.min(-s.real[ok] / mag[ok])) if np.any(ok) else 1.0


def task_members(family: PlantFamily, kin: ArmKinematics, task: CircleTask, tol: float = 1e-6) -> np.ndarray:
    """Indices of the members linearised on the circle itself (or at its centre)."""
    x = kin.position(np.array([m.q for m in family.members]))
    r = np.hypot(x[:, 0] - task.centre[0], x[:, 2] - task.centre[2])
    on = (np.abs(r - task.radius) < tol) | (r < tol)
    return np.flatnonzero(on) if on.any() else np.arange(len(family))


def task_exogenous(family: PlantFamily, kin: ArmKinematics, task: CircleTask, K: np.ndarray, Ts: float,
                   members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The task run's inputs ``w = [n, th_ref, uff, w_d]`` for the given members, and the start angles.

    Per member (coordinates ``q - q_m``): ``th_ref = th_d(t) - q_m``, ``uff = K thdot_d``
    (eq. 22's ``Q`` linearised), ``w_d = -(d_m + C sgn(thdot_d))`` (its load and Coulomb
    friction). One turn, ``k = 0 .. N``, ``N = floor(2 pi / (w Ts))``.
    """
    t = np.arange(task.samples(Ts) + 1) * Ts
    qd, dqd = task.joint_reference(kin, t)
    n = K.size
    w = np.zeros((t.size, len(members), 4 * n))
    for a, mem in enumerate(family.members[i] for i in members):
        w[:, a, n:2 * n] = qd - mem.q
        w[:, a, 2 * n:3 * n] = K * dqd
        w[:, a, 3 * n:] = -(mem.offset + mem.coulomb * np.sign(dqd))
    return w, qd[0]


@dataclass(frozen=True)
class Design:
    """A synthesised controller and its certificate.

    Attributes:
        request: what was asked.
        joint_names: (n,). K: (n,) V s/rad. T: (n,) 1/s. vmax: (n,) V.
        kinematics: the arm. evaluation: the sampled-loop checks at ``T``.
        continuous: Props. 1-4, Rosenbrock, poles at ``T``.
        accepted: the certificate holds; forced: accepted only because of ``force``.
        binding: per joint, what stopped ``T`` from growing (auto), or None.
        search: how the search went (evaluations, seconds, trace).
        family: the plant family's description.
        warnings: loud notes (forced, capped, ...).
    """

    request: DesignRequest
    joint_names: tuple[str, ...]
    K: np.ndarray
    T: np.ndarray
    vmax: np.ndarray
    kinematics: ArmKinematics
    evaluation: Evaluation
    continuous: ContinuousCertificate
    accepted: bool
    forced: bool
    binding: list[str | None]
    search: dict[str, Any]
    family: dict[str, Any]
    criteria: dict[str, Any]
    warnings: list[str]
    evaluator: Any = field(default=None, repr=False, compare=False)  # kept for plots; not serialised

    def to_dict(self) -> dict[str, Any]:
        """``T`` per joint and the certificate (controller.json holds these and the runtime)."""
        return {"joint_names": list(self.joint_names), "T": self.T.tolist(), "K": self.K.tolist(),
                "certificate": self.certificate(), "warnings": list(self.warnings)}

    def certificate(self) -> dict[str, Any]:
        """The ``certificate`` section of controller.json."""
        ev = self.evaluation
        return {
            "verdict": "accepted" if self.accepted else ("forced" if self.forced else "refused"),
            "forced": self.forced,
            "reasons": [f"{self.joint_names[i]}: {msg}" for i, fs in enumerate(ev.failures) for msg in fs],
            "criteria": self.criteria,
            "discrete": {**ev.to_dict(self.joint_names, self.criteria),
                         "grid": {"omega_min_rad_s": float(self.search["omega_discrete"][0]),
                                  "omega_max_rad_s": float(self.search["omega_discrete"][-1]),
                                  "points": int(self.search["omega_discrete"].size), "spacing": "log",
                                  "to": "Nyquist frequency pi/Ts"},
                         "loop": {"Ts_s": self.request.Ts, "hold": "zero-order", "delay_samples":
                                  self.request.delay_samples, "velocity": "(th_k - th_k-1)/Ts",
                                  "outer_loop": "eq. 22 linearised: u = U K (th - th_ref) + K thdot_ref",
                                  "broken_at": "plant input (S = (I + L)^-1, L = -z^-d Cv(z) P(z))"}},
            "continuous": self.continuous.to_dict(),
            "family": self.family,
            "binding": dict(zip(self.joint_names, self.binding)),
            "pullback": self.search.get("pullback"),
        }


def _family_for(model_file: Any, request: DesignRequest) -> tuple[PlantFamily, ArmKinematics, Any]:
    robot = model_file.rigid_robot() if model_file.rigid_body is not None else None
    if robot is None and model_file.urdf:
        from robot.model import load_robot
        robot_k = load_robot(model_file.urdf)
    else:
        robot_k = robot
    if model_file.n != 3:
        raise ConfigError(f"model.json has {model_file.n} joints; the circle task and eq. 22 are the paper's "
                          "3-DOF arm")
    kin = kinematics_from_robot(robot_k) if robot_k is not None else ArmKinematics()
    sources = ("compact", "rigid") if request.family == "both" else (request.family,)
    family = plant_family(model_file, kin, request.task, request.coverage, request.angles, request.radii,
                          request.gravity_compensation, robot=robot, sources=sources)
    return family, kin, robot


def build_evaluator(model_file: Any, request: DesignRequest) -> tuple[Evaluator, ArmKinematics, Any]:
    """Everything that does not depend on ``T``: the family, its sampled form, the task run."""
    request.validate()
    family, kin, robot = _family_for(model_file, request)
    K = np.asarray(model_file.nominal_K, float)
    omega = frequency_grid_discrete(request.Ts, request.freq_points)
    sf = sample_family(family, request.Ts, request.delay_samples, omega)
    if request.vmax is not None:
        vmax = np.full(model_file.n, float(request.vmax))
    elif robot is not None:
        vmax = np.asarray(robot.actuators.input_limit, float).copy()
    else:
        vmax = np.full(model_file.n, 10.0)
    if not np.all(np.isfinite(vmax)):
        vmax = np.where(np.isfinite(vmax), vmax, 10.0)
    on_task = task_members(family, kin, request.task)
    w, q0 = task_exogenous(family, kin, request.task, K, request.Ts, on_task)
    gravity_ff = np.zeros(model_file.n)
    if robot is not None and request.gravity_compensation and request.family != "compact":
        # eq. 16's feed-forward is added to v on the rigid arm; the eq. 19 arm is counterbalanced
        t = np.arange(0, request.task.samples(request.Ts) + 1, 8) * request.Ts
        qd, _ = request.task.joint_reference(kin, t)
        g = np.array([robot.gravity(q) for q in qd]) / robot.actuators.input_gain
        gravity_ff = request.gravity_compensation * np.abs(g).max(axis=0)
    noise = _default_noise() if request.noise_rms is None else float(request.noise_rms)
    ev = Evaluator(family, sf, K, request.U, request.variant, vmax, request.max_sensitivity,
                   request.noise_gain_max, noise, request.noise_peak_factor, w, on_task, q0, gravity_ff)
    return ev, kin, robot


def _criteria(ev: Evaluator, request: DesignRequest) -> dict[str, Any]:
    return {
        "stability": "spectral radius of the sampled closed loop < 1 for every member",
        "max_sensitivity": request.max_sensitivity,
        "max_sensitivity_meaning": (f"|S_ii| and sigma_max(S) <= {request.max_sensitivity:g} at the plant input: "
                                    f"modulus margin {1 / request.max_sensitivity:.2f}, gain margin >= "
                                    f"{20 * np.log10(request.max_sensitivity / (request.max_sensitivity - 1)):.1f} dB, "
                                    f"phase margin >= "
                                    f"{np.degrees(2 * np.arcsin(0.5 / request.max_sensitivity)):.1f} deg"),
        "noise_gain_max": request.noise_gain_max,
        "noise_rms_rad": ev.noise_rms,
        "noise_peak_factor": request.noise_peak_factor,
        "vmax_V": ev.vmax.tolist(),
        "input_bound": "max|v| on one turn of the task + noise_peak_factor x noise-driven rms + eq. 16 gravity "
                       "feed-forward <= vmax",
    }


def _bisect(ev: Evaluator, T: np.ndarray, i: int, good: float, bad: float, trace: list,
            passes, **kw: bool) -> tuple[float, float]:
    """Geometric bisection of ``T_i`` between a passing and a failing value, to ``REL_TOL``."""
    while bad / good > 1 + REL_TOL:
        mid = np.sqrt(good * bad)
        cand = T.copy()
        cand[i] = mid
        e = ev.evaluate(cand, **kw)
        ok = passes(e)
        trace.append((cand.tolist(), ok))
        good, bad = (mid, bad) if ok else (good, mid)
    return good, bad


def _hints(e: Evaluation) -> str:
    """What to do about failures that no ``T`` removes."""
    text = " ".join(m for fs in e.failures for m in fs)
    hints = []
    if "unstable" in text or "margin" in text:
        hints.append("the inner velocity loop itself (K of eq. 20 at this Ts and delay) has too little margin: "
                     "lower Ts, remove the delay, use --variant dob, or relax --max-sensitivity")
    if "noise" in text:
        hints.append("the differenced sensor noise alone exceeds the bound: a finer sensor or --noise-gain")
    if "input" in text:
        hints.append("the task and the noise-driven input alone exceed --vmax: raise it or slow the task")
    return "; ".join(hints) + "."


def _search(ev: Evaluator, lo: float, hi: float,
            trace: list) -> tuple[np.ndarray, list[str | None], Evaluation, dict[str, Any] | None]:
    """``--T auto`` (the module docstring).

    Phase 1, per joint (two sweeps): scan and bisect ``T_i`` on joint ``i``'s own criteria
    (its loop-at-a-time margin ``|S_ii|``, noise and input) and the loop's stability;
    criterion 4 (the task run, which grows with ``T``) is checked where that ends and
    bisected on when it fails. Phase 2, all joints at once:
    if ``sigma_max(S)`` (or anything else) fails at the phase-1 result, every joint is
    pulled back along ``T = T_lo^(1-b) T1^b`` to the largest ``b`` that passes everything,
    so the coupling's cost is shared instead of falling on whichever joint came last.
    """
    n = ev.n
    T = np.full(n, lo)
    first = ev.evaluate(T, full=True)
    trace.append((T.tolist(), first.ok))
    if not first.ok:
        reasons = "; ".join(f"joint {i + 1}: {m}" for i, fs in enumerate(first.failures) for m in fs)
        raise UnsafeDesign(f"no safe f(s): even T = {lo:g} 1/s on every joint fails ({reasons}). "
                           + _hints(first))
    binding: list[str | None] = [None] * n
    per = dict(mimo=False)
    for sweep in range(2):
        for i in range(n):
            # joint i's own criteria and the loop's stability; what raising T_i does to the other
            # joints is settled in phase 2, so the joints' order does not decide who gets the room
            def passes(e: Evaluation, i: int = i) -> bool:
                return not e.failures[i] and e.spectral_radius < 1.0

            checked = good = T[i]          # passes, criteria 1-4
            bad = None
            t = good
            while t < hi:
                t = min(t * SCAN_FACTOR, hi)
                cand = T.copy()
                cand[i] = t
                e = ev.evaluate(cand, task=False, **per)
                trace.append((cand.tolist(), passes(e)))
                if not passes(e):
                    bad = t
                    break
                good = t
            if bad is not None:
                good, bad = _bisect(ev, T, i, good, bad, trace, passes, task=False, **per)
            cand = T.copy()
            cand[i] = good
            e = ev.evaluate(cand, **per)
            trace.append((cand.tolist(), passes(e)))
            if not passes(e):
                good, bad = _bisect(ev, T, i, checked, good, trace, passes, **per)
            T[i] = good
            if bad is None:
                binding[i] = f"none below the search cap T = {hi:g} 1/s"
                continue
            cand = T.copy()
            cand[i] = bad
            e = ev.evaluate(cand, full=True, **per)
            own = list(e.failures[i]) or [m for fs in e.failures for m in fs if m.startswith("unstable")]
            binding[i] = f"at T = {bad:.4g}: " + "; ".join(own)
    final = ev.evaluate(T, full=True)
    trace.append((T.tolist(), final.ok))
    if not final.ok:
        T1, T0 = T.copy(), np.full(n, lo)
        path = lambda b: T0 ** (1 - b) * T1 ** b  # noqa: E731
        good, bad = 0.0, 1.0
        # scan down from the phase-1 point, then bisect (b in [0, 1], T_lo passes)
        b = 1.0
        while True:
            b = max(b - 0.05, 0.0)
            e = ev.evaluate(path(b))
            trace.append((path(b).tolist(), e.ok))
            if e.ok or b == 0.0:
                good = b
                break
            bad = b
        while bad - good > 1e-3:
            mid = 0.5 * (good + bad)
            e = ev.evaluate(path(mid))
            trace.append((path(mid).tolist(), e.ok))
            good, bad = (mid, bad) if e.ok else (good, mid)
        reason = "; ".join(f"joint {j + 1}: {m}" for j, fs in enumerate(ev.evaluate(path(bad), full=True).failures)
                           for m in fs)
        T = path(good)
        pullback = {"b": good, "path": "T = T_lo^(1 - b) T_phase1^b", "T_phase1": T1.tolist(),
                    "reason": f"at b = {bad:.4f}: {reason}"}
        final = ev.evaluate(T, full=True)
        return T, binding, final, pullback
    return T, binding, final, None


def synthesize(model_file: Any, request: DesignRequest, progress: bool = False) -> Design:
    """Design (``T = "auto"``) or check (manual ``T``) the MFCS controller on ``model_file``.

    Args:
        model_file: an ``ident.model_file.ModelFile``.
        request: the design request.
        progress: print the search's progress to stderr.

    Raises:
        UnsafeDesign: the manual ``T`` fails the certificate (and ``force`` is off), or no
            ``T`` is safe.
        ConfigError: a bad request or model.
    """
    t0 = time.perf_counter()
    ev, kin, robot = build_evaluator(model_file, request)
    n = model_file.n
    criteria = _criteria(ev, request)
    trace: list = []
    warnings: list[str] = []
    if not model_file.urdf:
        warnings.append(f"model.json names no URDF: the paper's kinematics (l2 = {kin.l2} m, l3 = {kin.l3} m) "
                        "are assumed for the task and eq. 22")
    forced = False
    pullback = None
    if request.variant == "none":
        T = np.zeros(n)
        final = ev.evaluate(T, full=True)
        binding: list[str | None] = ["variant none has no f(s)"] * n
    elif isinstance(request.T, str):
        T, binding, final, pullback = _search(ev, *request.T_range, trace)
        for i, b in enumerate(binding):
            if b and b.startswith("none below"):
                warnings.append(f"{model_file.joint_names[i]}: T capped at {T[i]:g} 1/s (search range); "
                                "no constraint binds below it")
    else:
        T_req = np.atleast_1d(np.asarray(request.T, float))
        if T_req.size not in (1, n):
            raise ConfigError(f"--T {request.T}: give one value for every joint or {n} values (one per joint)")
        T = np.broadcast_to(T_req, (n,)).copy()
        final = ev.evaluate(T, full=True)
        binding = [None] * n
        if not final.ok:
            reasons = [f"{model_file.joint_names[i]}: {m}" for i, fs in enumerate(final.failures) for m in fs]
            if not request.force:
                hint = ""
                try:
                    T_auto, _, _, _ = _search(ev, *request.T_range, [])
                    hint = f" The largest safe T (auto) is {np.round(T_auto, 3).tolist()} 1/s."
                except UnsafeDesign as exc:
                    hint = f" No T is safe here: {exc}"
                raise UnsafeDesign(f"T = {T.tolist()} 1/s is refused by the certificate: " + "; ".join(reasons)
                                   + "." + hint + " Choose a smaller T, or pass --force to accept it anyway.")
            forced = True
            warnings.append("FORCED: the certificate REFUSES this T; the controller is written because of "
                            "--force. Reasons: " + "; ".join(reasons))
    cont = certify_continuous(ev.family, request.variant, ev.K, np.maximum(T, 0.0), request.U,
                              frequency_grid_continuous(request.freq_points))
    if final.ok and not cont.stable:
        warnings.append("the continuous-time linear loop is unstable for some member, though the sampled one "
                        "is not: check the model")
    method = (f"phase 1 per joint: geometric scan x{SCAN_FACTOR:g} from T_lo, bisection to {100 * REL_TOL:g} %, two "
              "sweeps; phase 2: joint pull-back" if isinstance(request.T, str) else "manual")
    search = {"evaluations": ev.calls, "seconds": time.perf_counter() - t0, "trace": trace, "pullback": pullback,
              "omega_discrete": ev.sampled.omega, "method": method}
    return Design(request, model_file.joint_names, ev.K, T, ev.vmax, kin, final, cont, final.ok, forced, binding,
                  search, ev.family.to_dict(), criteria, warnings, ev)


def evaluate_T(model_file: Any, request: DesignRequest, T: np.ndarray) -> Evaluation:
    """Criteria 1-4 at one ``T`` (n,) without a search (for scans and tests)."""
    ev, _, _ = build_evaluator(model_file, replace(request, T=list(np.atleast_1d(T))))
    return ev.evaluate(np.broadcast_to(np.asarray(T, float), (model_file.n,)).copy(), full=True)
