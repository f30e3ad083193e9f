"""Visual review in Meshcat: the arm, its logged motion, the desired and actual tool paths.

Example::

    from viz import load_review, write_review_html
    review = load_review("runs/track.parquet")
    write_review_html(review, "runs/review.html")
"""

from viz.live import LiveViewer, ViewerError, signals_as_interrupt, wait_forever
from viz.paths import ToolPaths, error_peaks, joint_configurations, tool_paths
from viz.review import (
                        Review,
                        ReviewOptions,
                        choose_urdf,
                        draw_review,
                        load_review,
                        prepare_review,
                        review_html,
                        write_review_html,
                        write_review_png,
)
from viz.scene import Camera, SceneRecorder, VisualPart, frame_camera, visual_parts
from viz.screenshot import ChromiumError, find_chromium, screenshot

__all__ = [
    "Camera", "ChromiumError", "LiveViewer", "Review", "ReviewOptions", "SceneRecorder", "ToolPaths", "ViewerError",
    "VisualPart", "choose_urdf", "draw_review", "error_peaks", "find_chromium", "frame_camera", "joint_configurations",
    "load_review", "prepare_review", "review_html", "screenshot", "signals_as_interrupt", "tool_paths",
    "visual_parts", "wait_forever", "write_review_html", "write_review_png",
]
