"""Write the identified robot back as a URDF and its actuator file.

The output starts from the original URDF's XML, so kinematics, limits, visuals, comments
and tool frames stay exactly as they were; only these change:

- the ``<inertial>`` of each moving joint's child link becomes the identified body (mass,
  centre of mass and inertia about it, in the link frame, ``rpy="0 0 0"``);
- links that Pinocchio merged into that body through fixed joints (tool flanges, hands)
  lose their ``<inertial>``: the identified body already contains them, and keeping them
  would count their mass twice;
- ``<dynamics damping friction>`` of each actuated joint holds the viscous and Coulomb
  friction;
- relative mesh (and texture) paths are rewritten relative to the new file, so they still
  name the original files; ``package://`` and absolute URIs are kept as they are.

Beside it, ``<name>.actuators.json`` (schema ``actuators/1``, see ``robot/actuators.py``)
holds armature, input gain and input limit. Both files are written atomically, and
neither is written if the other cannot be.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
from lxml import etree

from atomic_io import atomic_path, check_writable
from errors import ConfigError, URDFError
from ident.inertial_parameters import consistency_report, convert_parameters
from robot.actuators import Actuators, actuators_path_for
from robot.model import RobotModel

#: Elements whose ``filename`` names a file that must keep resolving after the move.
_FILE_ELEMENTS = ("mesh", "texture")


def _num(x: float) -> str:
    """Shortest text that reads back as exactly ``x`` (so the round trip is exact)."""
    return repr(float(x))


def _indent_before(elem: etree._Element) -> str:
    """The whitespace that precedes ``elem`` on its line (used to indent new children)."""
    prev = elem.getprevious()
    text = prev.tail if prev is not None else elem.getparent().text
    text = text or ""
    return text[text.rfind("\n") + 1:] if "\n" in text else ""


def _inertial_element(urdf10: np.ndarray, indent: str, step: str = "  ") -> etree._Element:
    """An ``<inertial>`` from ``[m, cx, cy, cz, ixx, ixy, ixz, iyy, iyz, izz]`` (URDF order)."""
    m, cx, cy, cz, ixx, ixy, ixz, iyy, iyz, izz = (_num(v) for v in urdf10)
    inertial = etree.Element("inertial")
    inner = "\n" + indent + step
    inertial.text = inner
    origin = etree.SubElement(inertial, "origin", xyz=f"{cx} {cy} {cz}", rpy="0 0 0")
    origin.tail = inner
    mass = etree.SubElement(inertial, "mass", value=m)
    mass.tail = inner
    inertia = etree.SubElement(inertial, "inertia", ixx=ixx, ixy=ixy, ixz=ixz, iyy=iyy, iyz=iyz, izz=izz)
    inertia.tail = "\n" + indent
    return inertial


def _set_inertial(link: etree._Element, urdf10: np.ndarray) -> None:
    """Replace (or add, as the first child) the link's ``<inertial>``."""
    old = link.find("inertial")
    if old is not None:
        new = _inertial_element(urdf10, _indent_before(old))
        new.tail = old.tail
        link.replace(old, new)
        return
    outer = _indent_before(link)
    new = _inertial_element(urdf10, outer + "  ")
    if len(link):  # before the first child, at its indentation
        new.tail = link.text
    else:
        new.tail = "\n" + outer
    link.text = "\n" + outer + "  "
    link.insert(0, new)


def _drop_inertial(link: etree._Element, body_link: str) -> None:
    """Replace a merged link's ``<inertial>`` by a comment saying where its mass went."""
    old = link.find("inertial")
    if old is None:
        return
    note = etree.Comment(f" inertial identified as part of link {body_link!r} (rigidly attached through fixed "
                         "joints); removed here so that it is not counted twice ")
    note.tail = old.tail
    link.replace(old, note)


def _set_dynamics(joint: etree._Element, damping: float, friction: float) -> None:
    """Set ``<dynamics damping friction>`` (other attributes, e.g. Gazebo's, are kept)."""
    dyn = joint.find("dynamics")
    if dyn is None:
        dyn = etree.SubElement(joint, "dynamics")
        last = dyn.getprevious()
        if last is not None:  # keep the joint's indentation: the new element takes the last line
            dyn.tail, last.tail = last.tail, "\n" + _indent_before(last)
    dyn.set("damping", _num(damping))
    dyn.set("friction", _num(friction))


def _rewrite_file_uris(root: etree._Element, src_dir: Path, out_dir: Path) -> None:
    """Point relative ``filename``s at the original files, relative to ``out_dir``."""
    for tag in _FILE_ELEMENTS:
        for elem in root.iter(tag):
            uri = elem.get("filename")
            if not uri or "://" in uri or os.path.isabs(uri):
                continue  # package://, file://, http:// and absolute paths resolve anywhere
            target = (src_dir / uri).resolve()
            try:
                new = os.path.relpath(target, out_dir)
            except ValueError:  # another drive (Windows): no relative path exists
                new = str(target)
            elem.set("filename", Path(new).as_posix())


def _serialize(tree: etree._ElementTree) -> bytes:
    """The document as UTF-8, keeping the comments around ``<robot>`` on their own lines.

    (``etree.tostring(tree)`` drops the line breaks between top-level nodes.)
    """
    root = tree.getroot()
    before = list(root.itersiblings(preceding=True))[::-1]
    after = list(root.itersiblings())
    parts = [b'<?xml version="1.0" encoding="utf-8"?>']
    if tree.docinfo.doctype:
        parts.append(tree.docinfo.doctype.encode("utf-8"))
    parts += [etree.tostring(node, encoding="utf-8", xml_declaration=False, with_tail=False)
              for node in (*before, root, *after)]
    return b"\n".join(parts) + b"\n"


def _column(name: str, values: Sequence[float] | np.ndarray | None, default: np.ndarray,
            joint_names: Sequence[str], positive: bool, unit: str) -> np.ndarray:
    """A per-joint column: ``default`` when None, else checked ``(n,)`` values."""
    if values is None:
        return np.asarray(default, float).copy()
    arr = np.asarray(values, float)
    if arr.shape != (len(joint_names),):
        raise ConfigError(f"{name}: expected {len(joint_names)} values (one per joint {list(joint_names)}), "
                          f"got shape {arr.shape}")
    bad = ~(arr > 0) if positive else ~(arr >= 0)  # also catches NaN
    if name != "input_limit":  # an infinite input limit is allowed: it means "no saturation"
        bad |= ~np.isfinite(arr)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ConfigError(f"{name}: joint {joint_names[k]!r} has {arr[k]} {unit}, which must be "
                          f"{'> 0' if positive else 'finite and >= 0'} to be physical; constrain the fit or "
                          "pass the nominal value")
    return arr.copy()


def _identified_actuators(act: Actuators, armature, viscous, coulomb, input_gain, input_limit) -> Actuators:
    names = act.joint_names
    return replace(
        act,
        armature=_column("armature", armature, act.armature, names, False, "kg m^2"),
        viscous=_column("viscous", viscous, act.viscous, names, False, "N m s/rad"),
        coulomb=_column("coulomb", coulomb, act.coulomb, names, False, "N m"),
        input_gain=_column("input_gain", input_gain, act.input_gain, names, True, "N m per input unit"),
        input_limit=_column("input_limit", input_limit, act.input_limit, names, True, "input units"),
    )


def _sidecar_text(robot: RobotModel, act: Actuators, src: Path) -> str:
    """The ``actuators/1`` document; ``home`` copied from the source's sidecar if it has one."""
    base = act.to_dict()
    doc = {"schema": base.pop("schema"), "robot": robot.name,
           "doc": f"Identified actuators of {robot.name}, written with the identified URDF beside this file "
                  f"(source: {src}). Viscous and Coulomb friction are in the URDF's <dynamics>.",
           **base}
    for joint in doc["joints"].values():
        if not np.isfinite(joint["input_limit"]):
            del joint["input_limit"]  # JSON has no infinity; a missing limit reads back as no saturation
    source_side = actuators_path_for(src)
    if source_side.is_file():
        try:
            home = json.loads(source_side.read_text(encoding="utf-8")).get("home")
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{source_side}: cannot read the source actuator file ({exc})") from exc
        if home is not None:
            doc["home"] = home
            doc["units"] = {"home": "rad", **doc["units"]}
    return json.dumps(doc, indent=2) + "\n"


def _body_links(robot: RobotModel, joints: dict[str, etree._Element]) -> list[tuple[str, list[str]]]:
    """Per moving joint: its child link and the links Pinocchio merged into that body."""
    model = robot.model
    out = []
    for j in range(1, model.njoints):
        joint = joints.get(model.names[j])
        child = joint.find("child") if joint is not None else None
        if child is None:
            raise URDFError(f"{robot.urdf_path}: joint {model.names[j]!r} of the model has no <joint> with a "
                            "<child> in the URDF; export from the URDF the robot was loaded from")
        body = child.get("link")
        merged = [f.name for f in model.frames
                  if f.type == pin.FrameType.BODY and f.parentJoint == j and f.name != body]
        out.append((body, merged))
    return out


def write_identified_urdf(robot: RobotModel, theta: Sequence[float] | np.ndarray, out_path: str | os.PathLike, *,
                          armature: Sequence[float] | None = None, viscous: Sequence[float] | None = None,
                          coulomb: Sequence[float] | None = None, input_gain: Sequence[float] | None = None,
                          input_limit: Sequence[float] | None = None, overwrite: bool = False) -> Path:
    """Write ``robot`` with identified parameters as a URDF plus its ``.actuators.json``.

    Loading the result gives back the identified model: ``load_robot(out)
    .inertial_parameters() == theta`` and the same ``M(q)``, ``g(q)``.

    Args:
        robot: the model that was identified (its ``urdf_path`` is the template).
        theta: ``(10 nb,)`` identified bodies, Pinocchio order, joint frames (as
            ``robot.inertial_parameters()``).
        out_path: the new URDF; the actuator file goes beside it
            (``actuators_path_for(out_path)``).
        armature: (n,) kg m^2, default the robot's.
        viscous: (n,) N m s/rad, written as ``<dynamics damping>``; default the robot's.
        coulomb: (n,) N m, written as ``<dynamics friction>``; default the robot's.
        input_gain: (n,) N m per input unit (the paper's ``D``); default the robot's.
        input_limit: (n,) input units; default the robot's.
        overwrite: replace existing outputs; otherwise an existing URDF or actuator file
            is an error and nothing is written.

    Returns:
        The URDF's path.

    Raises:
        ConfigError: ``theta`` of the wrong length or physically inconsistent (the message
            names each bad body and why), or bad actuator values.
        URDFError: the robot has no source URDF, or it does not match the model.
        OutputExistsError: an output exists and ``overwrite`` is False.
    """
    n_bodies = robot.model.njoints - 1
    theta = np.asarray(theta, float)
    if theta.shape != (10 * n_bodies,):
        raise ConfigError(f"theta: {robot.name} has {n_bodies} bodies, so theta needs {10 * n_bodies} values "
                          f"(Pinocchio order); got shape {theta.shape}")
    report = consistency_report(theta, robot.body_names())
    if not report.ok:
        raise ConfigError(f"{robot.name}: refusing to write physically inconsistent bodies: {report.message()}. "
                          "Identify with a consistency constraint (e.g. log-Cholesky parameters) or fix theta")
    act = _identified_actuators(robot.actuators, armature, viscous, coulomb, input_gain, input_limit)
    if robot.urdf_path is None:
        raise URDFError(f"{robot.name}: the robot was not loaded from a URDF file, so there is no template to export")
    src = Path(robot.urdf_path).resolve()
    out = Path(out_path).resolve()
    try:
        tree = etree.parse(str(src), etree.XMLParser(remove_blank_text=False, remove_comments=False))
    except (OSError, etree.XMLSyntaxError) as exc:
        raise URDFError(f"{src}: cannot read the source URDF ({exc})") from exc
    root = tree.getroot()
    # direct children only: <transmission> and <gazebo> blocks also hold <joint name=...> elements
    links = {el.get("name"): el for el in root.findall("link")}
    joints = {el.get("name"): el for el in root.findall("joint")}

    urdf_bodies = convert_parameters(theta, "pinocchio", "urdf").reshape(n_bodies, 10)
    for j, ((body, merged), urdf10) in enumerate(zip(_body_links(robot, joints), urdf_bodies), start=1):
        _set_inertial(links[body], urdf10)
        for name in merged:
            _drop_inertial(links[name], body)
        _set_dynamics(joints[robot.model.names[j]], act.viscous[j - 1], act.coulomb[j - 1])
    _rewrite_file_uris(root, src.parent, out.parent)
    root.insert(0, etree.Comment(f" Identified inertial parameters and friction written by ident/urdf_export.py "
                                 f"from {src.name}; actuators in {actuators_path_for(out).name} "))
    root[0].tail = root.text
    urdf_bytes = _serialize(tree)
    side_text = _sidecar_text(robot, act, src)

    side = actuators_path_for(out)
    check_writable(out, overwrite)
    check_writable(side, overwrite)  # both checked first: a refusal writes nothing
    with atomic_path(out, overwrite) as tmp_urdf, atomic_path(side, overwrite) as tmp_side:
        tmp_urdf.write_bytes(urdf_bytes)
        tmp_side.write_text(side_text, encoding="utf-8")
    return out


__all__ = ["write_identified_urdf"]
