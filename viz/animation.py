"""The logged motion as a Meshcat animation, which the static HTML export keeps.

A log is resampled on a uniform grid (``fps`` frames per second of log time, fewer for long
logs so that the page stays small), and each joint's node gets a position and quaternion
track (its world placement ``oMi``); the visuals ride on those nodes. Meshcat plays the
clip in real time (key times are frame numbers, ``fps`` converts them to seconds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin
from meshcat.animation import Animation, AnimationClip, AnimationTrack
from meshcat.path import Path as MeshcatPath

from robot.model import RobotModel

#: Frames per second of log time for the animation.
DEFAULT_FPS = 30.0
#: Most frames in one animation (a 30 s log at 30 fps has 900); longer logs get a lower rate.
MAX_FRAMES = 3000


def frame_times(t: np.ndarray, fps: float = DEFAULT_FPS, max_frames: int = MAX_FRAMES) -> tuple[np.ndarray, float]:
    """Uniform animation times over the log and the rate used.

    Args:
        t: (N,) s, the log's times, increasing.
        fps: wanted frames per second of log time.
        max_frames: most frames; the rate drops to ``(max_frames - 1) / duration`` beyond.

    Returns:
        times (F,) s from ``t[0]`` (frame k at ``t[0] + k / rate``, the last at or before
        ``t[-1]``), and the rate (frames/s).
    """
    t = np.asarray(t, float)
    duration = float(t[-1] - t[0])
    if duration <= 0:
        return t[:1].copy(), float(fps)
    rate = min(float(fps), (max_frames - 1) / duration)
    count = int(np.floor(duration * rate + 1e-9)) + 1
    return t[0] + np.arange(count) / rate, rate


def resample(t: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` ((N, m), sampled at ``t`` (N,) s) at ``times`` (F,) s."""
    values = np.asarray(values, float)
    return np.column_stack([np.interp(times, t, values[:, i]) for i in range(values.shape[1])])


def _pose_tracks(placements: np.ndarray) -> tuple[list[list[float]], list[list[float]]]:
    """Positions (m) and three.js quaternions ``[x, y, z, w]`` of (F, 4, 4) placements."""
    positions = placements[:, :3, 3].tolist()
    quats = [pin.Quaternion(R).normalized().coeffs().tolist() for R in placements[:, :3, :3]]
    return positions, quats


def robot_animation(robot: RobotModel, joints: Sequence[int], q_frames: np.ndarray, rate: float,
                    node_of: Mapping[int, str], points: Mapping[str, np.ndarray] | None = None) -> Animation:
    """A Meshcat animation of the arm moving through ``q_frames``.

    Args:
        robot: the model.
        joints: Pinocchio joint indices whose nodes move (the base, 0, never does).
        q_frames: (F, n) rad, one configuration per frame.
        rate: frames per second of log time.
        node_of: joint index -> scene path below ``/meshcat`` (see :func:`viz.scene.joint_node`).
        points: scene path -> (F, 3) m positions of other nodes to move (the target marker).
    """
    frames = list(range(len(q_frames)))
    data = robot.model.createData()
    moving = [j for j in joints if j > 0]
    placements = np.empty((len(moving), len(q_frames), 4, 4))
    for f, q in enumerate(np.asarray(q_frames, float)):
        pin.forwardKinematics(robot.model, data, q)
        for i, j in enumerate(moving):
            placements[i, f] = data.oMi[j].homogeneous
    root = MeshcatPath(("meshcat",))
    clips: dict[MeshcatPath, AnimationClip] = {}
    for i, j in enumerate(moving):
        positions, quats = _pose_tracks(placements[i])
        clips[root.append(node_of[j])] = AnimationClip(tracks={
            "position": AnimationTrack("position", "vector3", list(frames), positions),
            "quaternion": AnimationTrack("quaternion", "quaternion", list(frames), quats),
        }, fps=rate)
    for path, xyz in (points or {}).items():
        clips[root.append(path)] = AnimationClip(tracks={
            "position": AnimationTrack("position", "vector3", list(frames), np.asarray(xyz, float).tolist()),
        }, fps=rate)
    return Animation(clips=clips, default_framerate=rate)
