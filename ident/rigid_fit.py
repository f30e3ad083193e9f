"""Fit of the rigid-body model: base parameters by least squares, then a physically
consistent full parameter set by CasADi/IPOPT.

1. The equations of every log go through the regressor of :mod:`ident.regressor`
   (inertial, armature, viscous, Coulomb, optional offset) reduced to the base columns
   (:mod:`ident.base_parameters`) and into one R factor per (log, joint)
   (:mod:`ident.least_squares`): memory does not grow with the log.
2. Each (log, joint) block is weighted by ``1 / sigma`` of its own residual (a first
   unweighted fit), then weighted least squares gives the base parameters ``beta`` and
   their covariance.
3. The physically consistent estimate: per body the 10 log-Cholesky parameters ``phi``
   (Rucker & Wensing 2022; every ``phi`` gives a positive definite pseudo-inertia), and
   armature, viscous and Coulomb friction bounded at zero, minimising::

       || R [K theta(phi); -1] ||^2 / rows  +  lambda sum_i ((theta_i - theta_cad_i) / s_i)^2

   The data term is the weighted least-squares cost (through the R factor, so the NLP's
   size is independent of the data); the small regulariser pulls the directions the data
   cannot see toward the URDF's CAD values. IPOPT starts from the CAD inertials (always
   consistent) and the least-squares friction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from errors import ConfigError
from ident.base_parameters import BaseParameters, base_parameters
from ident.conditioning import ChunkedEquations, Equations, pieces
from ident.least_squares import LeastSquaresFit, RFactor, combine, gaussian_factor, solve
from ident.regressor import RegressorLayout, parameter_vector, regressor_chunks, regressor_layout
from robot.model import RobotModel


@dataclass(frozen=True)
class RigidFit:
    """Result of the rigid-body identification.

    Attributes:
        layout: the full regressor's columns.
        base: the base-parameter map.
        ls: weighted least squares of the base parameters (``x``, ``cov``, ``condition``).
        theta: (p,) the physically consistent full parameter set (layout order).
        theta_cad: (p,) the URDF's own parameters (the prior).
        consistent_cost: weighted cost of ``theta`` over that of the least squares (>= 1).
        ipopt: IPOPT's status and iteration count.
        weights: per (log, joint) ``1 / sigma`` used.
        unidentifiable: base parameters the data do not determine (names), if any.
    """

    layout: RegressorLayout
    base: BaseParameters
    ls: LeastSquaresFit
    theta: np.ndarray
    theta_cad: np.ndarray
    consistent_cost: float
    ipopt: dict[str, Any]
    weights: np.ndarray
    unidentifiable: tuple[str, ...] = field(default_factory=tuple)

    @property
    def beta(self) -> np.ndarray:
        """(r,) least-squares base parameters."""
        return self.ls.x

    @property
    def beta_consistent(self) -> np.ndarray:
        """(r,) base parameters of the physically consistent set."""
        return self.base.of(self.theta)


def torque_of(eq: Equations, input_gain: np.ndarray) -> np.ndarray:
    """(M, n) N m from the equations' input (``D u``; ``D = 1`` for torque logs)."""
    return eq.u * input_gain


def rigid_factors(robot: RobotModel, layout: RegressorLayout, base: BaseParameters,
                  eq: "Equations | ChunkedEquations", input_gain: np.ndarray, progress=None) -> list[RFactor]:
    """One R factor per joint of the base regressor on one log's equations (a long log's
    piece by piece)."""
    n = robot.n
    factors = [RFactor(base.r) for _ in range(n)]
    for piece in pieces(eq):
        tau = torque_of(piece, input_gain)
        for sl, Y in regressor_chunks(robot, layout, piece.q, piece.dq, piece.ddq):
            Yb = Y[..., base.independent]
            for i in range(n):
                m = piece.mask[sl, i]
                factors[i].add(Yb[m, i, :], tau[sl][m, i])
            if progress is not None:
                progress(sl.stop - sl.start)
    return factors


def _weights(per_log: list[list[RFactor]], r: int) -> tuple[list[tuple[RFactor, float]], np.ndarray]:
    """``1 / sigma`` per (log, joint) from an unweighted first fit."""
    flat = [f for fs in per_log for f in fs]
    first = solve(combine([(f, 1.0) for f in flat]))
    weights = np.zeros((len(per_log), len(per_log[0])))
    pairs = []
    for a, fs in enumerate(per_log):
        for i, f in enumerate(fs):
            if f.rows == 0:
                continue
            s2 = f.rss(first.x) / max(f.rows - r / len(flat), 1.0)
            weights[a, i] = 1.0 / np.sqrt(max(s2, 1e-300))
            pairs.append((f, weights[a, i]))
    return pairs, weights


def _scales(theta_cad: np.ndarray, layout: RegressorLayout, theta_start: np.ndarray | None = None) -> np.ndarray:
    """Typical size of each parameter, for the regulariser (no units left in the penalty).

    Actuator parameters take the larger of their CAD value and the data's estimate
    ``theta_start``: a URDF without friction (zero) must not make friction's scale tiny,
    or the regulariser pulls a well-determined friction toward zero (by several percent on
    the UR5, whose URDF has none)."""
    s = np.empty(layout.p)
    inertial = theta_cad[layout.blocks["inertial"]].reshape(-1, 10)
    for b, body in enumerate(inertial):
        m = max(body[0], 0.1)
        s[10 * b:10 * b + 10] = [m] + [m * 0.1] * 3 + [m * 0.01] * 6
    for kind in ("armature", "viscous", "coulomb", "offset"):
        sl = layout.blocks.get(kind)
        if sl is not None:
            s[sl] = np.maximum(np.abs(theta_cad[sl]), 1e-2)
            if theta_start is not None:
                s[sl] = np.maximum(s[sl], np.abs(theta_start[sl]))
    return s


def _unidentifiable(base: BaseParameters, ls: LeastSquaresFit) -> tuple[str, ...]:
    """Names of the base parameters whose std exceeds their value."""
    rel = ls.std / np.maximum(np.abs(ls.x), 1e-12)
    return tuple(base.names[i] for i in np.nonzero(rel > 1.0)[0] if ls.std[i] > 1e-6)


def physically_consistent(total: RFactor, base: BaseParameters, layout: RegressorLayout, theta_cad: np.ndarray,
                          theta_start: np.ndarray, regularisation: float = 1e-6) -> tuple[np.ndarray, dict]:
    """IPOPT over log-Cholesky inertials and bounded actuator parameters (see module doc)."""
    from ident.inertial_parameters import dynamic_to_log_cholesky, log_cholesky_to_dynamic_casadi

    nb = layout.n_bodies
    inertial = layout.blocks["inertial"]
    rest = slice(inertial.stop, layout.p)
    n_rest = layout.p - inertial.stop
    phi = ca.SX.sym("phi", 10 * nb)
    act = ca.SX.sym("act", n_rest)
    theta = ca.vertcat(*[log_cholesky_to_dynamic_casadi(phi[10 * b:10 * b + 10]) for b in range(nb)], act)
    beta = ca.mtimes(ca.DM(base.K), theta)
    rows = max(total.rows, 1)
    data = ca.sumsqr(ca.mtimes(ca.DM(total.R), ca.vertcat(beta, -1))) / rows
    scale = _scales(theta_cad, layout, theta_start)
    prior = ca.sumsqr((theta - ca.DM(theta_cad)) / ca.DM(scale))
    # A body the data push to the boundary of the consistent set (a rod without inertia
    # about its axis) sends a log-diagonal entry d_i to -inf; a tiny pull on d_i keeps it a
    # valid, strictly consistent (exportable) body without moving the data fit.
    logdiag = ca.vertcat(*[phi[10 * b + 1:10 * b + 4] for b in range(nb)])
    f = data + regularisation * prior + 1e-6 * ca.sumsqr(logdiag) / max(nb, 1)
    lbx = np.concatenate([np.full(10 * nb, -np.inf), np.zeros(n_rest)])
    if "offset" in layout.blocks:
        off = layout.blocks["offset"]
        lbx[10 * nb + off.start - inertial.stop:10 * nb + off.stop - inertial.stop] = -np.inf
    x0 = np.concatenate([np.concatenate([dynamic_to_log_cholesky(_safe_body(theta_cad[10 * b:10 * b + 10]))
                                         for b in range(nb)]),
                         np.maximum(theta_start[rest], 0.0)])
    solver = ca.nlpsol("consistent", "ipopt", {"x": ca.vertcat(phi, act), "f": f},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.max_iter": 300, "ipopt.tol": 1e-9,
                        # flat (unidentifiable) directions converge slowly in log coordinates
                        # while the cost is settled long before: stop when it stops changing
                        "ipopt.acceptable_tol": 1.0, "ipopt.acceptable_obj_change_tol": 1e-9,
                        "ipopt.acceptable_iter": 10})
    sol = solver(x0=x0, lbx=lbx, ubx=np.full(lbx.size, np.inf))
    stats = solver.stats()
    theta_fn = ca.Function("theta", [ca.vertcat(phi, act)], [theta])
    value = np.asarray(theta_fn(sol["x"])).ravel()
    status = stats.get("return_status")
    return value, {"status": status, "iterations": stats.get("iter_count"),
                   "success": status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")}


def _safe_body(pi: np.ndarray) -> np.ndarray:
    """A strictly consistent stand-in for a CAD body that is not (zero mass, a point)."""
    from ident.inertial_parameters import is_physically_consistent

    if is_physically_consistent(pi, tol=1e-12):
        return pi
    m = max(pi[0], 1e-3)
    return np.array([m, 0, 0, 0, 1e-4 * m, 0, 1e-4 * m, 0, 0, 1e-4 * m])


def fit_rigid(robot: RobotModel, equations: list[Equations], input_gain: np.ndarray, *, offset: bool = False,
              consistent: bool = True, regularisation: float = 1e-6, progress=None) -> RigidFit:
    """Identify the rigid-body model of ``robot`` from equations of one or several logs.

    Args:
        robot: the arm, its URDF parameters the CAD prior.
        equations: conditioned logs (:func:`ident.conditioning.condition`, or
            :func:`ident.conditioning.condition_long` for logs of any length).
        input_gain: (n,) ``D`` turning the logs' input into torque (ones for torque logs).
        offset: add a constant torque offset per joint.
        consistent: run the physically consistent IPOPT stage (else ``theta`` is the
            least-squares base solution lifted onto the CAD values).
        progress: callable(samples_done) for a progress bar.

    Raises:
        ConfigError: the data do not determine the base parameters (the message names the
            combinations the motion does not excite).
    """
    layout = regressor_layout(robot, armature=True, friction=True, offset=offset)
    base = base_parameters(robot, layout)
    per_log = [rigid_factors(robot, layout, base, eq, input_gain, progress) for eq in equations]
    if sum(f.rows for fs in per_log for f in fs) <= base.r:
        raise ConfigError(f"only {sum(f.rows for fs in per_log for f in fs)} usable equations for "
                          f"{base.r} base parameters: record a longer or faster log")
    try:
        pairs, weights = _weights(per_log, base.r)
        total = combine(pairs)
        ls = solve(total)
    except np.linalg.LinAlgError as exc:
        flat = combine([(f, 1.0) for fs in per_log for f in fs])
        s, V = np.linalg.svd(flat.R[:base.r, :base.r])[1:]
        weak = [base.names[int(np.argmax(np.abs(V[k])))] for k in np.nonzero(s < 1e-9 * s[0])[0]]
        raise ConfigError("the logs do not excite every base parameter; unidentifiable combinations: "
                          + "; ".join(weak) + ". Record a richer motion (pipeline.py excite)") from exc
    theta_cad = parameter_vector(robot, layout)
    # the least-squares solution lifted to a full set: CAD values moved along the base map
    lifted = base.lift(ls.x, theta_cad)
    unident = _unidentifiable(base, ls)
    ls_cost = total.rss(ls.x) / max(total.rows, 1)
    if not consistent:
        return RigidFit(layout, base, ls, lifted, theta_cad, 1.0, {"status": "skipped"}, weights, unident)
    theta, info = physically_consistent(total, base, layout, theta_cad, lifted, regularisation)
    cost = total.rss(base.of(theta)) / max(total.rows, 1)
    return RigidFit(layout, base, ls, theta, theta_cad, float(cost / max(ls_cost, 1e-300)), info, weights, unident)


def refit_from_estimate(fit: RigidFit, beta: np.ndarray, cov: np.ndarray, rows: int, *, consistent: bool = True,
                        regularisation: float = 1e-6, information: np.ndarray | None = None) -> RigidFit:
    """``fit`` with its base-parameter estimate replaced by ``beta`` (covariance ``cov``),
    found another way (output error), and the physically consistent stage run on it.

    The consistent set minimises the Mahalanobis distance to ``beta`` under ``cov`` (the
    same IPOPT problem as for least squares, through :func:`ident.least_squares.gaussian_factor`).

    Args:
        fit: the least-squares fit (layout, base map, CAD prior, weights).
        beta: (r,) base parameters; cov: (r, r) their covariance.
        rows: measurements behind the estimate.
        information: (r, r) the inverse of ``cov`` if known (better than inverting an
            ill-conditioned ``cov``: a third-party arm's spans 20 decades).
    """
    r = fit.base.r
    beta = np.asarray(beta, float)
    cov = np.asarray(cov, float)
    dof = max(rows - r, 1)
    info = np.linalg.pinv(cov) if information is None else np.asarray(information, float)
    total = gaussian_factor(beta, info, rows, float(dof))
    lam = np.linalg.eigvalsh(0.5 * (info + info.T))
    condition = float(np.sqrt(lam[-1] / lam[0])) if lam[0] > 0 else np.inf
    ls = LeastSquaresFit(beta.copy(), cov, float(dof), int(rows), condition)
    lifted = fit.base.lift(beta, fit.theta_cad)
    unident = _unidentifiable(fit.base, ls)
    if not consistent:
        return RigidFit(fit.layout, fit.base, ls, lifted, fit.theta_cad, 1.0, {"status": "skipped"}, fit.weights,
                        unident)
    theta, info_ipopt = physically_consistent(total, fit.base, fit.layout, fit.theta_cad, lifted, regularisation)
    cost = total.rss(fit.base.of(theta)) / max(total.rss(beta), 1e-300)
    return RigidFit(fit.layout, fit.base, ls, theta, fit.theta_cad, float(cost), info_ipopt, fit.weights, unident)


def robot_with(robot: RobotModel, layout: RegressorLayout, theta: np.ndarray) -> RobotModel:
    """A copy of ``robot`` carrying the full parameter set ``theta`` (layout order)."""
    import pinocchio as pin

    from robot.actuators import Actuators

    out = robot.copy()
    inertial = theta[layout.blocks["inertial"]]
    for j in range(1, out.model.njoints):
        out.model.inertias[j] = pin.Inertia.FromDynamicParameters(inertial[10 * (j - 1):10 * j])
    act = robot.actuators
    get = lambda kind, default: theta[layout.blocks[kind]] if kind in layout.blocks else default  # noqa: E731
    actuators = Actuators(act.joint_names, get("armature", act.armature).copy(), get("viscous", act.viscous).copy(),
                          get("coulomb", act.coulomb).copy(), act.input_gain.copy(), act.input_limit.copy(),
                          act.input_kind)
    return out.with_actuators(actuators)
