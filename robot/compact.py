"""The compact model of eq. 19: per-joint inertia, viscous, Coulomb and configuration terms.

Eq. 19 (voltage units, our reading in ``PAPER_NOTES.md`` section 2)::

    A ddq + B dq + c(q) + C sgn(dq) = v,   c_i(q) = sum_k w_ik phi_ik(q)

with ``A, B, C`` diagonal and ``phi_ik`` expressions of the joint angles such as
``sin(q2)``. The expressions are plain text (``sin(q2)``, ``cos(q2 + q3)``, ``q1*q2``), so a
user extends the model in ``model.json`` without code. The same class is the paper's plant
in the simulator, what identification fits, and the nominal model ``K`` of eq. 20.
"""

from __future__ import annotations

import ast
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from errors import ConfigError

_FUNCS = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "abs": np.abs,
          "sqrt": np.sqrt, "tanh": np.tanh, "sign": np.sign}
_BINOPS = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide,
           ast.Pow: np.power}


def _check(node: ast.AST, n: int, text: str) -> None:
    """Allow only numbers, ``q1..qn``, the functions above and arithmetic."""
    if isinstance(node, ast.Expression):
        return _check(node.body, n, text)
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
        return None
    if isinstance(node, ast.Name):
        if node.id.startswith("q") and node.id[1:].isdigit() and 1 <= int(node.id[1:]) <= n:
            return None
        raise ConfigError(f"expression {text!r}: unknown name {node.id!r} (use q1..q{n})")
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        _check(node.left, n, text)
        return _check(node.right, n, text)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        return _check(node.operand, n, text)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCS \
            and len(node.args) == 1 and not node.keywords:
        return _check(node.args[0], n, text)
    raise ConfigError(f"expression {text!r}: only numbers, q1..q{n}, + - * / **, and "
                      f"{sorted(_FUNCS)} are allowed")


class _ToColumns(ast.NodeTransformer):
    """Rewrite ``qk`` as ``q[..., k-1]`` so one expression serves (n,) and (N, n) inputs."""

    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in _FUNCS:
            return node
        index = ast.Tuple([ast.Constant(Ellipsis), ast.Constant(int(node.id[1:]) - 1)], ast.Load())
        return ast.Subscript(ast.Name("q", ast.Load()), index, ast.Load())


@functools.lru_cache(maxsize=1024)
def compile_expression(text: str, n: int):
    """``text`` checked and compiled: a function of q (n,) or (N, n) returning () or (N,)."""
    tree = ast.parse(text, mode="eval")
    _check(tree, n, text)
    code = compile(ast.fix_missing_locations(_ToColumns().visit(tree)), f"<expression {text}>", "eval")
    env = {"__builtins__": {}, **_FUNCS}

    def f(q: np.ndarray) -> np.ndarray:
        return eval(code, env, {"q": q})  # noqa: S307 (the tree was checked above)

    return f


@dataclass(frozen=True)
class ConfigTerm:
    """One configuration term ``weight * expr(q)`` acting on ``joint`` (0-based)."""

    joint: int
    expr: str
    weight: float = 0.0

    def function(self, n: int):
        """The checked, compiled ``expr``: q (N, n) -> (N,)."""
        return compile_expression(self.expr, n)


def evaluate_expressions(exprs: list[str], q: np.ndarray) -> np.ndarray:
    """Evaluate basis expressions on samples.

    Args:
        exprs: (m,) texts in ``q1..qn``.
        q: (N, n) or (n,) rad.

    Returns:
        (N, m) or (m,) values.
    """
    q = np.asarray(q, float)
    single = q.ndim == 1
    q2 = q[None, :] if single else q
    out = np.empty((q2.shape[0], len(exprs)))
    for k, text in enumerate(exprs):
        out[:, k] = compile_expression(text, q2.shape[1])(q2)
    return out[0] if single else out


@dataclass(frozen=True)
class CompactModel:
    """Eq. 19: ``A ddq + B dq + c(q) + C sgn(dq) = u`` per joint, in input units.

    Attributes:
        joint_names: (n,).
        inertia: (n,) ``A``, input units s^2/rad (V s^2/rad for the paper's arm).
        viscous: (n,) ``B``, input units s/rad; the nominal ``K`` of eq. 20 is this.
        coulomb: (n,) ``C``, input units.
        terms: configuration terms ``c_i(q) = sum w phi(q)``.
        input_kind: ``"voltage"`` or ``"torque"``.
        std: optional standard deviations, same keys as :meth:`to_dict` values.
    """

    joint_names: tuple[str, ...]
    inertia: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    terms: tuple[ConfigTerm, ...] = ()
    input_kind: str = "voltage"
    std: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.joint_names)

    def __post_init__(self) -> None:
        for term in self.terms:
            if not 0 <= term.joint < self.n:
                raise ConfigError(f"configuration term {term.expr!r} acts on joint {term.joint + 1}, "
                                  f"but the model has {self.n} joints")
            term.function(self.n)

    def config_torque(self, q: np.ndarray) -> np.ndarray:
        """``c(q)``: (n,) for q (n,), or (N, n) for q (N, n), input units."""
        q = np.asarray(q, float)
        out = np.zeros(q.shape)
        for term in self.terms:
            out[..., term.joint] += term.weight * term.function(self.n)(q)
        return out

    def input_for(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """Eq. 19's left-hand side: the input that produces ``(q, dq, ddq)``; shapes (N, n) or (n,)."""
        return self.inertia * ddq + self.viscous * dq + self.config_torque(q) + self.coulomb * np.sign(dq)

    def to_dict(self) -> dict[str, Any]:
        """The ``compact`` section of ``model.json``."""
        return {
            "equation": "A ddq + B dq + c(q) + C sgn(dq) = u  (eq. 19)",
            "input_kind": self.input_kind,
            "joint_names": list(self.joint_names),
            "inertia": [float(x) for x in self.inertia],
            "viscous": [float(x) for x in self.viscous],
            "coulomb": [float(x) for x in self.coulomb],
            "terms": [{"joint": self.joint_names[t.joint], "expr": t.expr, "weight": float(t.weight)}
                      for t in self.terms],
            "std": self.std,
        }

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> "CompactModel":
        """Read the ``compact`` section of ``model.json`` (see :meth:`to_dict`)."""
        try:
            names = tuple(doc["joint_names"])
            terms = tuple(ConfigTerm(names.index(t["joint"]), str(t["expr"]), float(t.get("weight", 0.0)))
                          for t in doc.get("terms", []))
            return cls(names, np.array(doc["inertia"], float), np.array(doc["viscous"], float),
                       np.array(doc["coulomb"], float), terms, doc.get("input_kind", "voltage"),
                       dict(doc.get("std", {})))
        except (KeyError, ValueError, TypeError) as exc:
            raise ConfigError(f"compact model: missing or bad field ({exc!r})") from exc


# -- the same c(q) as a scalar function, for simulators that call it every step --------------
_MATH: dict[str, Any] = {"sin": math.sin, "cos": math.cos, "tan": math.tan, "exp": math.exp, "sqrt": math.sqrt,
                         "tanh": math.tanh, "abs": abs, "sign": lambda x: float((x > 0) - (x < 0))}


class _ScalarNames(ast.NodeTransformer):
    """``qk`` -> ``q[k-1]`` on a Python list: scalar math is ~10x faster than numpy on (3,) arrays."""

    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in _MATH:
            return node
        return ast.Subscript(ast.Name("q", ast.Load()), ast.Constant(int(node.id[1:]) - 1), ast.Load())


def compile_config_torque(model: "CompactModel") -> Callable[[np.ndarray], np.ndarray]:
    """``c(q)`` of eq. 19 as one scalar function: q (n,) rad -> (n,) V, equal to
    ``model.config_torque`` (the expressions were checked when the model was built; a value
    the scalar form cannot take, such as ``sqrt`` of a negative number, falls back to it)."""
    sums = [[] for _ in range(model.n)]
    for term in model.terms:
        tree = _ScalarNames().visit(ast.parse(term.expr, mode="eval"))
        sums[term.joint].append(f"({term.weight!r}) * ({ast.unparse(ast.fix_missing_locations(tree))})")
    body = ", ".join(" + ".join(s) if s else "0.0" for s in sums)
    env: dict[str, Any] = {"__builtins__": {}, "float": float, **_MATH}
    fast = eval(f"lambda q: [{body}]", env)  # noqa: S307 - built from checked expressions only

    def config_torque(q: np.ndarray) -> np.ndarray:
        if np.ndim(q) != 1:
            return model.config_torque(q)
        try:
            return np.array(fast(q.tolist()), float)
        except (ValueError, TypeError, ZeroDivisionError, OverflowError):
            return model.config_torque(q)

    return config_torque


def paper_eq19(joint_names: tuple[str, ...] = ("joint1", "joint2", "joint3"),
               joint3_inertia: float = 0.2) -> CompactModel:
    """The paper's identified model, eq. 19, as this project reads it (PAPER_NOTES 2 and 5).

    The printed joint-3 inertia is 0; ``joint3_inertia`` (default 0.2, PAPER_NOTES section 5)
    replaces it so the joint is second order.
    """
    return CompactModel(
        joint_names,
        inertia=np.array([3.0, 2.5, joint3_inertia]),
        viscous=np.array([15.5, 15.5, 20.0]),
        coulomb=np.array([0.2, 0.08, 0.35]),
        terms=(ConfigTerm(0, "sin(q2)", -0.03), ConfigTerm(0, "sin(q3)", -0.35),
               ConfigTerm(1, "sin(q3)", -0.15)),
        input_kind="voltage",
    )


#: The nominal model of eq. 20: ``K dq = v``.
PAPER_EQ20_K = np.array([15.5, 15.0, 20.0])
