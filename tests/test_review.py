"""``review``: the static page holds the arm, its motion and the paths; pictures; the live viewer."""

from __future__ import annotations

import base64
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from errors import LogError
from ident.log import JointLog
from ident.log_files import write_log
from robot import load_robot
from sim.simulate import SimulateRequest, simulate
from viz import (
    ChromiumError,
    SceneRecorder,
    error_peaks,
    find_chromium,
    load_review,
    prepare_review,
    review_html,
    tool_paths,
    write_review_html,
)
from viz.animation import frame_times
from viz.scene import visual_parts

ROOT = Path(__file__).resolve().parent.parent
DD_ARM = ROOT / "urdf" / "dd_arm.urdf"
INSTALL = "apt-get install -y chromium"
# `review` through its own parser, as pipeline.py will run it (exit 2 on a PipelineError).
RUNNER = f"""
import argparse, sys
sys.path.insert(0, {str(ROOT)!r})
from errors import PipelineError
import cli.review
parser = argparse.ArgumentParser(prog="pipeline.py")
cli.review.register(parser.add_subparsers())
args = parser.parse_args(["review", *sys.argv[1:]])
try:
    sys.exit(args.func(args))
except PipelineError as exc:
    print(f"error: {{exc}}", file=sys.stderr)
    sys.exit(2)
"""


def review_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", RUNNER, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def commands(page: str) -> list[dict]:
    """The Meshcat commands a review page applies, decoded."""
    return [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'cmd\("([A-Za-z0-9+/=]+)"\)', page)]


def bump_log(duration: float = 2.0, rate: float = 200.0, t_bump: float = 1.2) -> JointLog:
    """The paper's arm on a smooth reference, with one error bump on joint 2 at ``t_bump`` s.

    The desired path is given as task-space columns x_ref, y_ref, z_ref (FK of q_ref); the
    log has no x, y, z, so the actual path comes from FK of q.
    """
    arm = load_robot(DD_ARM)
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    w = 2 * np.pi / duration
    q_ref = arm.home + np.column_stack([0.8 * np.sin(w * t), 0.3 * np.cos(w * t), 0.4 * np.sin(2 * w * t)])
    q = q_ref.copy()
    q[:, 1] += 0.05 * np.exp(-0.5 * ((t - t_bump) / 0.05) ** 2)
    p_ref = np.array([arm.frame_position(x) for x in q_ref])
    extra = {"x_ref": p_ref[:, 0], "y_ref": p_ref[:, 1], "z_ref": p_ref[:, 2]}
    return JointLog(t=t, q=q, joint_names=arm.joint_names, extra=extra,
                    metadata={"units": {"x_ref": "m", "y_ref": "m", "z_ref": "m"}})


@pytest.fixture(scope="module")
def bump(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("review") / "bump.csv"
    write_log(bump_log(), path)
    return path


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    log, _ = simulate(SimulateRequest(duration=2.0, rate=100.0))
    path = tmp_path_factory.mktemp("review") / "excitation.parquet"
    write_log(log, path)
    return path


def chromium_or_fail() -> None:
    try:
        find_chromium()
    except ChromiumError as exc:
        pytest.fail(f"Chromium is not installed, so the screenshot test cannot run: {exc}. "
                    f"Install it: sudo {INSTALL}")


# --------------------------------------------------------------------------- the page
def test_static_page_holds_the_arm_its_motion_and_both_paths(simulated):
    review = load_review(simulated)
    page = review_html(review)
    cmds = commands(page)
    objects = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    # every URDF visual of the arm is in the scene, on its joint's node
    arm = load_robot(DD_ARM)
    geom = pin.buildGeomFromUrdf(arm.model, str(DD_ARM), pin.GeometryType.VISUAL)
    for go in geom.geometryObjects:
        assert f"/meshcat/robot/{arm.model.names[go.parentJoint]}/{go.name}" in objects
    kinds = {objects[p]["geometries"][0]["type"] for p in objects if p.startswith("/meshcat/robot/")}
    assert {"BoxGeometry", "CylinderGeometry", "SphereGeometry"} <= kinds
    # both paths as lines; the actual one coloured per vertex (by the error)
    desired = objects["/meshcat/paths/desired/line"]["object"]
    actual = objects["/meshcat/paths/actual/line"]
    assert desired["type"] == "Line" and actual["object"]["type"] == "Line"
    assert "color" in actual["geometries"][0]["data"]["attributes"]
    assert "/meshcat/paths/peaks/peak_1" in objects and "/meshcat/target" in objects
    # the motion: one clip per moving joint node (and the target), a key per frame
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(clips) == {"/meshcat/robot/joint1", "/meshcat/robot/joint2", "/meshcat/robot/joint3",
                          "/meshcat/target"}
    times, rate = frame_times(review.paths.t)
    assert rate == 30.0 and len(times) == 61
    for clip in clips.values():
        assert clip["fps"] == pytest.approx(30.0)
        assert all(len(track["keys"]) == 61 for track in clip["tracks"])
    # self-contained: the viewer script is inline, nothing is fetched from the network
    assert "MeshCat.Viewer" in page and "<script src" not in page and "https://" not in page.split("<script>")[0]


def test_page_poses_match_pinocchio(simulated):
    """Node transforms in the page, composed, are Pinocchio's geometry placements (oMg)."""
    review = load_review(simulated)
    cmds = commands(review_html(review, animate=False, at=0.5))
    tf = {c["path"]: np.array(c["matrix"], float).reshape(4, 4).T for c in cmds if c["type"] == "set_transform"}
    arm = review.robot
    geom = pin.buildGeomFromUrdf(arm.model, str(DD_ARM), pin.GeometryType.VISUAL)
    gdata = geom.createData()
    data = arm.model.createData()
    q = review.q[review.pose_index(0.5)]
    pin.forwardKinematics(arm.model, data, q)
    pin.updateGeometryPlacements(arm.model, data, geom, gdata)
    shift = tf["/meshcat"]  # the scene is shifted so that the camera orbits the target
    np.testing.assert_allclose(shift[:3, 3], -review.camera.target, atol=1e-6)
    for g, go in enumerate(geom.geometryObjects):
        node = f"/meshcat/robot/{arm.model.names[go.parentJoint]}"
        placed = tf[node] @ tf[f"{node}/{go.name}"]
        np.testing.assert_allclose(placed, gdata.oMg[g].homogeneous, atol=1e-5)


def test_animation_keys_are_the_logged_poses(bump):
    review = load_review(bump)
    cmds = commands(review_html(review))
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    clip = {a["path"]: a["clip"] for a in anim["animations"]}["/meshcat/robot/joint3"]
    keys = {t["name"].lstrip("."): t["keys"] for t in clip["tracks"]}
    arm = review.robot
    data = arm.model.createData()
    for k in (0, 17, len(review.times) - 1):
        q = np.array([np.interp(review.times[k], review.paths.t, review.q[:, i]) for i in range(arm.n)])
        pin.forwardKinematics(arm.model, data, q)
        oMi = data.oMi[3]
        assert keys["position"][k]["time"] == k
        np.testing.assert_allclose(keys["position"][k]["value"], oMi.translation, atol=1e-5)
        x, y, z, w = keys["quaternion"][k]["value"]
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), oMi.rotation, atol=1e-5)


def test_error_is_coloured_and_its_peak_marked(bump):
    review = load_review(bump)
    paths = review.paths
    assert paths.desired_source == "log columns x_ref, y_ref, z_ref"
    assert paths.actual_source.startswith("forward kinematics of q")
    k = review.peaks[0]
    assert paths.t[k] == pytest.approx(1.2, abs=0.01)
    assert paths.error[k] == pytest.approx(np.max(paths.error))
    cmds = commands(review_html(review))
    obj = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    line = obj["/meshcat/paths/actual/line"]["geometries"][0]["data"]["attributes"]
    xyz = np.frombuffer(line["position"]["array"].data, np.float32).reshape(-1, 3)
    rgb = np.frombuffer(line["color"]["array"].data, np.float32).reshape(-1, 3)
    worst = int(np.argmin(np.linalg.norm(xyz - paths.actual[k], axis=1)))
    calm = int(np.argmin(np.linalg.norm(xyz - paths.actual[0], axis=1)))
    assert rgb[worst][0] > 0.8 and rgb[worst][2] < 0.1      # red where the error is largest
    assert rgb[calm][2] > 0.8 and rgb[calm][0] < 0.2        # blue where there is none
    peak = [c for c in cmds if c["type"] == "set_transform" and c["path"] == "/meshcat/paths/peaks/peak_1"][0]
    np.testing.assert_allclose(np.array(peak["matrix"]).reshape(4, 4).T[:3, 3], paths.actual[k], atol=1e-5)


def test_path_sources_follow_the_documented_rule(bump):
    arm = load_robot(DD_ARM)
    log = bump_log()
    fk = np.array([arm.frame_position(x) for x in log.q])
    # task-space actual columns win over FK; an incomplete triple is ignored with a note
    cols = dict(log.extra, x=fk[:, 0] + 0.01, y=fk[:, 1], z=fk[:, 2])
    paths = tool_paths(JointLog(log.t, log.q, log.joint_names, extra=cols), arm)
    assert paths.actual_source == "log columns x, y, z"
    np.testing.assert_allclose(paths.actual[:, 0], fk[:, 0] + 0.01)
    assert any("differ from the forward kinematics" in n for n in paths.notes)
    partial = {"x_ref": log.extra["x_ref"], "y_ref": log.extra["y_ref"]}
    partial.update({f"q_ref{i + 1}": log.q[:, i] for i in range(3)})
    paths = tool_paths(JointLog(log.t, log.q, log.joint_names, extra=partial), arm)
    assert paths.desired_source.startswith("forward kinematics of q_ref")
    assert any("z_ref" in n for n in paths.notes)
    np.testing.assert_allclose(paths.error, 0.0, atol=1e-12)
    none = tool_paths(JointLog(log.t, log.q, log.joint_names), arm)
    assert none.desired is None and none.error is None and none.peaks() == []


def test_long_logs_are_animated_at_a_lower_rate():
    times, rate = frame_times(np.linspace(0.0, 600.0, 600001))
    assert len(times) <= 3000 and rate == pytest.approx(2999 / 600.0) and times[-1] <= 600.0
    times, rate = frame_times(np.linspace(0.0, 30.0, 30001))
    assert len(times) == 901 and rate == 30.0


def test_error_peaks_are_separated():
    t = np.linspace(0, 10, 1001)
    e = np.exp(-((t - 2) ** 2) / 0.01) + 0.8 * np.exp(-((t - 2.05) ** 2) / 0.01) + 1.2 * np.exp(-((t - 7) ** 2) / 0.01)
    assert [round(float(t[k]), 1) for k in error_peaks(t, e, count=3)] == [2.0, 7.0]


# --------------------------------------------------------------------------- other arms
@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_ur5_and_panda_reviews_are_written(tmp_path, robot):
    log, _ = simulate(SimulateRequest(urdf=f"example:{robot}", duration=1.0, rate=50.0))
    path = tmp_path / f"{robot}.parquet"
    write_log(log, path)
    out = tmp_path / f"{robot}.html"
    review = load_review(path)                      # the URDF comes from the log's metadata
    assert review.robot.name == robot
    write_review_html(review, out)
    cmds = commands(out.read_text(encoding="utf-8"))
    meshes = [c["path"] for c in cmds if c["type"] == "set_object" and c["path"].startswith("/meshcat/robot/")
              and c["object"]["geometries"][0]["type"] == "BufferGeometry"]
    arm = review.robot
    geom = pin.buildGeomFromUrdf(arm.model, str(arm.urdf_path), pin.GeometryType.VISUAL,
                                 package_dirs=[str(d) for d in arm.package_dirs])
    for go in geom.geometryObjects:                 # every mesh drawn, in one part per colour
        node = f"/meshcat/robot/{arm.model.names[go.parentJoint]}/{go.name}"
        assert any(m == node or m.startswith(node + "_") for m in meshes), go.name
    assert 0.5e6 < out.stat().st_size < 8e6


# --------------------------------------------------------------------------- the command
def test_html_through_the_command_and_outputs_kept_without_force(tmp_path, bump):
    out = tmp_path / "review.html"
    run = review_cli(str(bump), "--html", str(out))
    assert run.returncode == 0, run.stderr
    assert "desired path: log columns x_ref, y_ref, z_ref" in run.stdout and "wrote" in run.stdout
    assert "set_animation" not in out.read_text()[:100] and len(commands(out.read_text())) > 20
    out.write_text("precious")
    png = tmp_path / "review.png"
    png.write_bytes(b"precious")
    for flag, path in (("--html", out), ("--png", png)):
        again = review_cli(str(bump), flag, str(path))
        assert again.returncode == 2 and "already exists" in again.stderr and "--force" in again.stderr
    assert out.read_text() == "precious" and png.read_bytes() == b"precious"
    forced = review_cli(str(bump), "--html", str(out), "--force")
    assert forced.returncode == 0, forced.stderr
    assert "MeshCat.Viewer" in out.read_text()


def test_joints_the_urdf_lacks_are_a_clear_error(tmp_path):
    log = bump_log()
    path = tmp_path / "other_arm.csv"
    write_log(JointLog(log.t, log.q, ("shoulder", "elbow", "wrist")), path)
    run = review_cli(str(path), "--html", str(tmp_path / "r.html"))
    assert run.returncode == 2
    assert "joints ['shoulder', 'elbow', 'wrist'] of the log are not in the URDF" in run.stderr
    assert "joint1" in run.stderr and "--urdf" in run.stderr
    assert not (tmp_path / "r.html").exists()
    with pytest.raises(LogError, match="not in the URDF"):
        prepare_review(JointLog(log.t, log.q, ("a", "b", "c")), load_robot(DD_ARM))


def test_unnamed_joints_are_taken_in_urdf_order():
    log = bump_log()
    review = prepare_review(JointLog(log.t, log.q, ("q1", "q2", "q3"), extra=log.extra), load_robot(DD_ARM))
    np.testing.assert_array_equal(review.q, log.q)
    assert any("URDF's order" in n for n in review.notes)


def test_missing_chromium_names_the_install_command(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("REVIEW_CHROMIUM", raising=False)
    with pytest.raises(ChromiumError, match=re.escape(INSTALL)):
        find_chromium()


def _picture(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), float)


def test_picture_is_not_blank_and_changes_between_poses(tmp_path, bump):
    chromium_or_fail()
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for at, out in (("0", a), ("1.2", b)):
        run = review_cli(str(bump), "--png", str(out), "--at", at)
        assert run.returncode == 0, run.stderr
    pa, pb = _picture(a), _picture(b)
    assert pa.shape == (768, 1024, 3)
    background = np.median(pa.reshape(-1, 3), axis=0)
    drawn = np.abs(pa - background).max(axis=2) > 40
    assert drawn.mean() > 0.05, "the picture is (nearly) blank: WebGL did not draw"
    blue_link = (np.abs(pa - [51, 89, 191]).max(axis=2) < 60) & (pa[..., 2] > pa[..., 0] + 60)
    assert blue_link.sum() > 500, "the arm's blue upper link is not in the picture"
    changed = np.abs(pa - pb).max(axis=2) > 40
    assert changed.mean() > 0.005, "the two poses gave the same picture"


# --------------------------------------------------------------------------- live viewer
def _listening(port: int) -> list[str]:
    """Local addresses (hex, /proc/net/tcp form) listening on ``port``."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.rsplit(":", 1)
            if state == "0A" and int(hexport, 16) == port:
                out.append(addr)
    return out


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _scene_messages(port: int, timeout: float = 10.0) -> list[dict]:
    """What the live server sends a new browser: the scene, as decoded commands."""
    import asyncio

    from tornado.websocket import websocket_connect

    async def collect() -> list[dict]:
        conn = await websocket_connect(f"ws://127.0.0.1:{port}/")
        got: list[dict] = []
        try:
            while True:
                msg = await asyncio.wait_for(conn.read_message(), 1.0)
                if msg is None:
                    break
                got.append(umsgpack.unpackb(msg))
        except TimeoutError:
            pass
        conn.close()
        return got

    return asyncio.run(asyncio.wait_for(collect(), timeout))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_live_viewer_is_local_and_shut_down_on_signal(bump, sig):
    proc = subprocess.Popen([sys.executable, "-c", RUNNER, str(bump)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        lines, deadline = [], time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "meshcat server pid" in line:
                break
        text = "".join(lines)
        url = re.search(r"viewer: (http://127\.0\.0\.1:(\d+)/static/)", text)
        assert url, f"no viewer URL printed: {text}\n{proc.stderr.read() if proc.poll() is not None else ''}"
        web_port = int(url.group(2))
        zmq_port = int(re.search(r"tcp://127\.0\.0\.1:(\d+)", text).group(1))
        server_pid = int(re.search(r"meshcat server pid (\d+)", text).group(1))
        for port in (web_port, zmq_port):
            assert _listening(port) and set(_listening(port)) == {"0100007F"}, "not on localhost only"
        scene = _scene_messages(web_port)
        assert any(m["type"] == "set_animation" for m in scene)
        assert any(m["type"] == "set_object" and m["path"] == "/meshcat/paths/actual/line" for m in scene)
        proc.send_signal(sig)
        assert proc.wait(20) == 0
        assert "the meshcat server is shut down" in proc.stderr.read()
        for _ in range(50):
            if not (_port_open(web_port) or _port_open(zmq_port)):
                break
            time.sleep(0.1)
        assert not _port_open(web_port) and not _port_open(zmq_port), "the meshcat server's ports are still open"
        with pytest.raises(ProcessLookupError):
            os.kill(server_pid, 0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_recorder_replaces_objects_like_the_server():
    import meshcat.geometry as mg

    rec = SceneRecorder()
    rec["a"].set_object(mg.Box([1, 1, 1]))
    rec["a"].set_property("visible", False)
    rec["a"].set_object(mg.Sphere(1.0))             # a new object drops the old one's properties
    cmds = [umsgpack.unpackb(c) for c in rec.commands()]
    assert [c["type"] for c in cmds] == ["set_object"]
    assert cmds[0]["object"]["geometries"][0]["type"] == "SphereGeometry"


def test_visuals_of_the_paper_arm_are_its_primitives():
    parts = visual_parts(load_robot(DD_ARM))
    assert len(parts) == 9 and {p.joint for p in parts} == {0, 1, 2, 3}
    blue = [p for p in parts if p.name == "link2_0"][0]
    assert blue.rgba == pytest.approx((0.20, 0.35, 0.75, 1.0), abs=1e-6)
