"""``controller.json``: what ``synthesize`` writes and ``track`` (and the C runtime) reads.

Layout (DESIGN.md, "Contracts between the steps")::

    {
      "schema": "controller/1",
      "joint_names": [...], "input_kind": "voltage",
      "model":   {"path": ..., "sha256": ..., "schema": "model/1"}       the model.json it came from
      "nominal": {"K": [...], "Go": "diag(1/(K_i s))", "units": "V s/rad"}            eq. 20
      "filter":  {"f": "T_i/(s + T_i)", "T": [...], "units": "1/s", "choice": "auto"|"manual",
                  "binding": {joint: text}}                                          eq. 21
      "outer_loop": {"equation": eq. 22, "U": -0.8, "task": {...}, "kinematics": {...}, "u_max": [...]}
      "sampling": {"Ts": 0.016, "hold": "zero-order", "delay_samples": 0, "velocity": ...}
      "inner_loop": {"variant": "paper", "equations": [...],
                     "difference_equation": {"form": ..., "method": ..., "joints": {joint: {"a", "b_u", "b_q"}}},
                     "dob_pole": [...] (dob only)}
      "limits": {"v_max": [...], "anti_windup": "clamp", "rule": ..., "fault": ...}
      "certificate": {"verdict", "forced", "reasons", "criteria", "discrete", "continuous",
                      "family", "binding"}
      "warnings": [...],
      "created": {"by": "synthesize", "request": {...}, "search": {...}}
    }
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.signal as sig

from atomic_io import read_json, write_text_atomic
from control.design import Design
from control.discrete import discrete_controller
from control.runtime import MFCSController, MFCSParams, TaskParams
from control.tracking import ArmKinematics, CircleTask
from errors import ConfigError

CONTROLLER_SCHEMA = "controller/1"

INNER_EQUATIONS = {
    "paper": ["w_k = (th_k - th_k-1) / Ts", "e_k = u_k - K w_k", "I_k = I_k-1 + Ts e_k", "v_k = e_k + T I_k"],
    "exact": ["w_k = (th_k - th_k-1) / Ts", "e_k = u_k - K w_k", "I_k = I_k-1 + Ts e_k", "v_k = u_k + T I_k"],
    "dob": ["w_k = (th_k - th_k-1) / Ts", "dhat_k = a dhat_k-1 + (1 - a)(K w_k - v_applied)",
            "v_k = u_k - dhat_k", "a = exp(-T Ts); v_applied = v_k-1 (v_k-2 with the delay)"],
    "none": ["v_k = u_k"],
}


def difference_equation(variant: str, K: float, T: float, Ts: float, delay_samples: int = 0) -> dict[str, list[float]]:
    """One joint's inner loop as ``sum a_j v_k-j = sum b_u,j u_k-j + sum b_q,j th_k-j``.

    Computed from the loop's state-space form (``control.discrete``) by ``scipy.signal.ss2tf``
    and normalised to ``a_0 = 1``; for ``paper``: ``a = [1, -1, 0]``,
    ``b_u = [1 + T Ts, -1, 0]``, ``b_q = -K/Ts [1 + T Ts, -(2 + T Ts), 1]``, i.e.
    ``v_k - v_k-1 = (1 + T Ts) e_k - e_k-1``.
    """
    c = discrete_controller(variant, np.array([K]), np.array([T]), Ts, delay_samples)
    if c.m == 0:
        return {"a": [1.0], "b_u": [1.0], "b_q": [0.0]}
    B = np.hstack([c.Bu, c.Bq])
    D = np.hstack([c.Du, c.Dq])
    num_u, den = sig.ss2tf(c.Ac, B, c.Cc, D, input=0)
    num_q, _ = sig.ss2tf(c.Ac, B, c.Cc, D, input=1)
    num_u, num_q = num_u[0], num_q[0]
    # drop the common factor z^j (trailing zeros of every polynomial): states that only delay
    while den.size > 1 and abs(den[-1]) < 1e-14 and abs(num_u[-1]) < 1e-12 and abs(num_q[-1]) < 1e-9:
        den, num_u, num_q = den[:-1], num_u[:-1], num_q[:-1]
    clean = lambda p: [float(x) if abs(x) > 1e-12 * max(1.0, np.abs(p).max()) else 0.0 for x in p]  # noqa: E731
    return {"a": clean(den / den[0]), "b_u": clean(num_u / den[0]), "b_q": clean(num_q / den[0])}


def controller_document(design: Design, model_path: str | Path | None, model_sha256: str | None) -> dict[str, Any]:
    """The controller.json document of a design."""
    req = design.request
    names = list(design.joint_names)
    n = len(names)
    T = design.T
    inner: dict[str, Any] = {
        "variant": req.variant,
        "equations": INNER_EQUATIONS[req.variant],
        "difference_equation": {
            "form": "sum_j a_j v_(k-j) = sum_j b_u,j u_(k-j) + sum_j b_q,j th_(k-j)  (linear part; "
                    "saturation and anti-windup act on top)",
            "method": "eq. 23 (PAPER_NOTES 5): integral by I_k = I_k-1 + Ts e_k (backward Euler), velocity by the "
                      "backward difference of the sampled angles; dob: ZOH-exact first-order filter",
            "Ts": req.Ts,
            "units": {"v": "V", "u": "V", "th": "rad"},
            "joints": {names[i]: difference_equation(req.variant, float(design.K[i]), float(T[i]), req.Ts,
                                                     req.delay_samples) for i in range(n)},
        },
    }
    if req.variant == "dob":
        inner["dob_pole"] = np.exp(-T * req.Ts).tolist()
    cert = design.certificate()
    search = {k: v for k, v in design.search.items() if k not in ("omega_discrete", "trace")}
    search["trace_length"] = len(design.search.get("trace", []))
    request = {k: v for k, v in asdict(req).items() if k != "task"}
    request["T"] = req.T if isinstance(req.T, str) else np.atleast_1d(np.asarray(req.T, float)).tolist()
    return {
        "schema": CONTROLLER_SCHEMA,
        "joint_names": names,
        "input_kind": "voltage",
        "model": {"path": None if model_path is None else str(model_path), "sha256": model_sha256,
                  "schema": "model/1"},
        "nominal": {"K": design.K.tolist(), "Go": "diag(1/(K_i s))", "equation": "K thd = u (eq. 20)",
                    "units": "V s/rad"},
        "filter": {"f": "T_i/(s + T_i) (eq. 21)", "F": "1/(1 - f) = (s + T)/s", "T": T.tolist(), "units": "1/s",
                   "choice": "auto" if isinstance(req.T, str) else "manual",
                   "binding": dict(zip(names, design.binding)), "pullback": design.search.get("pullback")},
        "outer_loop": {"equation": "u = [J K^-1]^-1 (U phi - Q), phi = x(th) - x_d(t), Q = -xdot_d(t) (eq. 22)",
                       "U": req.U, "units": {"U": "1/s", "u": "V"},
                       "task": req.task.to_dict(), "kinematics": design.kinematics.to_dict(),
                       "u_max": design.vmax.tolist(),
                       "singular_det_min": 1e-4},
        "sampling": {"Ts": req.Ts, "units": "s", "hold": "zero-order", "delay_samples": req.delay_samples,
                     "velocity": "thd_k = (th_k - th_k-1) / Ts from the sampled angles"},
        "inner_loop": inner,
        "limits": {"v_max": design.vmax.tolist(), "units": "V", "anti_windup": req.anti_windup,
                   "rule": "clamp: I_k = I_k-1 while |v| > v_max and sign(e_k) = sign(v) (conditional "
                           "integration); dob: the observer uses the clipped v it applied",
                   "fault": "a non-finite input or result holds the last safe output and latches a fault flag"},
        "certificate": cert,
        "warnings": list(design.warnings),
        "created": {"by": "synthesize", "request": request, "search": search},
    }


def write_controller_file(design: Design, path: str | Path, model_path: str | Path | None = None,
                          model_sha256: str | None = None, overwrite: bool = False) -> Path:
    """Write controller.json atomically (refusing to replace a file unless ``overwrite``)."""
    doc = controller_document(design, model_path, model_sha256)
    return write_text_atomic(path, json.dumps(doc, indent=2, default=_json_default) + "\n", overwrite)


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.bool_):
        return bool(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


@dataclass(frozen=True)
class ControllerFile:
    """controller.json, read back: the runtime's parameters and the certificate."""

    doc: dict[str, Any]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.doc["joint_names"])

    @property
    def accepted(self) -> bool:
        return self.doc["certificate"]["verdict"] == "accepted"

    def mfcs_params(self) -> MFCSParams:
        d = self.doc
        return MFCSParams(np.asarray(d["nominal"]["K"], float), np.asarray(d["filter"]["T"], float),
                          float(d["sampling"]["Ts"]), np.asarray(d["limits"]["v_max"], float),
                          d["inner_loop"]["variant"], d["limits"]["anti_windup"], int(d["sampling"]["delay_samples"]))

    def task_params(self) -> TaskParams:
        o = self.doc["outer_loop"]
        return TaskParams(ArmKinematics.from_dict(o["kinematics"]), CircleTask.from_dict(o["task"]),
                          np.asarray(self.doc["nominal"]["K"], float), float(o["U"]), np.asarray(o["u_max"], float),
                          float(o.get("singular_det_min", 1e-4)))

    def controller(self) -> MFCSController:
        """The eq. 22 + eq. 23 controller on the task (``sim.loop`` protocol)."""
        return MFCSController(self.mfcs_params(), self.task_params())


def read_controller_file(path: str | Path) -> ControllerFile:
    """Read and check controller.json.

    Raises:
        ConfigError: missing, unreadable, wrong schema, or missing fields.
    """
    path = Path(path)
    return controller_from_document(read_json(path, "controller file", "write one with `pipeline.py synthesize`"),
                                    str(path))


def controller_from_document(doc: Any, where: str) -> ControllerFile:
    """Check a controller.json document (already parsed) and wrap it; ``where`` names it in errors."""
    if not isinstance(doc, dict) or doc.get("schema") != CONTROLLER_SCHEMA:
        found = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise ConfigError(f"{where}: 'schema' must be {CONTROLLER_SCHEMA!r}, found {found!r}")
    cf = ControllerFile(doc)
    try:
        cf.mfcs_params()
        cf.task_params()
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: missing or bad field ({exc!r})") from exc
    return cf
