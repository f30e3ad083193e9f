"""The joint log: the one in-memory form of every log the pipeline reads or writes.

A log is the contract between the simulator (or a robot) and identification, and between
``track`` and ``review``. Its columns, in every file format:

==============  ======  ==============================================================
column          unit    meaning
==============  ======  ==============================================================
``t``           s       sample time, strictly increasing
``q1..qn``      rad     joint angles (prismatic joints: m), URDF actuated-joint order
``dq1..dqn``    rad/s   joint velocities (optional: potentiometer logs have none)
``tau1..taun``  N m     input torque, or
``v1..vn``      V       input voltage (the paper's arm); the two never appear together
extra columns   any     references and task-space columns of tracking runs (``x_ref``...)
==============  ======  ==============================================================

The input in row ``k`` is the one *held* over ``[t_k, t_{k+1})`` (zero-order hold, what a
sampled controller applies); ``metadata["input_hold"] == "zoh"`` says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

InputKind = Literal["torque", "voltage"]
INPUT_PREFIX: dict[str, str] = {"torque": "tau", "voltage": "v"}
INPUT_UNIT: dict[str, str] = {"torque": "N m", "voltage": "V"}


@dataclass(frozen=True)
class JointLog:
    """A joint log: samples of angles, optional velocities, the input and extras.

    Attributes:
        t: (N,) s, strictly increasing.
        q: (N, n) rad, columns in ``joint_names`` order.
        joint_names: (n,) names of the actuated joints, as in the URDF.
        input: (N, n) N m or V (see ``input_kind``), or None for a log without input.
        input_kind: ``"torque"`` or ``"voltage"``; None when ``input`` is None.
        dq: (N, n) rad/s, or None.
        extra: named (N,) columns (references, task-space positions, ...).
        metadata: JSON-serialisable facts about the log (units, sample period, source,
            the simulator's true parameters, ``input_hold``).
    """

    t: np.ndarray
    q: np.ndarray
    joint_names: tuple[str, ...]
    input: np.ndarray | None = None
    input_kind: InputKind | None = None
    dq: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    def column_names(self) -> list[str]:
        """The flat column names, in file order."""
        n = self.n_joints
        cols = ["t"] + [f"q{i + 1}" for i in range(n)]
        if self.dq is not None:
            cols += [f"dq{i + 1}" for i in range(n)]
        if self.input is not None:
            prefix = INPUT_PREFIX[self.input_kind]
            cols += [f"{prefix}{i + 1}" for i in range(n)]
        cols += list(self.extra)
        return cols

    def columns(self) -> dict[str, np.ndarray]:
        """The log as flat named columns (each (N,)), in file order."""
        out: dict[str, np.ndarray] = {"t": self.t}
        for i in range(self.n_joints):
            out[f"q{i + 1}"] = self.q[:, i]
        if self.dq is not None:
            for i in range(self.n_joints):
                out[f"dq{i + 1}"] = self.dq[:, i]
        if self.input is not None:
            prefix = INPUT_PREFIX[self.input_kind]
            for i in range(self.n_joints):
                out[f"{prefix}{i + 1}"] = self.input[:, i]
        out.update(self.extra)
        return out

    def units(self) -> dict[str, str]:
        """Unit of every column (extras take theirs from ``metadata["units"]``)."""
        units = {"t": "s"}
        n = self.n_joints
        units.update({f"q{i + 1}": "rad" for i in range(n)})
        if self.dq is not None:
            units.update({f"dq{i + 1}": "rad/s" for i in range(n)})
        if self.input is not None:
            prefix = INPUT_PREFIX[self.input_kind]
            units.update({f"{prefix}{i + 1}": INPUT_UNIT[self.input_kind] for i in range(n)})
        given = self.metadata.get("units", {})
        units.update({k: given.get(k, "") for k in self.extra})
        return units
