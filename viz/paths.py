"""The tool paths of a log: where the tool should have gone, where it went, and the error.

Where each path comes from (first rule that applies):

==========  ============================================================================
path        source
==========  ============================================================================
actual      the log's ``x, y, z`` columns (m, world frame), else forward kinematics of
            the logged angles ``q`` at the review frame
desired     the log's ``x_ref, y_ref, z_ref`` columns (m, world frame), else forward
            kinematics of ``q_ref1..q_refn`` (rad, the simulator writes them), else none
==========  ============================================================================

A triple counts only when all three columns are there; an incomplete one (``x_ref, y_ref``
without ``z_ref``) is reported in :attr:`ToolPaths.notes` and the next rule is used. When the
log's ``x, y, z`` disagree with the forward kinematics of ``q`` by more than 1 mm, a note
says so (the wrong ``--frame``, or another URDF). The error is ``|actual - desired|`` (m) per
sample.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from errors import LogError
from ident.log import JointLog
from robot.model import RobotModel

ACTUAL_COLUMNS: tuple[str, str, str] = ("x", "y", "z")
DESIRED_COLUMNS: tuple[str, str, str] = ("x_ref", "y_ref", "z_ref")
#: m; log task-space columns farther than this from FK of q get a note.
FK_MISMATCH_TOLERANCE = 1e-3
_UNNAMED = re.compile(r"^q[1-9]\d*$")


@dataclass(frozen=True)
class ToolPaths:
    """The actual and desired tool paths of one log, sample by sample.

    Attributes:
        t: (N,) s, the log's times.
        actual: (N, 3) m, world frame.
        desired: (N, 3) m, world frame, or None when the log has no reference.
        frame: the model frame the FK paths are of.
        actual_source, desired_source: where each came from (for the legend and the report).
        notes: what the reader should know (incomplete columns, FK mismatch, ...).
    """

    t: np.ndarray
    actual: np.ndarray
    desired: np.ndarray | None
    frame: str
    actual_source: str
    desired_source: str | None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def error(self) -> np.ndarray | None:
        """(N,) m, ``|actual - desired|``, or None without a desired path."""
        if self.desired is None:
            return None
        return np.linalg.norm(self.actual - self.desired, axis=1)

    def peaks(self, count: int = 3, min_separation: float | None = None, floor: float = 0.5) -> list[int]:
        """Sample indices of up to ``count`` separated error peaks, largest first.

        Args:
            count: most peaks returned.
            min_separation: s between two peaks (default a tenth of the log's duration).
            floor: only peaks of at least ``floor`` times the largest error.
        """
        e = self.error
        if e is None or not np.any(e > 0):
            return []
        return error_peaks(self.t, e, count, min_separation, floor)

    def to_dict(self) -> dict[str, Any]:
        """Summary: sources, frame, rms and max error (m) and when it is largest (s)."""
        out: dict[str, Any] = {"frame": self.frame, "actual_source": self.actual_source,
                               "desired_source": self.desired_source, "notes": list(self.notes)}
        e = self.error
        if e is not None:
            k = int(np.argmax(e))
            out.update(error_rms=float(np.sqrt(np.mean(e ** 2))), error_max=float(e[k]), t_error_max=float(self.t[k]))
        return out


def error_peaks(t: np.ndarray, error: np.ndarray, count: int = 3, min_separation: float | None = None,
                floor: float = 0.5) -> list[int]:
    """Indices of up to ``count`` largest values of ``error`` at least ``min_separation`` s apart.

    Args:
        t: (N,) s.
        error: (N,) any unit, >= 0.
        count: most peaks.
        min_separation: s (default: a tenth of ``t``'s span).
        floor: drop peaks below ``floor * error.max()``.
    """
    e = np.asarray(error, float).copy()
    t = np.asarray(t, float)
    if e.size == 0:
        return []
    sep = 0.1 * float(t[-1] - t[0]) if min_separation is None else float(min_separation)
    top = float(e.max())
    out: list[int] = []
    while len(out) < count:
        k = int(np.argmax(e))
        if not np.isfinite(e[k]) or e[k] < floor * top or e[k] < 0:
            break
        out.append(k)
        e[np.abs(t - t[k]) <= sep] = -np.inf
    return out


# ---------------------------------------------------------------------------------------
def _map_joints(names: Sequence[str], robot: RobotModel, source: str, notes: list[str]) -> list[int]:
    """Model indices of the log's joints (by name; unnamed ``q1..qn`` in URDF order)."""
    model_names = list(robot.joint_names)
    unknown = [x for x in names if x not in model_names]
    if unknown and all(_UNNAMED.match(x) for x in names) and len(names) == len(model_names):
        notes.append(f"the log names no joints ({names[0]}..{names[-1]}): taken in the URDF's order {model_names}")
        return list(range(len(model_names)))
    if unknown:
        where = robot.urdf_path or robot.name
        raise LogError(
            f"{source}: joints {unknown} of the log are not in the URDF {where} (its joints: {model_names}); "
            "review the log with the URDF it was recorded on (--urdf PATH)")
    missing = [x for x in model_names if x not in names]
    if missing:
        notes.append(f"joints {missing} are not in the log: held at the model's home posture")
    return [model_names.index(x) for x in names]


def joint_configurations(log: JointLog, robot: RobotModel, source: str = "log",
                         notes: list[str] | None = None, columns: np.ndarray | None = None) -> np.ndarray:
    """(N, n_model) rad: the log's angles in the model's joint order.

    Args:
        log: the joint log.
        robot: the model to show it on.
        source: the log's name, for messages.
        notes: list that receives remarks (joints filled from ``robot.home``).
        columns: (N, n_log) angles in the log's joint order to map instead of ``log.q``
            (the ``q_ref`` columns).

    Raises:
        LogError: a joint of the log that the model lacks, or a value that is not finite.
    """
    notes = [] if notes is None else notes
    idx = _map_joints(log.joint_names, robot, source, notes)
    values = np.asarray(log.q if columns is None else columns, float)
    if values.ndim != 2 or values.shape[1] != len(idx):
        raise LogError(f"{source}: expected {len(idx)} angle columns, got shape {values.shape}")
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        r, c = bad[0]
        raise LogError(f"{source}: angle of joint {log.joint_names[c]!r} is not finite at data row {r + 1}")
    q = np.tile(np.asarray(robot.home, float), (values.shape[0], 1))
    q[:, idx] = values
    return q


def frame_path(robot: RobotModel, q: np.ndarray, frame: str) -> np.ndarray:
    """(N, 3) m: world position of ``frame`` at each row of ``q`` ((N, n_model) rad)."""
    fid = robot.frame_id(frame)
    data = robot.model.createData()
    out = np.empty((q.shape[0], 3))
    for k, qk in enumerate(q):
        pin.forwardKinematics(robot.model, data, qk)
        out[k] = pin.updateFramePlacement(robot.model, data, fid).translation
    return out


def _triple(log: JointLog, cols: tuple[str, str, str], notes: list[str]) -> np.ndarray | None:
    present = [c for c in cols if c in log.extra]
    if len(present) == 3:
        return np.column_stack([np.asarray(log.extra[c], float) for c in cols])
    if present:
        missing = [c for c in cols if c not in log.extra]
        notes.append(f"the log has {present} but not {missing}: {', '.join(cols)} are ignored")
    return None


def tool_paths(log: JointLog, robot: RobotModel, frame: str | None = None, source: str = "log",
               q_model: np.ndarray | None = None) -> ToolPaths:
    """The actual and desired tool paths of ``log`` (rules in the module docstring).

    Args:
        log: the joint log (``extra`` may hold ``x, y, z``, ``x_ref, y_ref, z_ref``, ``q_ref1..n``).
        robot: the model for forward kinematics.
        frame: model frame of the tool (default ``robot.default_tool_frame()``).
        source: the log's name, for messages.
        q_model: (N, n_model) rad, the log's angles in model order if already mapped.

    Raises:
        FrameNotFound: ``frame`` is not in the model (the message lists the frames).
        LogError: joints the model lacks, non-finite values.
    """
    frame = frame or robot.default_tool_frame()
    robot.frame_id(frame)
    notes: list[str] = []
    q = joint_configurations(log, robot, source, notes) if q_model is None else q_model
    fk = frame_path(robot, q, frame)
    actual = _triple(log, ACTUAL_COLUMNS, notes)
    if actual is not None:
        actual_source = "log columns x, y, z"
        gap = float(np.max(np.linalg.norm(actual - fk, axis=1)))
        if gap > FK_MISMATCH_TOLERANCE:
            notes.append(f"the log's x, y, z differ from the forward kinematics of frame {frame!r} by up to "
                         f"{1e3 * gap:.1f} mm (another frame or URDF?); the log's columns are drawn")
    else:
        actual, actual_source = fk, f"forward kinematics of q at frame {frame!r}"
    desired = _triple(log, DESIRED_COLUMNS, notes)
    desired_source: str | None = "log columns x_ref, y_ref, z_ref" if desired is not None else None
    if desired is None:
        ref_cols = [f"q_ref{i + 1}" for i in range(log.n_joints)]
        have = [c for c in ref_cols if c in log.extra]
        if len(have) == len(ref_cols):
            q_ref = joint_configurations(log, robot, source, [],
                                         np.column_stack([log.extra[c] for c in ref_cols]))
            desired = frame_path(robot, q_ref, frame)
            desired_source = f"forward kinematics of q_ref at frame {frame!r}"
        elif have:
            notes.append(f"the log has {have} but not all of {ref_cols[0]}..{ref_cols[-1]}: no desired path")
    for name, path, where in (("actual", actual, actual_source), ("desired", desired, desired_source)):
        bad = np.argwhere(~np.isfinite(path)) if path is not None else np.empty((0, 2))
        if bad.size:
            raise LogError(f"{source}: {name} path not finite at data row {int(bad[0][0]) + 1} ({where})")
    return ToolPaths(np.asarray(log.t, float), actual, desired, frame, actual_source, desired_source, tuple(notes))
