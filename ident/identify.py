"""``identify``: joint logs -> the compact eq. 19 model and the rigid-body model -> model.json.

The library call behind ``python pipeline.py identify``::

    from ident.identify import IdentifyRequest, identify
    result = identify(IdentifyRequest(logs=("excitation.parquet",), urdf="urdf/dd_arm.urdf",
                                      validate="held_out.parquet"))
    result.model_file.compact.viscous        # the nominal K of eq. 20
    result.validation.verdict                # "pass" or "fail", with result.validation.reasons
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from errors import ConfigError
from ident.compact_fit import CompactFit, default_terms_path, fit_compact, read_terms
from ident.conditioning import ChunkedEquations, Conditioning, Equations, condition, condition_long
from ident.log import JointLog
from ident.log_files import read_log
from ident.model_file import ModelFile
from ident.regressor import RegressorLayout, regressor
from ident.rigid_fit import RigidFit, fit_rigid, robot_with
from ident.validation import Validation, validate
from robot.model import RobotModel, load_robot


@dataclass(frozen=True)
class IdentifyRequest:
    """What to identify (the flags of ``pipeline.py identify``).

    Attributes:
        logs: log files (any format of :mod:`ident.log_files`).
        urdf: the arm's URDF (its inertials are the CAD prior; its actuator file gives ``D``).
        validate: a held-out log to score on (else the training data, flagged).
        input_kind: what the logs' input is when they do not say (``torque``/``voltage``).
        terms: configuration-terms file of the compact model (default: ``<urdf>.compact.json``
            beside the URDF if it exists, else none).
        conditioning: filtering, velocity source, hold, stiction threshold.
        offset: identify a constant torque offset per joint.
        consistent: run the physically consistent stage (IPOPT).
        method: ``auto`` (default: output error for slow angle-only logs, see
            :func:`choose_method`), ``least-squares``, or ``output-error`` (the least-squares
            estimate refined by simulating the model over the logged inputs,
            :mod:`ident.output_error`).
        friction_model: output error's Coulomb friction: ``auto``, ``smooth`` or ``scheduled``
            (:func:`ident.output_error.choose_friction` says what ``auto`` picks).
    """

    logs: tuple[str, ...]
    urdf: str
    validate: str | None = None
    input_kind: str | None = None
    terms: str | None = None
    conditioning: Conditioning = field(default_factory=Conditioning)
    offset: bool = False
    consistent: bool = True
    method: str = "auto"
    friction_model: str = "auto"


#: s; at or above this sample period, logs without a velocity column go to output error
OUTPUT_ERROR_PERIOD = 4e-3
METHODS = ("auto", "least-squares", "output-error")


def std_ratio(std: np.ndarray, std_reference: np.ndarray) -> float:
    """Median over the base parameters of ``std / std_reference`` (< 1: the first is better
    determined); ``auto`` keeps a scheduled output-error fit only below 1."""
    ref = np.asarray(std_reference, float)
    return float(np.median(np.asarray(std, float) / np.maximum(ref, 1e-12 * max(float(ref.max()), 1e-300))))


def choose_method(logs: list[JointLog], requested: str = "auto") -> tuple[str, str]:
    """``(method, reason)``: what ``auto`` picks for these logs.

    Output error (no differentiation of the angles, the hold and sticking handled exactly)
    is several times more accurate than inverse-dynamics least squares on slow, angle-only
    logs (``benchmarks/bench_output_error.py``); on fast logs, or with a measured velocity,
    least squares is as accurate and far cheaper, so it stays the choice there.
    """
    if requested != "auto":
        return requested, "requested"
    from ident.conditioning import sample_period

    periods = [sample_period(log, log.metadata.get("path", "log")) for log in logs]
    angle_only = all(log.dq is None for log in logs)
    held = all(log.metadata.get("input_hold", "zoh") == "zoh" for log in logs)
    if angle_only and held and min(periods) >= OUTPUT_ERROR_PERIOD:
        return "output-error", (f"angle-only logs sampled every {1e3 * min(periods):.3g} ms or slower "
                                f"(>= {1e3 * OUTPUT_ERROR_PERIOD:g} ms)")
    why = "a velocity column" if not angle_only else ("an input not held (zoh)" if not held else
                                                      f"a sample period of {1e3 * min(periods):.3g} ms")
    return "least-squares", f"logs with {why}: least squares is as accurate and faster"


@dataclass(frozen=True)
class IdentificationResult:
    """Everything ``identify`` found (``model_file`` is what ``model.json`` holds)."""

    model_file: ModelFile
    robot: RobotModel
    identified: RobotModel
    compact: CompactFit
    rigid: RigidFit
    validation: Validation
    train: list[Equations | ChunkedEquations]
    check: Equations
    truth: dict[str, Any] | None


def log_input_gain(robot: RobotModel, log: JointLog, source: str) -> np.ndarray:
    """``D`` that turns this log's input into torque."""
    kind = log.input_kind
    if kind == "torque":
        return np.ones(robot.n)
    if robot.actuators.input_kind != "voltage":
        raise ConfigError(f"{source}: the log's input is voltage but {robot.name} has no voltage-to-torque "
                          f"constants (add {robot.name}.actuators.json with input_gain beside the URDF)")
    return robot.actuators.input_gain


def _load(path: str, robot: RobotModel, input_kind: str | None) -> JointLog:
    log = read_log(path, robot.joint_names, input_kind=input_kind)
    if log.input is None:
        raise ConfigError(f"{path}: the log has no input column (tau1.. or v1..)")
    return log


def inertia_rel_std(fit: RigidFit, robot: RobotModel, samples: int = 20, seed: int = 0) -> float:
    """Median relative 1-sigma uncertainty of the diagonal of ``Jo + M(q)`` (propagated from
    the base parameters' covariance, on random configurations)."""
    rng = np.random.default_rng(seed)
    n = robot.n
    lo, hi = np.maximum(robot.lower_limits, -np.pi), np.minimum(robot.upper_limits, np.pi)
    rel = []
    for q in rng.uniform(lo, hi, size=(samples, n)):
        # column j of M: regressor at (q, 0, e_j) minus at (q, 0, 0), in base coordinates
        Y = regressor(robot, fit.layout, np.tile(q, (n + 1, 1)), np.zeros((n + 1, n)),
                      np.vstack([np.eye(n), np.zeros((1, n))]))[..., fit.base.independent]
        for j in range(n):
            row = Y[j, j] - Y[n, j]
            value = row @ fit.beta
            rel.append(np.sqrt(row @ fit.ls.cov @ row) / max(abs(value), 1e-12))
    return float(np.median(rel))


def true_parameters(layout: RegressorLayout, truth: dict[str, Any], n: int) -> np.ndarray:
    """(p,) a simulator's true parameters (the log's ``metadata["truth"]``) in ``layout``'s
    order: inertial, then the armature, viscous and Coulomb blocks it has, and a zero offset."""
    return np.concatenate([np.asarray(truth["inertial_parameters"], float)]
                          + [np.asarray(truth[k], float) for k in ("armature", "viscous", "coulomb")
                             if k in layout.blocks]
                          + ([np.zeros(n)] if "offset" in layout.blocks else []))


def truth_comparison(fit: RigidFit, robot: RobotModel, identified: RobotModel, truth: dict[str, Any],
                     samples: int = 50, seed: int = 1, start: RigidFit | None = None) -> dict[str, Any]:
    """Errors against a simulator's true parameters (the log's ``metadata["truth"]``).

    ``fit`` is the final estimate; ``start`` the least-squares one it was refined from (if
    another method refined it), reported beside it as ``*_ls``."""
    if "inertial_parameters" not in truth:
        return {}
    true_robot = robot.copy()
    import pinocchio as pin

    params = np.asarray(truth["inertial_parameters"], float)
    for j in range(1, true_robot.model.njoints):
        true_robot.model.inertias[j] = pin.Inertia.FromDynamicParameters(params[10 * (j - 1):10 * j])
    layout = fit.layout
    theta_true = true_parameters(layout, truth, robot.n)
    beta_true = fit.base.of(theta_true)
    significant = np.abs(beta_true) > 1e-4

    def rel(beta):
        return np.abs(beta - beta_true)[significant] / np.abs(beta_true[significant])

    true_robot = true_robot.with_actuators(replace(true_robot.actuators, armature=np.asarray(truth["armature"])))
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(robot.lower_limits, -np.pi), np.minimum(robot.upper_limits, np.pi)
    m_err, g_err = [], []
    for q in rng.uniform(lo, hi, size=(samples, robot.n)):
        Mt, Mi = true_robot.mass_matrix(q), identified.mass_matrix(q)
        m_err.append(np.linalg.norm(Mi - Mt) / np.linalg.norm(Mt))
        gt, gi = true_robot.gravity(q), identified.gravity(q)
        g_err.append(np.linalg.norm(gi - gt) / max(np.linalg.norm(gt), 1e-3))
    friction, friction_abs = {}, {}
    for kind in ("viscous", "coulomb"):
        sl = layout.blocks[kind]
        err = np.abs(fit.theta[sl] - theta_true[sl])
        friction_abs[kind] = err.tolist()
        # relative where there is a friction to be relative to (a URDF without any: None)
        friction[kind] = [float(e / abs(t)) if t != 0 else None for e, t in zip(err, theta_true[sl])]
    ls = start if start is not None else fit
    return {
        "base_median_rel_error": float(np.median(rel(fit.beta))),
        "base_median_rel_error_ls": float(np.median(rel(ls.beta))),
        "base_median_rel_error_consistent": float(np.median(rel(fit.beta_consistent))),
        "base_max_rel_error": float(np.max(rel(fit.beta))),
        "base_max_rel_error_ls": float(np.max(rel(ls.beta))),
        "base_parameters_compared": int(significant.sum()),
        "friction_rel_error": friction,
        "friction_abs_error": friction_abs,
        "mass_matrix_median_rel_error": float(np.median(m_err)),
        "gravity_median_rel_error": float(np.median(g_err)),
        "note": "relative errors over base parameters whose true value exceeds 1e-4 in magnitude",
    }


def identify(request: IdentifyRequest, progress: Callable[[str, int, int], None] | None = None) -> IdentificationResult:
    """Run the identification (see the module docstring); ``progress(stage, done, total)``."""
    if not request.logs:
        raise ConfigError("identify needs at least one log")
    if request.method not in METHODS:
        raise ConfigError(f"unknown method {request.method!r}; available: {', '.join(METHODS)}")
    from ident.output_error import FRICTION_MODELS

    if request.friction_model not in ("auto",) + FRICTION_MODELS:
        raise ConfigError(f"unknown friction model {request.friction_model!r}; available: auto, "
                          f"{', '.join(FRICTION_MODELS)}")
    robot = load_robot(request.urdf)
    logs = [_load(p, robot, request.input_kind) for p in request.logs]
    kinds = {log.input_kind for log in logs}
    if len(kinds) > 1:
        raise ConfigError(f"the logs mix input kinds {sorted(kinds)}; identify torque and voltage logs separately")
    gains = [log_input_gain(robot, log, p) for log, p in zip(logs, request.logs)]
    # a long log is conditioned piece by piece as the fits read it: no copies of it in memory
    train = [condition_long(log, request.conditioning, p) for log, p in zip(logs, request.logs)]
    check_log = _load(request.validate, robot, request.input_kind) if request.validate else None
    if check_log is not None and check_log.input_kind not in kinds:
        raise ConfigError(f"{request.validate}: validation log input is {check_log.input_kind}, the training "
                          f"logs' is {kinds.pop()}")
    check = condition(check_log, request.conditioning, request.validate) if check_log is not None else \
        (train[0].first() if isinstance(train[0], ChunkedEquations) else train[0])

    terms_path = request.terms or (str(default_terms_path(robot.urdf_path))
                                   if default_terms_path(robot.urdf_path).is_file() else None)
    terms = read_terms(terms_path, robot.joint_names) if terms_path else {}
    input_kind = logs[0].input_kind
    compact = fit_compact(train, terms, robot.joint_names, input_kind)

    total = sum(log.n_samples for log in logs)
    done = [0]

    def step(k: int) -> None:
        done[0] += k
        if progress:
            progress("regressor", done[0], total)

    method, method_reason = choose_method(logs, request.method)
    # The compact form is a reduced model of a rigid arm: simulated open loop, its reduction
    # error accumulates and output error trades it into the parameters (on the paper's arm
    # at 16 ms its nominal K comes out 4.5 % high against least squares' 0.3 %), so auto
    # refines only the rigid-body form; an explicit output-error request refines both.
    compact_method = "output-error" if request.method == "output-error" else "least-squares"
    rigid = fit_rigid(robot, train, gains[0], offset=request.offset,
                      consistent=request.consistent and method == "least-squares", progress=step)
    rigid_ls = rigid
    output_error: dict[str, Any] = {}
    if method == "output-error":
        # starts from the least-squares estimates and replaces them: base parameters and
        # their covariance, then the same physically consistent stage (validation scores it)
        from ident.output_error import StiffModelError, identify_output_error

        def oe_progress(form: str) -> Callable[[str, int, int], None] | None:
            if progress is None:
                return None
            return lambda stage, done, total: progress(f"output error, {form}", done, total) \
                if stage == "batch" else None

        try:
            oe_rigid = identify_output_error(robot, logs, rigid, form="rigid", input_gain=gains[0],
                                             friction=request.friction_model, progress=oe_progress("rigid"))
        except StiffModelError as exc:
            if request.method != "auto":
                raise
            method, method_reason = "least-squares", f"output error refused: {exc}"
        else:
            ratio = std_ratio(oe_rigid.std, rigid_ls.ls.std)
            if request.method == "auto" and not oe_rigid.ipopt["success"]:
                method, method_reason = "least-squares", (
                    f"output error did not converge (IPOPT: {oe_rigid.ipopt['status']} after "
                    f"{oe_rigid.ipopt['iterations']} iterations)")
            elif request.method == "auto" and oe_rigid.friction == "scheduled" and ratio >= 1.0:
                # the scheduled friction cuts the reversals out; where they carry the
                # Coulomb terms (the paper's arm) that can lose more than it gains (the
                # smooth one is the benchmarked case, kept: on a noise-free log the two std
                # are both model error and say nothing of the methods)
                method, method_reason = "least-squares", (
                    f"output error ({oe_rigid.friction} friction) determines the base parameters less well than "
                    f"least squares here (median std ratio {ratio:.2f})")
        if method == "least-squares" and request.consistent:
            # the fit above skipped its consistent stage for output error
            rigid = rigid_ls = fit_rigid(robot, train, gains[0], offset=request.offset, consistent=True)
    if method == "output-error":
        from ident.rigid_fit import refit_from_estimate

        rigid = refit_from_estimate(rigid, oe_rigid.values, oe_rigid.cov, oe_rigid.measurements,
                                    consistent=request.consistent, information=oe_rigid.information)
        output_error = {"rigid": {**oe_rigid.to_dict(), "std_ratio_to_least_squares": ratio}}
        if compact_method == "output-error":
            oe_compact = identify_output_error(robot, logs, compact, form="compact",
                                               friction=request.friction_model, progress=oe_progress("compact"))
            compact = replace(compact, model=oe_compact.compact)
            output_error["compact"] = oe_compact.to_dict()
    identified = robot_with(robot, rigid.layout, rigid.theta)

    from ident.inertial_parameters import consistency_report

    violations = consistency_report(rigid.theta[rigid.layout.blocks["inertial"]], robot.body_names())
    act_ok = all(np.all(rigid.theta[rigid.layout.blocks[k]] >= -1e-12) for k in ("armature", "viscous", "coulomb"))
    consistent = not violations.violations and act_ok
    val = validate(robot, rigid.layout, rigid.theta, compact.model, check, gains[0], rigid.base.names,
                   rigid.beta, rigid.ls.std, rigid.ls.condition, consistent, held_out=check_log is not None)

    truth_meta = logs[0].metadata.get("truth")
    truth = truth_comparison(rigid, robot, identified, truth_meta, start=rigid_ls) if truth_meta and truth_meta.get("plant") == "urdf" \
        and truth_meta.get("joint_names") == list(robot.joint_names) else None
    std = identified.actuators
    lay = rigid.layout
    rigid_section = {
        "standard": {
            "inertial_parameters": rigid.theta[lay.blocks["inertial"]].tolist(),
            "order": "pinocchio: m, m cx, m cy, m cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz per body (joint frame)",
            "body_names": robot.body_names(),
            "armature": std.armature.tolist(), "viscous": std.viscous.tolist(), "coulomb": std.coulomb.tolist(),
            "offset": (rigid.theta[lay.blocks["offset"]].tolist() if "offset" in lay.blocks else [0.0] * robot.n),
            "input_gain": robot.actuators.input_gain.tolist(), "input_limit": robot.actuators.input_limit.tolist(),
        },
        "base_parameters": {"names": list(rigid.base.names), "values": rigid.beta.tolist(),
                            "std": rigid.ls.std.tolist(), "consistent_values": rigid.beta_consistent.tolist()},
        "physically_consistent": consistent,
        "consistent_cost_ratio": rigid.consistent_cost,
        "ipopt": rigid.ipopt,
        "condition_number": rigid.ls.condition,
        "inertia_rel_std": inertia_rel_std(rigid, robot),
        "log_weights": rigid.weights.tolist(),
        "unidentifiable": list(rigid.unidentifiable),
    }
    val_dict = val.to_dict()
    if truth:
        val_dict["truth"] = truth
    model_file = ModelFile(
        input_kind=input_kind, joint_names=robot.joint_names, compact=compact.model,
        nominal_K=np.maximum(compact.model.viscous, 1e-9), urdf=str(robot.urdf_path), rigid_body=rigid_section,
        validation=val_dict,
        source={"method": method, "method_requested": request.method, "method_reason": method_reason,
                "compact_method": compact_method, "logs": list(request.logs), "validate": request.validate,
                "urdf": str(robot.urdf_path), "terms": terms_path,
                "conditioning": {**request.conditioning.to_dict(),
                                 "cutoff_used_hz": [eq.cutoff_hz for eq in train],
                                 "velocity_source": [eq.velocity_source for eq in train]},
                "equations": [int(eq.n_equations) for eq in train], "output_error": output_error})
    return IdentificationResult(model_file, robot, identified, compact, rigid, val, train, check, truth)
