"""Fit of the compact eq. 19 model, joint by joint, solved with CasADi.

Joint ``i``'s equations (PAPER_NOTES section 2)::

    A_i ddq_i + B_i dq_i + C_i sgn(dq_i) + sum_k w_ik phi_ik(q) = u_i

are linear in ``x_i = [A_i, B_i, C_i, w_i1, ...]``. Rows are accumulated into an R factor per
log (so memory does not grow with the log), logs are weighted by their residual noise,
and the bounded least squares ``A, B, C >= 0`` is solved by CasADi's ``qrqp``. The
standard deviations are those of the unconstrained least squares at the same data.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from atomic_io import read_json
from errors import ConfigError
from ident.conditioning import ChunkedEquations, Equations, pieces
from ident.least_squares import RFactor, combine, solve
from robot.compact import CompactModel, ConfigTerm, evaluate_expressions


def read_terms(path: str | Path, joint_names: tuple[str, ...]) -> dict[str, list[str]]:
    """Read a configuration-terms file: ``{"terms": {"joint1": ["sin(q2)", ...], ...}}``."""
    doc = read_json(path, "configuration terms")
    terms = doc.get("terms", doc)
    unknown = sorted(set(terms) - set(joint_names))
    if unknown:
        raise ConfigError(f"{path}: joints {unknown} are not the robot's {list(joint_names)}")
    out = {j: [str(e) for e in terms.get(j, [])] for j in joint_names}
    for j, exprs in out.items():
        evaluate_expressions(exprs, np.zeros(len(joint_names)))  # checks the expressions now
    return out


def default_terms_path(urdf: str | Path) -> Path:
    """``arm.urdf`` -> ``arm.compact.json``: the robot's default configuration terms."""
    p = Path(urdf)
    return p.with_name(p.name.removesuffix(".urdf") + ".compact.json")


@dataclass(frozen=True)
class CompactFit:
    """The fitted model and how well the data determined it.

    Attributes:
        model: the compact model with ``std`` filled in.
        rms_residual: (n,) input units, per joint.
        condition: (n,) condition numbers of each joint's equations.
        rows: (n,) equations used per joint.
    """

    model: CompactModel
    rms_residual: np.ndarray
    condition: np.ndarray
    rows: np.ndarray


def _columns(eq: Equations, i: int, exprs: list[str]) -> np.ndarray:
    base = np.column_stack([eq.ddq[:, i], eq.dq[:, i], np.sign(eq.dq[:, i])])
    if exprs:
        base = np.column_stack([base, evaluate_expressions(exprs, eq.q)])
    return base


def compact_factors(eq: "Equations | ChunkedEquations", terms: dict[str, list[str]],
                    joint_names: tuple[str, ...]) -> list[RFactor]:
    """One R factor per joint for one log's equations (a long log's piece by piece)."""
    out = [RFactor(3 + len(terms.get(name, []))) for name in joint_names]
    for piece in pieces(eq):
        for i, name in enumerate(joint_names):
            m = piece.mask[:, i]
            out[i].add(_columns(piece, i, terms.get(name, []))[m], piece.u[m, i])
    return out


def _bounded_lsq(R: np.ndarray, lower: np.ndarray) -> np.ndarray:
    p = lower.size
    x = ca.SX.sym("x", p)
    f = ca.sumsqr(ca.mtimes(ca.DM(R), ca.vertcat(x, -1)))
    solver = ca.qpsol("compact", "qrqp", {"x": x, "f": f},
                      {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False})
    sol = solver(lbx=ca.DM(lower), ubx=ca.DM.inf(p))
    return np.asarray(sol["x"]).ravel()


def fit_compact(equations: list[Equations], terms: dict[str, list[str]], joint_names: tuple[str, ...],
                input_kind: str) -> CompactFit:
    """Fit eq. 19 to the equations of one or several logs (weighted by their noise).

    Raises:
        ConfigError: a joint without enough moving samples.
    """
    n = len(joint_names)
    per_log = [compact_factors(eq, terms, joint_names) for eq in equations]
    inertia, viscous, coulomb = np.zeros(n), np.zeros(n), np.zeros(n)
    std = {"inertia": [0.0] * n, "viscous": [0.0] * n, "coulomb": [0.0] * n, "terms": []}
    all_terms: list[ConfigTerm] = []
    rms, cond, rows = np.zeros(n), np.zeros(n), np.zeros(n, dtype=int)
    for i, name in enumerate(joint_names):
        exprs = terms.get(name, [])
        p = 3 + len(exprs)
        factors = [fs[i] for fs in per_log]
        if sum(f.rows for f in factors) <= 2 * p:
            raise ConfigError(f"joint {name!r}: only {sum(f.rows for f in factors)} moving samples; the log does "
                              f"not move this joint enough to identify its {p} compact parameters")
        # weight each log by 1 / its own residual std (a first unweighted fit per log)
        first = solve(combine([(f, 1.0) for f in factors]))
        weights = []
        for f in factors:
            s2 = f.rss(first.x) / max(f.rows - p, 1) if f.rows else 1.0
            weights.append((f, 1.0 / np.sqrt(max(s2, 1e-300))))
        total = combine(weights)
        fit = solve(total)
        lower = np.concatenate([[0.0, 0.0, 0.0], np.full(len(exprs), -np.inf)])
        x = _bounded_lsq(total.R, lower)
        inertia[i], viscous[i], coulomb[i] = x[:3]
        std["inertia"][i], std["viscous"][i], std["coulomb"][i] = (float(s) for s in fit.std[:3])
        for k, e in enumerate(exprs):
            all_terms.append(ConfigTerm(i, e, float(x[3 + k])))
            std["terms"].append({"joint": name, "expr": e, "std": float(fit.std[3 + k])})
        rss = sum(f.rss(x) for f in factors)
        rows[i] = sum(f.rows for f in factors)
        rms[i] = np.sqrt(rss / rows[i])
        cond[i] = fit.condition
    model = CompactModel(joint_names, inertia, viscous, coulomb, tuple(all_terms), input_kind, std)
    return CompactFit(model, rms, cond, rows)


def predict_compact(model: CompactModel, eq: Equations) -> np.ndarray:
    """(M, n) input predicted by eq. 19 on the equations' states."""
    return model.input_for(eq.q, eq.dq, eq.ddq)
