"""``review``: a logged motion in Meshcat, with the desired and the actual tool paths.

The library call behind ``python pipeline.py review``. :func:`load_review` reads a log and
its URDF and prepares a :class:`Review`; :func:`review_html` turns it into a self-contained
page (the arm, its motion as a Meshcat animation, the paths, the error), :func:`write_review_png`
into a picture, :func:`draw_review` onto a live viewer.

Which URDF: ``urdf`` when given; else the log's ``metadata["urdf"]`` or
``metadata["request"]["urdf"]`` (the simulator records it) when that file exists here; else
the bundled arm ``urdf/dd_arm.urdf``.
"""

from __future__ import annotations

import hashlib
import html
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin

from atomic_io import check_writable, write_text_atomic
from errors import ConfigError
from ident.log import JointLog
from robot.model import RobotModel, load_robot
from viz.animation import DEFAULT_FPS, MAX_FRAMES, frame_times, resample, robot_animation
from viz.paths import ToolPaths, joint_configurations, tool_paths
from viz.scene import (
    ACTUAL_COLOR,
    DESIRED_COLOR,
    ERROR_COLORMAP,
    PEAK_COLOR,
    SLEEVE_OPACITY,
    Camera,
    SceneRecorder,
    Target,
    VisualPart,
    draw_floor_grid,
    draw_markers,
    draw_path,
    draw_robot,
    error_colors,
    frame_camera,
    grid_spacing,
    joint_node,
    joint_placements,
    phong_material,
    set_camera,
    visual_parts,
)
from viz.screenshot import screenshot

BUNDLED_URDF = Path(__file__).resolve().parent.parent / "urdf" / "dd_arm.urdf"
#: Animation loops (Meshcat's repetitions); the page's controls pause, seek and reset it.
LOOP_FOREVER = float("inf")


@dataclass(frozen=True)
class ReviewOptions:
    """How to show a log.

    Attributes:
        frame: the tool frame (default: the model's ``tool``, else its last frame).
        fps: animation frames per second of log time.
        max_frames: most animation frames (long logs get a lower rate).
        max_path_points: most points per drawn path (the error peaks are always kept).
        peaks: how many error peaks to mark.
    """

    frame: str | None = None
    fps: float = DEFAULT_FPS
    max_frames: int = MAX_FRAMES
    max_path_points: int = 4000
    peaks: int = 3


@dataclass(frozen=True)
class Review:
    """Everything a review shows, computed once.

    Attributes:
        robot: the model; parts: its visuals.
        source: the log's name; title: the page title.
        q: (N, n) rad, the log's angles in the model's joint order.
        paths: the tool paths and the error (m).
        times: (F,) s, animation frame times; rate: frames per second.
        q_frames: (F, n) rad; desired_frames: (F, 3) m or None.
        peaks: sample indices of the marked error peaks, largest first.
        camera: the initial view.
        grid: (spacing, half size) m of the floor grid.
        notes: remarks for the reader (URDF choice, missing columns, ...).
        options: the options it was prepared with.
    """

    robot: RobotModel
    parts: tuple[VisualPart, ...]
    source: str
    title: str
    q: np.ndarray
    paths: ToolPaths
    times: np.ndarray
    rate: float
    q_frames: np.ndarray
    desired_frames: np.ndarray | None
    peaks: tuple[int, ...]
    camera: Camera
    grid: tuple[float, float]
    notes: tuple[str, ...] = field(default_factory=tuple)
    options: ReviewOptions = ReviewOptions()

    @property
    def duration(self) -> float:
        """s, from the first to the last sample."""
        return float(self.paths.t[-1] - self.paths.t[0])

    def pose_index(self, at: float | None = None) -> int:
        """Sample shown in a still picture: ``at`` s from the log's start (nearest sample), else
        the largest error, else the last sample.

        Raises:
            ConfigError: ``at`` outside the log.
        """
        t = self.paths.t
        if at is not None:
            if not 0.0 <= at <= self.duration + 1e-9:
                raise ConfigError(f"--at {at:g} s is outside the log (0 to {self.duration:.3f} s from its start)")
            return int(np.argmin(np.abs(t - (t[0] + at))))
        return self.peaks[0] if self.peaks else len(t) - 1

    def summary(self) -> dict[str, Any]:
        """JSON-ready facts: robot, log, animation, error (m), peaks, camera, notes."""
        t = self.paths.t
        out: dict[str, Any] = {
            "robot": self.robot.name, "urdf": str(self.robot.urdf_path), "log": self.source,
            "samples": int(len(t)), "duration": self.duration, "frames": int(len(self.times)), "fps": self.rate,
            "visual_parts": len(self.parts),
        }
        out.update(self.paths.to_dict())
        out["peaks"] = [{"t": float(t[k] - t[0]), "error": float(self.paths.error[k])}  # type: ignore[index]
                        for k in self.peaks]
        out["camera"] = self.camera.to_dict()
        out["notes"] = list(self.notes) + list(self.paths.notes)
        return out


# --------------------------------------------------------------------------- preparing
def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def choose_urdf(log: JointLog, urdf: str | os.PathLike | None, notes: list[str]) -> str:
    """The URDF to show ``log`` on (rule in the module docstring); remarks go to ``notes``."""
    if urdf is not None:
        chosen = str(urdf)
    else:
        meta = log.metadata or {}
        recorded = meta.get("urdf") or (meta.get("request") or {}).get("urdf")
        if recorded and (str(recorded).startswith("example:") or Path(str(recorded)).is_file()):
            chosen = str(recorded)
        else:
            if recorded:
                notes.append(f"the log was recorded on {recorded}, which is not here: shown on the bundled arm")
            chosen = str(BUNDLED_URDF)
    expected = (log.metadata or {}).get("urdf_sha256")
    path = Path(chosen)
    if expected and path.is_file() and _sha256(path) != expected:
        notes.append(f"{path} differs from the URDF the log was recorded on (sha256)")
    return chosen


def _scene_points(robot: RobotModel, q_frames: np.ndarray, paths: ToolPaths) -> np.ndarray:
    """Joint origins over (a sample of) the motion and the paths: what the camera must see."""
    step = max(1, len(q_frames) // 60)
    joints = [np.array([p[:3, 3] for p in joint_placements(robot, q)]) for q in q_frames[::step]]
    pts = [np.concatenate(joints), paths.actual, np.zeros((1, 3))]
    if paths.desired is not None:
        pts.append(paths.desired)
    return np.concatenate(pts)


def prepare_review(log: JointLog, robot: RobotModel, options: ReviewOptions = ReviewOptions(),
                   source: str = "log", notes: tuple[str, ...] = ()) -> Review:
    """Compute what a review of ``log`` on ``robot`` shows.

    Raises:
        LogError: joints the model lacks, non-finite values.
        FrameNotFound: ``options.frame`` is not in the model.
        URDFError: visuals that cannot be loaded or drawn.
    """
    all_notes = list(notes)
    q = joint_configurations(log, robot, source, all_notes)
    paths = tool_paths(log, robot, options.frame, source, q_model=q)
    times, rate = frame_times(paths.t, options.fps, options.max_frames)
    q_frames = resample(paths.t, q, times)
    desired_frames = None if paths.desired is None else resample(paths.t, paths.desired, times)
    peaks = tuple(paths.peaks(options.peaks))
    points = _scene_points(robot, q_frames, paths)
    camera = frame_camera(points, paths.desired if paths.desired is not None else paths.actual)
    half = 1.2 * float(np.max(np.abs(points[:, :2] - camera.target[:2]))) + 0.05
    grid = (grid_spacing(2 * half), half)
    title = f"{Path(source).name} on {robot.name}: review"
    return Review(robot, tuple(visual_parts(robot)), source, title, q, paths, times, rate, q_frames,
                  desired_frames, peaks, camera, grid, tuple(all_notes), options)


def load_review(log_path: str | os.PathLike, urdf: str | os.PathLike | None = None,
                options: ReviewOptions = ReviewOptions()) -> Review:
    """Read the log at ``log_path`` (CSV, Parquet, ROS 2 bag) and prepare its review.

    Args:
        log_path: the joint log.
        urdf: URDF path or ``example:NAME``; None picks one (module docstring).
        options: what to show.
    """
    from ident.log_files import read_log

    log = read_log(log_path)
    notes: list[str] = []
    robot = load_robot(choose_urdf(log, urdf, notes))
    return prepare_review(log, robot, options, str(log_path), tuple(notes))


# --------------------------------------------------------------------------- drawing
def _path_indices(n: int, limit: int, keep: tuple[int, ...]) -> np.ndarray:
    stride = max(1, int(np.ceil(n / max(limit, 2))))
    return np.unique(np.concatenate([np.arange(0, n, stride), [n - 1], np.asarray(keep, int)]))


def _sizes(review: Review) -> tuple[float, float]:
    """Tube and marker radii (m): a few pixels wide in the initial view.

    The exact 1 px lines run inside the tubes; zoomed in on errors smaller than the tubes,
    the desired line shows through its translucent sleeve.
    """
    scene = float(np.linalg.norm(review.camera.eye - review.camera.target))
    tube = 0.0025 * scene
    return tube, 4.0 * tube


def draw_review(vis: Target, review: Review, animate: bool = True, at: float | None = None) -> None:
    """Draw ``review`` onto ``vis`` (a live ``meshcat.Visualizer`` or a :class:`SceneRecorder`).

    Args:
        vis: the target.
        review: what to show.
        animate: the arm moves through the log (a looping Meshcat animation); otherwise it
            stands still at the sample :meth:`Review.pose_index` picks for ``at``.
        at: s from the log's start, for the still pose.
    """
    robot, paths = review.robot, review.paths
    k_pose = review.pose_index(at)
    draw_robot(vis, robot, review.parts, review.q_frames[0] if animate else review.q[k_pose])
    keep = _path_indices(len(paths.t), review.options.max_path_points, review.peaks)
    tube_r, marker_r = _sizes(review)
    e = paths.error
    if paths.desired is not None and e is not None:
        # the desired path as a faint green sleeve around the opaque, error-coloured actual one:
        # where the error is small the actual path runs inside it, where it is large it leaves it
        draw_path(vis["paths/desired"], paths.desired[keep], DESIRED_COLOR, 1.8 * tube_r, SLEEVE_OPACITY)
        draw_path(vis["paths/actual"], paths.actual[keep], error_colors(e[keep], float(e.max())), tube_r)
        peaks = np.asarray(review.peaks, int)
        draw_markers(vis["paths/peaks"], paths.actual[peaks], marker_r, PEAK_COLOR, paths.desired[peaks])
        target = vis["target"]
        target.set_object(mg.Sphere(0.7 * marker_r), phong_material((*DESIRED_COLOR, 0.8), depthTest=False))
        start = review.desired_frames[0] if animate else paths.desired[k_pose]  # type: ignore[index]
        target.set_transform(pin.SE3(np.eye(3), np.asarray(start, float)).homogeneous)
    else:
        draw_path(vis["paths/actual"], paths.actual[keep], ACTUAL_COLOR, tube_r)
    set_camera(vis, review.camera)
    draw_floor_grid(vis["floor"], review.camera.target, review.grid[1], review.grid[0])
    if animate and len(review.times) > 1:
        moving = sorted({p.joint for p in review.parts if p.joint > 0})
        points = {"target": review.desired_frames} if review.desired_frames is not None else {}
        anim = robot_animation(robot, moving, review.q_frames, review.rate,
                               {j: joint_node(robot, j) for j in moving}, points)
        vis.set_animation(anim, play=True, repetitions=LOOP_FOREVER)  # type: ignore[arg-type]


def _css_rgb(rgb: tuple[float, float, float]) -> str:
    return "rgb(" + ",".join(str(int(round(255 * c))) for c in rgb) + ")"


def _length(metres: float) -> str:
    return f"{metres * 100:g} cm" if metres < 1.0 else f"{metres:g} m"


def legend_html(review: Review, animate: bool = True, at: float | None = None) -> str:
    """The legend over the page: what is drawn, the error scale (mm), the peaks, the notes."""
    p = review.paths
    t0 = p.t[0]
    esc = html.escape
    rows = [f"<h1>{esc(Path(review.source).name)} &mdash; {esc(review.robot.name)}</h1>",
            f"<div>{len(p.t)} samples, {review.duration:.2f} s; "
            + (f"animation {len(review.times)} frames at {review.rate:.3g} fps (controls: top right)"
               if animate else f"pose at t = {p.t[review.pose_index(at)] - t0:.2f} s") + "</div>"]
    e = p.error
    if e is not None:
        stops = ", ".join(f"{_css_rgb(c)} {100 * s:.0f}%" for s, c in ERROR_COLORMAP)
        k = int(np.argmax(e))
        rows += [
            f'<div><span class="swatch" style="background:{_css_rgb(DESIRED_COLOR)}"></span> desired path '
            f"({esc(p.desired_source or '')}), the green sleeve; green ball: the desired point now</div>",
            f"<div>actual path of <b>{esc(p.frame)}</b> ({esc(p.actual_source)}), coloured by |error|: "
            f'0 <span class="bar" style="background:linear-gradient(to right, {stops})"></span> '
            f"{1e3 * e.max():.2f} mm</div>",
            f"<div>error rms {1e3 * np.sqrt(np.mean(e ** 2)):.2f} mm, max {1e3 * e[k]:.2f} mm at "
            f"t = {p.t[k] - t0:.2f} s</div>",
        ]
        if review.peaks:
            marks = ", ".join(f"{1e3 * e[j]:.2f} mm at {p.t[j] - t0:.2f} s" for j in review.peaks)
            rows.append(f'<div><span class="swatch" style="background:{_css_rgb(PEAK_COLOR)}"></span> '
                        f"red balls and segments: largest errors ({marks})</div>")
    else:
        rows.append(f'<div><span class="swatch" style="background:{_css_rgb(ACTUAL_COLOR)}"></span> '
                    f"actual path of <b>{esc(p.frame)}</b> ({esc(p.actual_source)}); no desired path in the "
                    "log (no x_ref, y_ref, z_ref; no q_ref columns)</div>")
    rows.append(f"<div>floor grid: {_length(review.grid[0])} squares; drag to orbit, scroll to zoom</div>")
    for note in list(review.notes) + list(p.notes):
        rows.append(f"<div><i>note: {esc(note)}</i></div>")
    return '<div id="review-legend">' + "\n".join(rows) + "</div>"


def review_html(review: Review, animate: bool = True, at: float | None = None) -> str:
    """The review as a self-contained HTML page (opens offline; about 1-2 MB for the bundled arm)."""
    rec = SceneRecorder()
    draw_review(rec, review, animate, at)
    return rec.static_html(review.title, legend_html(review, animate, at))


def write_review_html(review: Review, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write the animated page to ``path`` atomically.

    Raises:
        OutputExistsError: ``path`` exists and ``overwrite`` is False.
    """
    check_writable(path, overwrite)
    return write_text_atomic(path, review_html(review), overwrite)


def write_review_png(review: Review, path: str | os.PathLike, at: float | None = None, overwrite: bool = False,
                     size: tuple[int, int] = (1024, 768)) -> Path:
    """Render a still of the review (the arm at :meth:`Review.pose_index`) with headless Chromium.

    Raises:
        ChromiumError: Chromium missing (the message says how to install it) or failing.
        OutputExistsError: ``path`` exists and ``overwrite`` is False.
    """
    check_writable(path, overwrite)
    page_text = review_html(review, animate=False, at=at)
    with tempfile.TemporaryDirectory(prefix="review-page-") as tmp:
        page = Path(tmp) / "still.html"
        page.write_text(page_text, encoding="utf-8")
        return screenshot(page, path, size=size, overwrite=overwrite)


__all__ = ["BUNDLED_URDF", "Review", "ReviewOptions", "choose_urdf", "draw_review", "legend_html", "load_review",
           "prepare_review", "review_html", "write_review_html", "write_review_png"]
