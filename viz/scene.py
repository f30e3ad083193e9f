"""The Meshcat scene of a review: the arm's visual geometry, the tool paths, the camera.

Everything here draws onto a *target*: a live ``meshcat.Visualizer`` or a
:class:`SceneRecorder`, which keeps the same commands in memory and writes the
self-contained HTML page without starting a server. Scene tree::

    /meshcat/robot/<joint>/<part>   the arm: one node per joint (placement oMi), its visuals
    /meshcat/paths/desired          desired tool path (line, and a translucent sleeve)
    /meshcat/paths/actual           actual tool path, coloured by the error (line, tube)
    /meshcat/paths/peaks/...        spheres where the error is largest, and error segments
    /meshcat/target                 the desired point at the current time (animated)

Visuals come from the URDF through Pinocchio (``pin.buildGeomFromUrdf``, VISUAL,
``package://`` resolved with the model's ``package_dirs``): boxes, cylinders, spheres,
capsules and cones as Meshcat primitives; meshes (DAE, STL, OBJ) as triangle meshes, in
the colours of the mesh file's materials unless the URDF gives a ``<material>``.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform
from meshcat.path import Path as MeshcatPath

from errors import URDFError
from robot.model import RobotModel

VIEWER_JS = Path(mg.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
#: Colour stops of the error scale, 0 -> largest error (RGB in [0, 1]).
ERROR_COLORMAP: tuple[tuple[float, tuple[float, float, float]], ...] = (
    (0.0, (0.10, 0.35, 0.95)), (0.5, (0.95, 0.65, 0.05)), (1.0, (0.85, 0.05, 0.05)))
DESIRED_COLOR = (0.05, 0.60, 0.25)
ACTUAL_COLOR = (0.10, 0.35, 0.95)   # without a desired path (no error to colour by)
PEAK_COLOR = (0.85, 0.05, 0.05)
#: Opacity of the desired path's sleeve: the actual path inside shows through.
SLEEVE_OPACITY = 0.3
#: Background gradient (top, bottom), RGB in [0, 1]: light, so that the paths stand out.
BACKGROUND = ((1.0, 1.0, 1.0), (0.78, 0.80, 0.84))

# Meshcat cylinders are along y; URDF (and coal) cylinders along z.
_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


class _ZCylinder(mg.Cylinder):
    """A Meshcat cylinder (or cone) along z, as URDF cylinders are."""

    def intrinsic_transform(self) -> np.ndarray:
        return _Y_TO_Z


class Target(Protocol):
    """What the drawing functions need: ``meshcat.Visualizer`` and :class:`SceneRecorder` both are."""

    def __getitem__(self, path: str) -> Target: ...
    def set_object(self, geometry: Any, material: Any = None) -> Any: ...
    def set_transform(self, matrix: np.ndarray = ...) -> Any: ...
    def set_property(self, key: str, value: Any) -> Any: ...
    def set_animation(self, animation: Any, play: bool = True, repetitions: int = 1) -> Any: ...


# --------------------------------------------------------------------------- recorder
class _Node:
    __slots__ = ("children", "object", "properties", "transform")

    def __init__(self) -> None:
        self.children: dict[str, _Node] = {}
        self.object: bytes | None = None
        self.properties: list[bytes] = []
        self.transform: bytes | None = None

    def find(self, entries: Sequence[str]) -> _Node:
        node = self
        for e in entries:
            node = node.children.setdefault(e, _Node())
        return node

    def walk(self) -> Iterator[_Node]:
        yield self
        for child in self.children.values():
            yield from child.walk()


class SceneRecorder:
    """An offline stand-in for ``meshcat.Visualizer``: keeps the scene, writes the HTML page.

    It keeps what the Meshcat server keeps (per node: the last object, its properties, the
    last transform; the last animation) and :meth:`static_html` writes what the server's
    ``static_html()`` would, except that the commands are applied in order, synchronously,
    and floats are packed in single precision (half the size; 0.1 um at 1 m).
    """

    def __init__(self, root: _Node | None = None, path: MeshcatPath | None = None,
                 state: dict[str, Any] | None = None) -> None:
        self._root = root if root is not None else _Node()
        self.path = path if path is not None else MeshcatPath(("meshcat",))
        self._state = state if state is not None else {"animation": None}

    def __getitem__(self, path: str) -> SceneRecorder:
        return SceneRecorder(self._root, self.path.append(path), self._state)

    @staticmethod
    def _pack(command: Any) -> bytes:
        return umsgpack.packb(command.lower(), force_float_precision="single")

    def _node(self) -> _Node:
        return self._root.find(self.path.entries)

    def set_object(self, geometry: Any, material: Any = None) -> None:
        node = self._node()
        node.object = self._pack(SetObject(geometry, material, self.path))
        node.properties = []

    def set_transform(self, matrix: np.ndarray | None = None) -> None:
        matrix = np.eye(4) if matrix is None else np.asarray(matrix, float)
        self._node().transform = self._pack(SetTransform(matrix, self.path))

    def set_property(self, key: str, value: Any) -> None:
        self._node().properties.append(self._pack(SetProperty(key, value, self.path)))

    def set_animation(self, animation: Any, play: bool = True, repetitions: int | float = 1) -> None:
        self._state["animation"] = self._pack(SetAnimation(animation, play=play, repetitions=repetitions))

    def delete(self) -> None:
        entries = self.path.entries
        if entries:
            self._root.find(entries[:-1]).children.pop(entries[-1], None)

    def commands(self) -> list[bytes]:
        """The msgpack commands of the scene, in the order a page applies them."""
        out: list[bytes] = []
        for node in self._root.walk():
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        if self._state["animation"] is not None:
            out.append(self._state["animation"])
        return out

    def static_html(self, title: str = "MeshCat", overlay: str = "") -> str:
        """A self-contained page (viewer script and scene inline) that opens offline.

        Args:
            title: the page title.
            overlay: HTML placed over the 3D view (the legend).
        """
        script = VIEWER_JS.read_text(encoding="utf-8").replace("</script", "<\\/script")
        calls = "\n".join(f'cmd("{base64.b64encode(c).decode("ascii")}");' for c in self.commands())
        return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#review-legend {{ position: absolute; left: 10px; top: 10px; max-width: 40vw; padding: 8px 12px;
  font: 12px/1.4 sans-serif; color: #222; background: rgba(255, 255, 255, 0.85);
  border-radius: 6px; box-shadow: 0 1px 4px rgba(0, 0, 0, 0.25); }}
#review-legend h1 {{ font-size: 14px; margin: 0 0 4px 0; }}
#review-legend .bar {{ display: inline-block; width: 120px; height: 10px; vertical-align: middle; }}
#review-legend .swatch {{ display: inline-block; width: 22px; height: 4px; vertical-align: middle; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{overlay}
<script>
{script}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
function cmd(b64) {{
  var s = atob(b64), a = new Uint8Array(s.length);
  for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
  viewer.handle_command_bytearray(a);
}}
{calls}
</script>
</body>
</html>
"""


# --------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class VisualPart:
    """One drawable piece of the arm.

    Attributes:
        name: unique node name (the URDF geometry's, plus ``_k`` per mesh colour).
        joint: index of the Pinocchio joint that carries it (0: the fixed base).
        placement: (4, 4) pose in that joint's frame (m).
        geometry: the Meshcat geometry.
        rgba: colour, components in [0, 1].
    """

    name: str
    joint: int
    placement: np.ndarray
    geometry: Any
    rgba: tuple[float, float, float, float]


def node_name(text: str) -> str:
    """``text`` as a Meshcat path element (no ``/``, no spaces)."""
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", text) or "_"


def _rgba(color: Sequence[float]) -> tuple[float, float, float, float]:
    c = [float(x) for x in color] + [1.0] * (4 - len(color))
    return tuple(min(max(x, 0.0), 1.0) for x in c[:4])  # type: ignore[return-value]


def _mesh_groups(path: str, scale: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, tuple[float, ...] | None]]:
    """(vertices (V, 3) m, faces (F, 3), rgba or None) per material colour of a mesh file."""
    import trimesh  # heavy: only when a URDF has meshes

    loaded = trimesh.load(path, force=None)
    parts = list(loaded.dump()) if isinstance(loaded, trimesh.Scene) else [loaded]
    groups: dict[tuple[float, ...] | None, list[Any]] = {}
    for part in parts:
        if not isinstance(part, trimesh.Trimesh) or len(part.faces) == 0:
            continue
        part.merge_vertices(merge_tex=True, merge_norm=True)  # collada splits them per face: 3x the size
        color = None
        visual = getattr(part, "visual", None)
        try:
            material = getattr(visual, "material", None)
            raw = getattr(material, "main_color", None) if material is not None else getattr(visual, "main_color", None)
            if raw is not None:
                color = tuple(round(float(x) / 255.0, 3) for x in raw)
        except Exception:  # a visual without a usable colour: the URDF's colour is used
            color = None
        groups.setdefault(color, []).append(part)
    out = []
    for color, meshes in groups.items():
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
        vertices = np.concatenate([np.asarray(m.vertices, float) for m in meshes]) * scale
        faces = np.concatenate([np.asarray(m.faces, np.int64) + o for m, o in zip(meshes, offsets[:-1], strict=True)])
        out.append((vertices, faces, color))
    return out


def _bvh_mesh(geom: Any, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a coal BVH model (already scaled by Pinocchio's loader)."""
    vertices = np.asarray(geom.vertices(), float)
    faces = np.array([[t[0], t[1], t[2]] for t in (geom.tri_indices(k) for k in range(geom.num_tris))], np.int64)
    return vertices, faces


def visual_parts(robot: RobotModel) -> list[VisualPart]:
    """The arm's URDF visuals as Meshcat geometry, each on its Pinocchio joint.

    Raises:
        URDFError: the model has no URDF file, Pinocchio cannot build its visuals, or a
            visual's geometry kind is not drawable.
    """
    import coal

    if robot.urdf_path is None:
        raise URDFError(f"{robot.name}: built without a URDF file; its visuals are unknown")
    try:
        gm = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                   package_dirs=[str(d) for d in robot.package_dirs])
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"{robot.urdf_path}: Pinocchio cannot load the visuals ({exc})") from exc
    parts: list[VisualPart] = []
    for go in gm.geometryObjects:
        geom, name, color = go.geometry, node_name(go.name), _rgba(go.meshColor)
        placement = go.placement.homogeneous.copy()
        joint = int(go.parentJoint)
        if isinstance(geom, coal.Box):
            parts.append(VisualPart(name, joint, placement, mg.Box((2.0 * np.asarray(geom.halfSide)).tolist()), color))
        elif isinstance(geom, coal.Sphere):
            parts.append(VisualPart(name, joint, placement, mg.Sphere(float(geom.radius)), color))
        elif isinstance(geom, coal.Cylinder):
            parts.append(VisualPart(name, joint, placement, _ZCylinder(2.0 * geom.halfLength, geom.radius), color))
        elif isinstance(geom, coal.Cone):
            cone = _ZCylinder(2.0 * geom.halfLength, radiusTop=0.0, radiusBottom=float(geom.radius))
            parts.append(VisualPart(name, joint, placement, cone, color))
        elif isinstance(geom, coal.Capsule):
            import trimesh

            cap = trimesh.creation.capsule(height=2.0 * geom.halfLength, radius=geom.radius, count=[24, 12])
            mesh = mg.TriangularMeshGeometry(cap.vertices, cap.faces)
            parts.append(VisualPart(name, joint, placement, mesh, color))
        elif isinstance(geom, coal.BVHModelBase):
            scale = np.asarray(go.meshScale, float)
            groups: list[tuple[np.ndarray, np.ndarray, tuple[float, ...] | None]] = []
            if go.meshPath:
                try:
                    groups = _mesh_groups(go.meshPath, scale)
                except Exception:  # trimesh cannot read it: fall back to what Pinocchio loaded
                    groups = []
            if not groups:
                v, f = _bvh_mesh(geom, scale)
                groups = [(v, f, None)]
            for k, (v, f, rgba) in enumerate(groups):
                use = color if (go.overrideMaterial or rgba is None) else _rgba(rgba)
                parts.append(VisualPart(f"{name}_{k}" if len(groups) > 1 else name, joint, placement,
                                        mg.TriangularMeshGeometry(v, f), use))
        else:
            raise URDFError(f"{robot.urdf_path}: visual {go.name!r} is a {type(geom).__name__}, "
                            "which the review cannot draw (use a box, cylinder, sphere or mesh)")
    return parts


def phong_material(rgba: Sequence[float], **kw: Any) -> mg.MeshPhongMaterial:
    """A Phong material of colour ``rgba`` (components in [0, 1]; alpha < 1 is transparent)."""
    r, g, b, a = rgba
    return mg.MeshPhongMaterial(color=rgb_int((r, g, b)), opacity=float(a), transparent=bool(a < 1.0), **kw)


def rgb_int(rgb: Sequence[float]) -> int:
    """``(r, g, b)`` in [0, 1] as the ``0xRRGGBB`` integer Meshcat wants."""
    r, g, b = (int(round(255 * min(max(float(x), 0.0), 1.0))) for x in rgb[:3])
    return (r << 16) | (g << 8) | b


def joint_node(robot: RobotModel, joint: int) -> str:
    """Scene path of the node carrying joint ``joint``'s visuals."""
    return f"robot/{node_name(robot.model.names[joint])}"


def joint_placements(robot: RobotModel, q: np.ndarray) -> list[np.ndarray]:
    """(4, 4) world placement of every Pinocchio joint (index 0: the base) at ``q`` (rad)."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, np.asarray(q, float))
    return [data.oMi[j].homogeneous.copy() for j in range(robot.model.njoints)]


def draw_robot(vis: Target, robot: RobotModel, parts: Sequence[VisualPart], q: np.ndarray) -> None:
    """Put the arm's visuals in the scene, posed at ``q`` ((n,) rad)."""
    placements = joint_placements(robot, q)
    for part in parts:
        node = vis[f"{joint_node(robot, part.joint)}/{part.name}"]
        node.set_object(part.geometry, phong_material(part.rgba))
        node.set_transform(part.placement)
    for j in sorted({p.joint for p in parts}):
        vis[joint_node(robot, j)].set_transform(placements[j])


# --------------------------------------------------------------------------- paths
def error_colors(error: np.ndarray, scale: float) -> np.ndarray:
    """(N, 3) RGB of :data:`ERROR_COLORMAP` for ``error`` over ``[0, scale]`` (same unit)."""
    x = np.clip(np.asarray(error, float) / max(float(scale), 1e-12), 0.0, 1.0)
    stops = np.array([s for s, _ in ERROR_COLORMAP])
    rgb = np.array([c for _, c in ERROR_COLORMAP])
    return np.column_stack([np.interp(x, stops, rgb[:, i]) for i in range(3)])


def tube(points: np.ndarray, radius: float, colors: np.ndarray | None = None, sides: int = 6
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A tube of ``radius`` (m) around a polyline: vertices (N sides, 3), faces, vertex colours.

    Rings are oriented by parallel transport, so the tube does not twist.
    """
    p = np.asarray(points, float)
    n = p.shape[0]
    tangent = np.gradient(p, axis=0) if n > 1 else np.array([[1.0, 0, 0]])
    norms = np.linalg.norm(tangent, axis=1)
    good = norms > 1e-12
    tangent[good] /= norms[good, None]
    tangent[~good] = (1.0, 0.0, 0.0)
    ref = np.eye(3)[int(np.argmin(np.abs(tangent[0])))]
    normal = np.empty_like(p)
    u = np.cross(tangent[0], ref)
    for k in range(n):
        u = u - tangent[k] * (u @ tangent[k])
        length = np.linalg.norm(u)
        if length < 1e-9:
            u = np.cross(tangent[k], np.eye(3)[int(np.argmin(np.abs(tangent[k])))])
            length = np.linalg.norm(u)
        u = u / length
        normal[k] = u
    binormal = np.cross(tangent, normal)
    angles = 2 * np.pi * np.arange(sides) / sides
    ring = np.cos(angles)[None, :, None] * normal[:, None, :] + np.sin(angles)[None, :, None] * binormal[:, None, :]
    vertices = (p[:, None, :] + radius * ring).reshape(-1, 3)
    k = np.arange(n - 1)[:, None] * sides
    s = np.arange(sides)[None, :]
    a, b = k + s, k + (s + 1) % sides
    c, d = a + sides, b + sides
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    vcolors = None if colors is None else np.repeat(np.asarray(colors, float), sides, axis=0)
    return vertices, faces, vcolors


def draw_path(vis: Target, points: np.ndarray, colors: np.ndarray | Sequence[float], radius: float,
              opacity: float = 1.0, tube_points: int = 1200) -> None:
    """A polyline (1 px line) and a thin tube of ``radius`` m around it, at ``vis``'s path.

    Args:
        points: (N, 3) m.
        colors: (N, 3) RGB per point, or one RGB.
        radius: m, the tube's; 0 draws the line only.
        opacity: the tube's (the line inside shows through a translucent tube).
        tube_points: most points of the tube (it is 25 times the line's size per point).
    """
    p = np.asarray(points, np.float32)
    per_point = np.asarray(colors, float).ndim == 2
    if per_point:
        line = mg.Line(mg.PointsGeometry(p.T, color=np.asarray(colors, np.float32).T),
                       mg.LineBasicMaterial(vertexColors=True))
    else:
        line = mg.Line(mg.PointsGeometry(p.T), mg.LineBasicMaterial(color=rgb_int(colors)))  # type: ignore[arg-type]
    vis["line"].set_object(line)
    if radius > 0 and p.shape[0] > 1:
        keep = np.unique(np.r_[np.arange(0, len(p), max(1, int(np.ceil(len(p) / tube_points)))), len(p) - 1])
        v, f, c = tube(p[keep], radius, np.asarray(colors, float)[keep] if per_point else None)
        if per_point:
            material = mg.MeshPhongMaterial(vertexColors=True, opacity=opacity, transparent=opacity < 1.0)
            vis["tube"].set_object(mg.TriangularMeshGeometry(v, f, color=c), material)
        else:
            vis["tube"].set_object(mg.TriangularMeshGeometry(v, f), phong_material((*colors, opacity)))  # type: ignore[misc]


def draw_markers(vis: Target, centers: np.ndarray, radius: float, rgb: Sequence[float],
                 ends: np.ndarray | None = None) -> None:
    """Spheres of ``radius`` m at ``centers`` ((K, 3) m), and segments to ``ends`` ((K, 3) m).

    They are drawn over everything (no depth test): a peak at the tool would otherwise hide
    inside the tool's own geometry.
    """
    for k, c in enumerate(np.asarray(centers, float)):
        node = vis[f"peak_{k + 1}"]
        node.set_object(mg.Sphere(radius), phong_material((*rgb, 0.75), depthTest=False))
        node.set_transform(pin.SE3(np.eye(3), c).homogeneous)
    if ends is not None and len(centers):
        seg = np.empty((2 * len(centers), 3), np.float32)
        seg[0::2], seg[1::2] = centers, ends
        vis["error_segments"].set_object(mg.LineSegments(mg.PointsGeometry(seg.T),
                                                            mg.LineBasicMaterial(color=rgb_int(rgb), depthTest=False)))


def grid_spacing(size: float, cells: int = 12) -> float:
    """A round spacing (m: 1, 2 or 5 times a power of ten) giving about ``cells`` cells over ``size`` m."""
    raw = max(size, 1e-3) / cells
    power = 10.0 ** np.floor(np.log10(raw))
    return float(min((m * power for m in (1.0, 2.0, 5.0, 10.0)), key=lambda s: abs(np.log(s / raw))))


def draw_floor_grid(vis: Target, center: Sequence[float], half_size: float, spacing: float,
                    rgb: Sequence[float] = (0.55, 0.57, 0.60)) -> None:
    """Lines on the floor (z = 0) every ``spacing`` m, over ``center +- half_size`` m (x, y).

    Replaces Meshcat's own 20 m grid (hidden), whose 0.5 m cells say little about an arm's
    size and whose long lines headless SwiftShader draws only far away.
    """
    cx, cy = (np.round(np.asarray(center[:2], float) / spacing) * spacing).tolist()
    k = np.arange(-np.ceil(half_size / spacing), np.ceil(half_size / spacing) + 1) * spacing
    lo, hi = k[0], k[-1]
    segs = []
    for v in k:
        segs += [(cx + v, cy + lo, 0.0), (cx + v, cy + hi, 0.0), (cx + lo, cy + v, 0.0), (cx + hi, cy + v, 0.0)]
    pts = np.asarray(segs, np.float32).T
    vis.set_object(mg.LineSegments(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=rgb_int(rgb))))
    vis["/Grid"].set_property("visible", False)


# --------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class Camera:
    """A view: the camera orbits ``target`` (m) and sits at ``eye`` (m), world frame, z up."""

    target: np.ndarray
    eye: np.ndarray

    def to_dict(self) -> dict[str, list[float]]:
        return {"target": self.target.round(4).tolist(), "eye": self.eye.round(4).tolist()}


#: Default viewing direction (from the target towards the eye): front right, above.
DEFAULT_VIEW = np.array([1.0, -1.1, 0.75])


def frame_camera(points: np.ndarray, path: np.ndarray | None = None, fov_deg: float = 75.0,
                 margin: float = 1.2) -> Camera:
    """A camera that sees all of ``points`` ((M, 3) m), and a planar ``path`` face on.

    The target is the centre of the points' bounding box; the distance fits their bounding
    sphere in the vertical field of view ``fov_deg`` (Meshcat's 75 deg). When ``path``
    ((N, 3) m) is nearly planar, the view leans towards its normal, so a circle shows as a
    circle and not as a line.
    """
    pts = np.asarray(points, float).reshape(-1, 3)
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    radius = max(float(np.max(np.linalg.norm(pts - center, axis=1))), 0.1)
    direction = DEFAULT_VIEW / np.linalg.norm(DEFAULT_VIEW)
    if path is not None and len(path) >= 3:
        centred = np.asarray(path, float) - np.mean(path, axis=0)
        _, s, vt = np.linalg.svd(centred, full_matrices=False)
        if s[0] > 1e-3 * np.sqrt(len(path)) and s[1] > 0.2 * s[0] and s[2] < 0.3 * s[1]:
            normal = vt[2] if vt[2] @ direction >= 0 else -vt[2]
            blend = 0.65 * normal + 0.35 * direction
            direction = blend / np.linalg.norm(blend)
    distance = margin * radius / np.sin(np.radians(fov_deg) / 2)
    return Camera(center, center + distance * direction)


def set_camera(vis: Target, camera: Camera) -> None:
    """Aim Meshcat's default camera from ``camera.eye`` at ``camera.target`` (both m, world).

    Meshcat's orbit controls always look at, and orbit about, the viewer's origin (its
    camera sits in a y-up frame at ``/Cameras/default/rotated/<object>``; moving
    ``/Cameras/default`` moves the camera but not what it looks at, and Pinocchio's
    ``setCameraPosition`` fails with meshcat 0.3.2). So the scene is moved instead: the
    drawings under ``/meshcat`` and the axes are shifted by ``-target``, and the
    camera's ``position`` property is set to ``eye - target`` in the y-up frame.
    """
    shift = pin.SE3(np.eye(3), -np.asarray(camera.target, float)).homogeneous
    vis["/Background"].set_property("top_color", list(BACKGROUND[0]))
    vis["/Background"].set_property("bottom_color", list(BACKGROUND[1]))
    for path in ("/meshcat", "/Axes"):
        vis[path].set_transform(shift)
    dx, dy, dz = (np.asarray(camera.eye, float) - np.asarray(camera.target, float)).tolist()
    vis["/Cameras/default/rotated/<object>"].set_property("position", [dx, dz, -dy])
