"""ROS 2 bags of ``sensor_msgs/msg/JointState`` in and out, without ROS (``rosbags``).

This module only moves arrays between a bag and numpy; :mod:`ident.log_files` turns them into
a :class:`~ident.log.JointLog`, validates them and applies effort maps (one place for every
format). Both rosbag2 storages are handled: sqlite3 (Humble's default) and MCAP (Iron and
later); :class:`rosbags.highlevel.AnyReader` detects the storage from ``metadata.yaml``.

What a bag written here holds (the reader accepts any bag, these topics are optional):

``/joint_states`` (``sensor_msgs/msg/JointState``)
    One message per sample: ``name`` = the joint names, ``position`` = q, ``velocity`` = dq
    (empty when the log has none), ``effort`` = the input (empty when none). The header stamp
    and the bag receive time are both the sample time in integer nanoseconds.
``/joint_log/metadata`` (``std_msgs/msg/String``)
    One message, stamped with the first sample time: JSON with the joint names, the input
    kind, the extra column names, units and the log's ``metadata`` dict.
``/joint_log/extra`` (``std_msgs/msg/Float64MultiArray``)
    Only when the log has extra columns: one message per sample, same receive time as the
    JointState message of that sample, ``data`` = the extra values in the column order that
    the metadata lists (float64, so values are bit-exact).

Reading matches joints **by name in every message**: messages may list names in any order.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from errors import LogError

JOINT_STATE_TOPIC = "/joint_states"
METADATA_TOPIC = "/joint_log/metadata"
EXTRA_TOPIC = "/joint_log/extra"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"

Storage = Literal["sqlite3", "mcap"]
TimeSource = Literal["header", "receive"]

# int32 seconds in builtin_interfaces/Time: the largest stamp a header can carry.
_MAX_SEC = 2**31 - 1


@dataclass(frozen=True)
class BagData:
    """The arrays read from a bag, before they become a JointLog.

    Attributes:
        t: (N,) s, from integer nanoseconds (header stamp or receive time).
        q: (N, n) positions, columns in ``joint_names`` order.
        dq: (N, n) velocities, or None when every message has an empty ``velocity``.
        effort: (N, n) efforts, or None when every message has an empty ``effort``.
        joint_names: (n,) the joints of the log.
        extra: named (N,) columns from :data:`EXTRA_TOPIC` (empty for foreign bags).
        stored: the JSON of :data:`METADATA_TOPIC`, or None (a bag not written here).
        topic: the JointState topic that was read.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None
    effort: np.ndarray | None
    joint_names: tuple[str, ...]
    extra: dict[str, np.ndarray]
    stored: dict[str, Any] | None
    topic: str


def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def stamps_ns(t: np.ndarray, source: str) -> np.ndarray:
    """Sample times as the integer nanoseconds a bag stores.

    Args:
        t: (N,) s, finite and strictly increasing (already validated).
        source: the output path, for messages.

    Returns:
        (N,) int64 ns, strictly increasing.

    Raises:
        LogError: a time before 0 or past the int32-second range of a ROS stamp, or two
            samples that fall on the same nanosecond (a bag cannot keep them apart).
    """
    if t[0] < 0.0:
        raise LogError(
            f"{source}: column 't', data row 1: t = {float(t[0])!r} s is negative; a ROS 2 bag "
            "stores times as unsigned nanoseconds: shift the log's time to start at >= 0"
        )
    if t[-1] >= _MAX_SEC:
        raise LogError(
            f"{source}: column 't', data row {t.shape[0]}: t = {float(t[-1])!r} s does not fit a ROS "
            f"stamp (int32 seconds, < {_MAX_SEC} s); shift the log's time"
        )
    ns = np.rint(t * 1e9).astype(np.int64)
    same = np.flatnonzero(np.diff(ns) <= 0)
    if same.size:
        k = int(same[0]) + 1  # 0-based index of the later sample
        raise LogError(
            f"{source}: column 't', data rows {k} and {k + 1}: t = {float(t[k - 1])!r} s and "
            f"{float(t[k])!r} s fall on the same nanosecond; a bag stores integer ns: resample the "
            "log or write it as parquet/csv"
        )
    return ns


def write_bag(path: Path, data: BagData, storage: Storage, source: str) -> None:
    """Write ``data`` as a new rosbag2 directory at ``path`` (which must not exist).

    Args:
        path: the bag directory to create (a temporary path from ``atomic_path``).
        data: arrays to write; ``data.stored`` is the metadata JSON (required here).
        storage: ``"sqlite3"`` or ``"mcap"``.
        source: the final output path, for messages.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore()
    JointState = ts.types[JOINT_STATE]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    String = ts.types[STRING]
    Float64MultiArray = ts.types[FLOAT64_ARRAY]
    MultiArrayLayout = ts.types["std_msgs/msg/MultiArrayLayout"]
    MultiArrayDimension = ts.types["std_msgs/msg/MultiArrayDimension"]

    ns = stamps_ns(data.t, source)
    names = list(data.joint_names)
    empty = np.empty(0, dtype=np.float64)
    extra_names = list(data.extra)
    extra = (
        np.column_stack([np.asarray(data.extra[k], dtype=np.float64) for k in extra_names])
        if extra_names
        else None
    )
    layout = MultiArrayLayout(
        dim=[MultiArrayDimension(label="extra", size=len(extra_names), stride=len(extra_names))],
        data_offset=0,
    )
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    q = np.asarray(data.q, dtype=np.float64)
    dq = None if data.dq is None else np.asarray(data.dq, dtype=np.float64)
    effort = None if data.effort is None else np.asarray(data.effort, dtype=np.float64)

    writer = Writer(path, version=9, storage_plugin=plugin)
    writer.open()
    try:
        meta_conn = writer.add_connection(METADATA_TOPIC, STRING, typestore=ts)
        js_conn = writer.add_connection(data.topic, JOINT_STATE, typestore=ts)
        extra_conn = (
            writer.add_connection(EXTRA_TOPIC, FLOAT64_ARRAY, typestore=ts)
            if extra is not None
            else None
        )
        text = json.dumps(data.stored, allow_nan=False)
        writer.write(meta_conn, int(ns[0]), ts.serialize_cdr(String(data=text), STRING))
        for k in range(ns.shape[0]):
            stamp = int(ns[k])
            sec, nanosec = divmod(stamp, 1_000_000_000)
            msg = JointState(
                header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=""),
                name=names,
                position=np.ascontiguousarray(q[k]),
                velocity=empty if dq is None else np.ascontiguousarray(dq[k]),
                effort=empty if effort is None else np.ascontiguousarray(effort[k]),
            )
            writer.write(js_conn, stamp, ts.serialize_cdr(msg, JOINT_STATE))
            if extra_conn is not None:
                arr = Float64MultiArray(layout=layout, data=np.ascontiguousarray(extra[k]))
                writer.write(extra_conn, stamp, ts.serialize_cdr(arr, FLOAT64_ARRAY))
    except BaseException:
        # Release the storage without finishing it; atomic_path then removes the directory.
        writer.abort()
        raise
    writer.close()


def _bag_error(source: str, what: str) -> LogError:
    return LogError(f"{source}: {what}")


def _choose_topic(reader: Any, topic: str | None, stored: dict | None, source: str) -> str:
    """The JointState topic to read: the requested one, the stored one, or the only one."""
    js_topics = sorted({c.topic for c in reader.connections if c.msgtype == JOINT_STATE})
    present = ", ".join(f"{c.topic} ({c.msgtype})" for c in reader.connections) or "none"
    if topic is not None:
        if topic not in js_topics:
            raise _bag_error(
                source,
                f"no {JOINT_STATE} topic {topic!r} (topics present: {present}); pass one of "
                f"the JointState topics {js_topics}",
            )
        return topic
    if stored is not None and stored.get("joint_state_topic") in js_topics:
        return str(stored["joint_state_topic"])
    if len(js_topics) == 1:
        return js_topics[0]
    if not js_topics:
        raise _bag_error(
            source, f"empty log: no {JOINT_STATE} topic (topics present: {present}); record "
            f"the joint states (data row 1 expected on a JointState topic)"
        )
    raise _bag_error(source, f"several JointState topics {js_topics}: pass topic= to choose one")


def _read_stored(reader: Any, source: str) -> dict[str, Any] | None:
    conns = [c for c in reader.connections if c.topic == METADATA_TOPIC and c.msgtype == STRING]
    if not conns:
        return None
    for conn, _, raw in reader.messages(connections=conns):
        text = reader.deserialize(raw, conn.msgtype).data
        try:
            stored = json.loads(text)
        except json.JSONDecodeError as exc:
            raise _bag_error(
                source, f"topic {METADATA_TOPIC}: metadata is not valid JSON ({exc}); "
                "rewrite the bag with write_log or remove that topic"
            ) from None
        if not isinstance(stored, dict):
            raise _bag_error(source, f"topic {METADATA_TOPIC}: metadata JSON is not an object")
        return stored
    return None


class _Matcher:
    """Per-message name lookup; the index arrays are cached per distinct ``name`` list."""

    def __init__(self, wanted: tuple[str, ...], ignore_others: bool, source: str, topic: str):
        self.wanted = wanted
        self.ignore_others = ignore_others
        self.source = source
        self.topic = topic
        self.cache: dict[tuple[str, ...], np.ndarray] = {}

    def index(self, names: tuple[str, ...], row: int) -> np.ndarray:
        idx = self.cache.get(names)
        if idx is None:
            idx = self._build(names, row)
            self.cache[names] = idx
        return idx

    def _build(self, names: tuple[str, ...], row: int) -> np.ndarray:
        where = f"column 'name', data row {row} (message {row} on {self.topic})"
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise _bag_error(self.source, f"{where}: joint names repeated {dup}; fix the recorder")
        pos = {n: i for i, n in enumerate(names)}
        for n in self.wanted:
            if n not in pos:
                raise _bag_error(
                    self.source,
                    f"{where}: unknown joint {n!r}: this message has no such joint (known "
                    f"joints: {list(names)}); request only joints the robot publishes",
                )
        if not self.ignore_others:
            others = [n for n in names if n not in set(self.wanted)]
            if others:
                raise _bag_error(
                    self.source,
                    f"{where}: unknown joint {others[0]!r} is not one of the log's joints "
                    f"{list(self.wanted)}; pass joint_names=[...] to choose the joints to keep",
                )
        return np.array([pos[n] for n in self.wanted], dtype=np.intp)


def _field(
    values: np.ndarray, idx: np.ndarray, n_names: int, field: str, row: int, source: str,
    topic: str,
) -> np.ndarray:
    if values.shape[0] != n_names:
        raise _bag_error(
            source,
            f"column {field!r}, data row {row} (message {row} on {topic}): {values.shape[0]} "
            f"values for {n_names} names; a JointState array must be empty or match name[]",
        )
    return values[idx]


def read_bag(
    path: Path,
    source: str,
    joint_names: tuple[str, ...] | None,
    time_source: TimeSource,
    topic: str | None,
) -> BagData:
    """Read the JointState messages of a rosbag2 directory, matching joints by name.

    Args:
        path: the bag directory (with ``metadata.yaml``).
        source: the path as the user gave it, for messages.
        joint_names: (n,) joints to keep in this order, ignoring others; None: the stored
            joint names (bag written by :func:`write_bag`) or those of the first message.
        time_source: ``"header"`` (header stamp) or ``"receive"`` (bag receive time).
        topic: the JointState topic; None: the stored one or the only one.

    Returns:
        The arrays; the caller validates them (NaN, time order) and builds the log.

    Raises:
        LogError: unreadable bag, missing topic or joint, inconsistent array lengths.
    """
    from rosbags.highlevel import AnyReader

    try:
        reader_cm = AnyReader([path], default_typestore=_typestore())
        reader_cm.open()
    except Exception as exc:  # rosbags raises several unrelated types for a broken bag
        raise _bag_error(source, f"cannot open ROS 2 bag ({type(exc).__name__}: {exc})") from None
    try:
        return _read_open(reader_cm, source, joint_names, time_source, topic)
    finally:
        reader_cm.close()


def _read_open(
    reader: Any, source: str, joint_names: tuple[str, ...] | None, time_source: TimeSource,
    topic: str | None,
) -> BagData:
    stored = _read_stored(reader, source)
    topic = _choose_topic(reader, topic, stored, source)
    conns = [c for c in reader.connections if c.topic == topic and c.msgtype == JOINT_STATE]

    wanted = joint_names
    if wanted is None and stored is not None and stored.get("joint_state_topic") == topic:
        wanted = tuple(stored.get("joint_names") or ()) or None
    matcher: _Matcher | None = None

    ns: list[int] = []
    recv_ns: list[int] = []
    q_rows: list[np.ndarray] = []
    dq_rows: list[np.ndarray] = []
    ef_rows: list[np.ndarray] = []
    has_dq = has_ef = None  # decided by the first message; later ones must agree
    for row, (conn, recv, raw) in enumerate(reader.messages(connections=conns), start=1):
        msg = reader.deserialize(raw, conn.msgtype)
        names = tuple(msg.name)
        if matcher is None:
            # Without a request or stored names, the first message defines the joints.
            matcher = _Matcher(wanted or names, joint_names is not None, source, topic)
        idx = matcher.index(names, row)
        n_names = len(names)
        q_rows.append(_field(msg.position, idx, n_names, "position", row, source, topic))
        this_dq = len(msg.velocity) > 0
        this_ef = len(msg.effort) > 0
        if has_dq is None:
            has_dq, has_ef = this_dq, this_ef
        for field, has, this in (("velocity", has_dq, this_dq), ("effort", has_ef, this_ef)):
            if has != this:
                raise _bag_error(
                    source,
                    f"column {field!r}, data row {row} (message {row} on {topic}): "
                    f"{'empty' if not this else 'filled'} while message 1 was "
                    f"{'empty' if not has else 'filled'}; a log needs {field} in every "
                    "sample or in none: fix the recorder",
                )
        if has_dq:
            dq_rows.append(_field(msg.velocity, idx, n_names, "velocity", row, source, topic))
        if has_ef:
            ef_rows.append(_field(msg.effort, idx, n_names, "effort", row, source, topic))
        if time_source == "header":
            ns.append(int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec))
        else:
            ns.append(int(recv))
        recv_ns.append(int(recv))

    if matcher is None:
        raise _bag_error(
            source, f"empty log: topic {topic} has no messages (column 'name', data row 1 "
            "missing); record at least one sample"
        )
    t = np.asarray(ns, dtype=np.int64) / 1e9
    extra = _read_extra(reader, stored, topic, source, np.asarray(recv_ns, dtype=np.int64))
    return BagData(
        t=t,
        q=np.vstack(q_rows),
        dq=np.vstack(dq_rows) if has_dq else None,
        effort=np.vstack(ef_rows) if has_ef else None,
        joint_names=matcher.wanted,
        extra=extra,
        stored=stored if stored is not None and stored.get("joint_state_topic") == topic else None,
        topic=topic,
    )


def _read_extra(
    reader: Any, stored: dict | None, topic: str, source: str, ns: np.ndarray
) -> dict[str, np.ndarray]:
    """The extra columns of a bag written by :func:`write_bag`, matched sample by sample."""
    if stored is None or stored.get("joint_state_topic") != topic:
        return {}
    names = list(stored.get("extra_columns") or [])
    if not names:
        return {}
    conns = [c for c in reader.connections if c.topic == EXTRA_TOPIC]
    rows: list[np.ndarray] = []
    recv_ns: list[int] = []
    for row, (conn, recv, raw) in enumerate(reader.messages(connections=conns), start=1):
        data = reader.deserialize(raw, conn.msgtype).data
        if data.shape[0] != len(names):
            raise _bag_error(
                source, f"column {names[0]!r}, data row {row} (message {row} on {EXTRA_TOPIC}): "
                f"{data.shape[0]} values for the {len(names)} extra columns {names}"
            )
        rows.append(data)
        recv_ns.append(int(recv))
    if len(rows) != ns.shape[0]:
        raise _bag_error(
            source, f"column {names[0]!r}, data row {min(len(rows), ns.shape[0]) + 1}: "
            f"{EXTRA_TOPIC} has {len(rows)} messages for {ns.shape[0]} joint states; the "
            "extras belong one per sample: rewrite the bag with write_log"
        )
    # Extras are written at the receive time of their sample: check they still line up.
    bad = np.flatnonzero(np.asarray(recv_ns, dtype=np.int64) != ns)
    if bad.size:
        k = int(bad[0])
        raise _bag_error(
            source, f"column {names[0]!r}, data row {k + 1}: extra message received at "
            f"{recv_ns[k]} ns does not match the joint state received at {int(ns[k])} ns"
        )
    table = np.vstack(rows)
    return {name: np.ascontiguousarray(table[:, j]) for j, name in enumerate(names)}
