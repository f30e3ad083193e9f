"""Joint logs on disk: the one reader and writer of the project.

Formats and how a path is recognised
------------------------------------
==================  ==========================================================================
format name         files
==================  ==========================================================================
``"csv"``           ``run.csv``: header ``t,q1..qn[,dq1..dqn][,tau1..taun | v1..vn][,extras]``
                    and one row per sample; floats are the shortest text that round-trips
                    bit-exactly. Metadata in the sidecar ``run.csv.meta.json``.
``"parquet"``       ``run.parquet`` or ``run.pq``: float64 columns, zstd, the metadata JSON in
                    the schema metadata (key ``joint_log``), each column's unit in its field
                    metadata (key ``unit``).
``"ros2-sqlite3"``  a rosbag2 directory (sqlite3 storage) of ``sensor_msgs/msg/JointState``.
``"ros2-mcap"``     a rosbag2 directory (MCAP storage); see :mod:`ident.rosbag_io` for topics.
==================  ==========================================================================

Reading infers the format: an existing directory that contains ``metadata.yaml`` is a bag
(either storage; a ``.db3``/``.mcap`` file inside such a directory stands for its bag); else
the suffix decides (``.csv``; ``.parquet``/``.pq``; case-insensitive). Writing takes ``fmt``
when given, else the suffix: ``.csv``, ``.parquet``/``.pq``, ``.mcap`` (-> ``"ros2-mcap"``
directory); a sqlite3 bag needs ``fmt="ros2-sqlite3"``. A ``.csv``/``.parquet``/``.pq``/``.mcap``
suffix that contradicts ``fmt`` is refused, and csv/parquet outputs must carry their suffix, so
that every written log reads back by its name alone.

The metadata JSON (sidecar, parquet schema, bag topic ``/joint_log/metadata``) is::

    {"format": "joint_log", "format_version": 1, "joint_names": [...],
     "input_kind": "torque" | "voltage" | null, "columns": [...], "units": {column: unit},
     "metadata": <log.metadata, unchanged>}

plus, in bags, ``"joint_state_topic"`` and ``"extra_columns"``. A log read back has
``metadata`` equal to what was written; the only key a reader adds is ``"effort_map"`` (when
it applies one) and, for a bag not written here, ``"source_topic"`` and ``"time_source"``.

Reading never repairs a log: a NaN, a missing column or a time that goes backwards is a
:class:`~errors.LogError` naming the file, the column and the 1-based data row (header not
counted; in a bag, the JointState message number), and saying what to do. All columns are
float64 in memory; bag times are integer nanoseconds on disk (1 ns round trip; a float64 time
near the Unix epoch has about 0.24 us resolution). Input files are only ever opened for
reading. Every write goes through :func:`atomic_io.atomic_path`.
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from atomic_io import atomic_path, check_writable
from errors import ConfigError, LogError
from ident.log import INPUT_PREFIX, JointLog

FORMATS: tuple[str, ...] = ("csv", "parquet", "ros2-sqlite3", "ros2-mcap")
BAG_FORMATS: dict[str, str] = {"ros2-sqlite3": "sqlite3", "ros2-mcap": "mcap"}
FORMAT_VERSION = 1
SIDECAR_SUFFIX = ".meta.json"
PARQUET_META_KEY = b"joint_log"
# Column names with a meaning; an extra column may not look like one (it would be misread).
_RESERVED = re.compile(r"^(t|q[1-9]\d*|dq[1-9]\d*|tau[1-9]\d*|v[1-9]\d*)$")
_JOINT_COLUMN = re.compile(r"^(q|dq|tau|v)([1-9]\d*)$")


# --------------------------------------------------------------------------- effort map


@dataclass(frozen=True)
class EffortMap:
    """Per-joint affine map from a recorded effort (e.g. motor current, A) to torque (N m).

    ``tau = sign * scale * effort + offset``, applied column by column in the joint order of
    the log that is read (after ``joint_names`` selection).

    Attributes:
        scale: (n,) torque per effort unit (e.g. N m / A, the motor constant times the gear
            ratio), > 0; the direction goes in ``sign``.
        sign: (n,) +1 or -1, the motor's sense relative to the joint's.
        offset: (n,) N m, added after scaling.
    """

    scale: np.ndarray
    sign: np.ndarray
    offset: np.ndarray

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("scale", "sign", "offset"):
            a = np.array(getattr(self, name), dtype=np.float64)  # own copy: the map is frozen
            if a.ndim != 1 or a.shape[0] == 0:
                raise ConfigError(
                    f"EffortMap.{name}: expected a non-empty (n,) array, got shape {a.shape}"
                )
            if not np.all(np.isfinite(a)):
                raise ConfigError(f"EffortMap.{name}: values must be finite, got {a.tolist()}")
            a.setflags(write=False)
            arrays[name] = a
        shapes = {k: v.shape for k, v in arrays.items()}
        if len(set(shapes.values())) != 1:
            raise ConfigError(f"EffortMap: scale, sign and offset must have one shape, got {shapes}")
        if not np.all(np.abs(arrays["sign"]) == 1.0):
            raise ConfigError(f"EffortMap.sign: each entry must be +1 or -1, got {arrays['sign'].tolist()}")
        if not np.all(arrays["scale"] > 0.0):
            raise ConfigError(
                f"EffortMap.scale: each entry must be > 0 (put the direction in sign), got "
                f"{arrays['scale'].tolist()}"
            )
        for name, a in arrays.items():
            object.__setattr__(self, name, a)

    @property
    def n_joints(self) -> int:
        return int(self.scale.shape[0])

    def apply(self, effort: np.ndarray) -> np.ndarray:
        """Torque (N, n) N m from effort (N, n)."""
        return self.sign * self.scale * effort + self.offset

    def to_metadata(self) -> dict[str, Any]:
        """The JSON record stored in ``metadata["effort_map"]`` of a mapped log."""
        return {
            "formula": "tau = sign * scale * effort + offset",
            "scale": self.scale.tolist(),
            "sign": self.sign.tolist(),
            "offset": self.offset.tolist(),
        }


# --------------------------------------------------------------------------- validation


def _column_label(log: JointLog, prefix: str, j: int) -> str:
    return f"column '{prefix}{j + 1}' (joint {log.joint_names[j]!r})"


def _check_shape(source: str, what: str, a: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype.kind not in "fiub":
        raise LogError(
            f"{source}: {what}: values of type {arr.dtype} are not real numbers (data row 1); "
            "store numbers only"
        )
    if arr.shape != shape:
        raise LogError(
            f"{source}: {what}: wrong shape {arr.shape}, expected {shape} (data row 1 onwards); "
            "give one row per sample and one column per joint"
        )
    return arr


def _first_nonfinite(a: np.ndarray) -> tuple[int, int] | None:
    """(row, column) of the first non-finite value of a (N,) or (N, k) array, or None."""
    if a.dtype.kind != "f":
        return None
    ok = np.isfinite(a)
    if ok.all():
        return None
    flat = int(np.argmin(ok.reshape(ok.shape[0], -1), axis=None))
    width = 1 if a.ndim == 1 else a.shape[1]
    return divmod(flat, width)


def validate_log(log: JointLog, source: str) -> None:
    """Check a log against the JointLog contract; raise on the first problem.

    Args:
        log: the log to check.
        source: the file (or other origin) named in messages.

    Raises:
        LogError: empty log, wrong shapes or types, input without kind (or the reverse),
            an extra column named like a joint column, metadata that is not JSON, a NaN or
            infinite value, or a time that is not strictly increasing. The message names
            ``source``, the column and the 1-based data row, and says what to do.
    """
    names = log.joint_names
    if not isinstance(names, tuple) or not names or not all(isinstance(x, str) and x for x in names):
        raise LogError(
            f"{source}: joint_names must be a non-empty tuple of non-empty strings, got {names!r} "
            "(header row); name the actuated joints as in the URDF"
        )
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        raise LogError(f"{source}: joint names repeated {dup} (header row); each joint once")
    t = np.asarray(log.t)
    if t.ndim != 1:
        raise LogError(f"{source}: column 't': wrong shape {t.shape}, expected (N,) (data row 1)")
    N, n = t.shape[0], len(names)
    if N == 0:
        raise LogError(
            f"{source}: empty log: column 't' has no data rows (data row 1 missing); "
            "record at least one sample"
        )
    t = _check_shape(source, "column 't'", t, (N,))
    q = _check_shape(source, "columns 'q1..qn' (q)", log.q, (N, n))
    dq = None if log.dq is None else _check_shape(source, "columns 'dq1..dqn' (dq)", log.dq, (N, n))
    if (log.input is None) != (log.input_kind is None):
        raise LogError(
            f"{source}: input is {'absent' if log.input is None else 'present'} but input_kind "
            f"is {log.input_kind!r} (columns 'tau1'/'v1', header row); give both or neither"
        )
    inp = None
    if log.input is not None:
        if log.input_kind not in INPUT_PREFIX:
            raise LogError(
                f"{source}: input_kind {log.input_kind!r} is unknown (header row); "
                f"use one of {sorted(INPUT_PREFIX)}"
            )
        prefix = INPUT_PREFIX[log.input_kind]
        inp = _check_shape(source, f"columns '{prefix}1..{prefix}n' (input)", log.input, (N, n))
    extras = {}
    for key, col in log.extra.items():
        if not isinstance(key, str) or not key or _RESERVED.match(key):
            raise LogError(
                f"{source}: extra column {key!r} (header row): the name is empty or looks like "
                "a joint column (t, qK, dqK, tauK, vK); rename it, e.g. with a suffix '_ref'"
            )
        extras[key] = _check_shape(source, f"column {key!r}", col, (N,))
    try:
        json.dumps(log.metadata, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise LogError(
            f"{source}: metadata is not strict JSON ({exc}) (header row); use plain lists, "
            "numbers, strings, None instead of numpy values or NaN"
        ) from None

    # Finite values, column by column in file order, first bad row.
    blocks: list[tuple[np.ndarray, Any]] = [(t, lambda j: "column 't'")]
    blocks.append((q, lambda j: _column_label(log, "q", j)))
    if dq is not None:
        blocks.append((dq, lambda j: _column_label(log, "dq", j)))
    if inp is not None:
        blocks.append((inp, lambda j, p=INPUT_PREFIX[log.input_kind]: _column_label(log, p, j)))
    for key, col in extras.items():
        blocks.append((col, lambda j, k=key: f"column {k!r}"))
    for arr, label in blocks:
        bad = _first_nonfinite(arr)
        if bad is not None:
            row, j = bad
            value = arr[row] if arr.ndim == 1 else arr[row, j]
            raise LogError(
                f"{source}: {label(j)}, data row {row + 1}: value {float(value)!r} is not finite "
                "(NaN, inf or empty); fix or drop that sample at the source (the loader "
                "does not interpolate)"
            )

    back = np.flatnonzero(~(np.diff(t) > 0))
    if back.size:
        k = int(back[0]) + 1
        raise LogError(
            f"{source}: column 't', data row {k + 1}: t = {float(t[k])!r} s is not after data row {k}: "
            f"t = {float(t[k - 1])!r} s; time must be strictly increasing: sort, de-duplicate or split "
            "the log at the source"
        )


# --------------------------------------------------------------------------- metadata JSON


def _meta_json(log: JointLog) -> dict[str, Any]:
    """The metadata record stored with a log (see the module docstring)."""
    return {
        "format": "joint_log",
        "format_version": FORMAT_VERSION,
        "joint_names": list(log.joint_names),
        "input_kind": log.input_kind,
        "columns": log.column_names(),
        "units": log.units(),
        "metadata": log.metadata,
    }


def _parse_meta(obj: Any, where: str) -> dict[str, Any]:
    """Check the structure of a stored metadata record."""
    if not isinstance(obj, dict) or obj.get("format") != "joint_log":
        raise LogError(f"{where}: not a joint-log metadata record (no \"format\": \"joint_log\")")
    if obj.get("format_version") != FORMAT_VERSION:
        raise LogError(
            f"{where}: metadata format_version {obj.get('format_version')!r}, this reader knows "
            f"{FORMAT_VERSION}; convert the log with the version that wrote it"
        )
    names = obj.get("joint_names")
    if not isinstance(names, list) or not names or not all(isinstance(x, str) for x in names):
        raise LogError(f"{where}: metadata 'joint_names' must be a non-empty list of strings")
    if obj.get("input_kind") not in (None, *INPUT_PREFIX):
        raise LogError(f"{where}: metadata 'input_kind' {obj.get('input_kind')!r} is unknown")
    if not isinstance(obj.get("metadata"), dict):
        raise LogError(f"{where}: metadata 'metadata' must be an object")
    return obj


def _loads_meta(text: str | bytes, where: str) -> dict[str, Any]:
    try:
        obj = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise LogError(f"{where}: metadata is not valid JSON ({exc}); fix or delete it") from None
    return _parse_meta(obj, where)


# --------------------------------------------------------------------------- format inference


def sidecar_path(path: str | Path) -> Path:
    """The metadata sidecar of a CSV log: ``run.csv`` -> ``run.csv.meta.json``."""
    p = Path(path)
    return p.with_name(p.name + SIDECAR_SUFFIX)


def _suffix_format(p: Path) -> str | None:
    suffix = p.suffix.lower()
    return {".csv": "csv", ".parquet": "parquet", ".pq": "parquet", ".mcap": "ros2-mcap"}.get(suffix)


def infer_format(path: str | Path, fmt: str | None = None, *, writing: bool = False) -> str:
    """The format name of ``path`` by the rule of the module docstring.

    Args:
        path: a log file or bag directory.
        fmt: an explicit format name (writing only).
        writing: infer for an output (the path need not exist).

    Raises:
        ConfigError: unknown ``fmt``, or one that contradicts the suffix.
        LogError: (reading) the path does not exist or is not a recognised log.
    """
    p = Path(path)
    if writing:
        by_suffix = _suffix_format(p)
        if fmt is None:
            if by_suffix is None:
                raise ConfigError(
                    f"{p}: cannot tell the log format from the suffix {p.suffix!r}; use .csv, "
                    f".parquet, .pq or .mcap, or pass fmt= one of {list(FORMATS)}"
                )
            return by_suffix
        if fmt not in FORMATS:
            raise ConfigError(f"{p}: unknown log format {fmt!r}; use one of {list(FORMATS)}")
        if by_suffix is not None and by_suffix != fmt:
            raise ConfigError(
                f"{p}: suffix {p.suffix!r} means {by_suffix!r}, but fmt={fmt!r}; make them agree"
            )
        if fmt in ("csv", "parquet") and by_suffix != fmt:
            raise ConfigError(f"{p}: a {fmt} log needs the suffix {'.csv' if fmt == 'csv' else '.parquet'}")
        return fmt
    if fmt is not None:
        raise ConfigError("fmt is for writing; readers infer the format from the path")
    found, where = _reading_format(p)
    if found != "ros2":
        return found
    text = (where / "metadata.yaml").read_text(encoding="utf-8", errors="replace")
    m = re.search(r"storage_identifier:\s*['\"]?(\w+)", text)
    storage = m.group(1) if m else "sqlite3"  # rosbag2 before storage plugins: sqlite3
    return f"ros2-{storage}"


def _reading_format(p: Path) -> tuple[str, Path]:
    """(format, path to open) for an input; bag formats are reported as ``"ros2"``."""
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return "ros2", p
        raise LogError(
            f"{p}: a directory without metadata.yaml is not a ROS 2 bag; give the bag "
            "directory, a .csv or a .parquet file"
        )
    if not p.exists():
        raise LogError(f"{p}: no such file or directory; check the log path")
    if p.suffix.lower() in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
        return "ros2", p.parent
    by_suffix = _suffix_format(p)
    if by_suffix in ("csv", "parquet"):
        return by_suffix, p
    raise LogError(
        f"{p}: cannot tell the log format from {p.suffix!r}; readable are .csv, .parquet/.pq "
        "and ROS 2 bag directories (with metadata.yaml)"
    )


# --------------------------------------------------------------------------- columns -> arrays


@dataclass(frozen=True)
class _Layout:
    """Which file columns hold what."""

    n: int
    has_dq: bool
    input_kind: str | None
    extras: tuple[str, ...]


def _layout(columns: Sequence[str], source: str) -> _Layout:
    """Classify file columns into t, q, dq, input and extras; raise on a malformed header."""
    present = ", ".join(columns) if columns else "none"
    dup = sorted({c for c in columns if list(columns).count(c) > 1})
    if dup:
        raise LogError(
            f"{source}: header row: columns repeated {dup} (columns present: {present}); "
            "name each column once"
        )
    if "t" not in columns:
        raise LogError(
            f"{source}: header row: missing column 't' (columns present: {present}); add the "
            "sample times in s as column 't'"
        )
    idx: dict[str, list[int]] = {"q": [], "dq": [], "tau": [], "v": []}
    extras = []
    for c in columns:
        m = _JOINT_COLUMN.match(c)
        if m:
            idx[m.group(1)].append(int(m.group(2)))
        elif c != "t":
            extras.append(c)
    n = max(idx["q"], default=0)
    if n == 0:
        raise LogError(
            f"{source}: header row: missing column 'q1' (columns present: {present}); a log "
            "needs joint angles q1..qn"
        )
    if idx["tau"] and idx["v"]:
        raise LogError(
            f"{source}: header row: mixed tau and v columns ('tau{min(idx['tau'])}' and "
            f"'v{min(idx['v'])}'; columns present: {present}); a log holds torque or voltage, "
            "never both: split it into two logs"
        )
    for prefix in ("q", "dq", "tau", "v"):
        got = set(idx[prefix])
        if not got:
            continue
        for k in range(1, max(n, max(got)) + 1):
            if k not in got:
                raise LogError(
                    f"{source}: header row: missing column '{prefix}{k}' (columns present: "
                    f"{present}); give {prefix}1..{prefix}{n} for all {n} joints"
                )
        if max(got) > n:
            raise LogError(
                f"{source}: header row: column '{prefix}{max(got)}' has no 'q{max(got)}' "
                f"(columns present: {present}); every joint needs its angle column"
            )
    kind = "torque" if idx["tau"] else "voltage" if idx["v"] else None
    return _Layout(n=n, has_dq=bool(idx["dq"]), input_kind=kind, extras=tuple(extras))


def _fill(out: np.ndarray, col: pa.ChunkedArray, name: str, source: str) -> None:
    """Copy one arrow column into ``out`` ((N,) view), chunk by chunk: the only copy made."""
    typ = col.type
    if not (pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ)):
        raise LogError(
            f"{source}: column {name!r}, data row 1: values of type {typ} are not numbers; "
            "store numbers only"
        )
    if col.null_count:
        row = int(np.argmax(col.is_null().to_numpy(zero_copy_only=False))) + 1
        raise LogError(
            f"{source}: column {name!r}, data row {row}: value is missing (empty, NaN or NA); "
            "fix or drop that sample at the source (the loader does not interpolate)"
        )
    start = 0
    for chunk in col.chunks:
        m = len(chunk)
        out[start:start + m] = chunk.to_numpy(zero_copy_only=False)
        start += m


def _columns_to_log(
    cols: dict[str, pa.ChunkedArray], N: int, layout: _Layout, names: tuple[str, ...],
    kind: str | None, metadata: dict[str, Any], source: str,
) -> JointLog:
    """Build a JointLog from N-row arrow columns, popping (freeing) each once copied."""
    n = layout.n

    def vector(name: str) -> np.ndarray:
        out = np.empty(N, dtype=np.float64)
        _fill(out, cols.pop(name), name, source)
        return out

    def matrix(prefix: str) -> np.ndarray:
        out = np.empty((N, n), dtype=np.float64)
        for j in range(n):
            _fill(out[:, j], cols.pop(f"{prefix}{j + 1}"), f"{prefix}{j + 1}", source)
        return out

    t = vector("t")
    q = matrix("q")
    dq = matrix("dq") if layout.has_dq else None
    inp = matrix(INPUT_PREFIX[layout.input_kind]) if layout.input_kind else None
    extra = {name: vector(name) for name in layout.extras}
    return JointLog(t=t, q=q, joint_names=names, input=inp, input_kind=kind, dq=dq,
                    extra=extra, metadata=metadata)


def _stored_names(stored: dict[str, Any] | None, layout: _Layout, where: str,
                  columns: Sequence[str]) -> tuple[tuple[str, ...] | None, dict[str, Any]]:
    """Joint names and log metadata from a stored record, checked against the file's columns."""
    if stored is None:
        return None, {}
    names = tuple(stored["joint_names"])
    if len(names) != layout.n:
        raise LogError(
            f"{where}: header row: metadata lists {len(names)} joints {list(names)} but the file "
            f"has q1..q{layout.n}; the metadata belongs to another log: fix or delete it"
        )
    if stored["input_kind"] != layout.input_kind:
        raise LogError(
            f"{where}: header row: metadata says input_kind {stored['input_kind']!r} but the "
            f"columns say {layout.input_kind!r}; the metadata belongs to another log"
        )
    listed = stored.get("columns")
    if isinstance(listed, list) and sorted(listed) != sorted(columns):
        missing = sorted(set(listed) - set(columns)) or sorted(set(columns) - set(listed))
        raise LogError(
            f"{where}: header row: metadata columns and file columns differ at column "
            f"{missing[0]!r} (columns present: {', '.join(columns)}); the metadata belongs to "
            "another version of this log: fix or delete it"
        )
    return names, stored["metadata"]


# --------------------------------------------------------------------------- CSV


def _csv_header(path: Path) -> list[str]:
    """The header row, read with the csv module so quoted names work."""
    with open(path, "r", encoding="utf-8-sig", newline="") as f:
        line = f.readline()
    if not line.strip():
        raise LogError(
            f"{path}: empty log: no header row (missing column 't'); a CSV log starts with "
            "'t,q1,...'"
        )
    # Names exactly as pyarrow will see them (no stripping), so the two agree.
    return next(csv.reader([line.rstrip("\r\n")]))


def _locate_csv_problem(path: Path, header: list[str]) -> str | None:
    """Slow scan, only after pyarrow failed: the first bad cell as 'column .., data row ..'."""
    with open(path, "r", encoding="utf-8-sig", newline="") as f:
        reader = csv.reader(f)
        next(reader, None)
        for row, cells in enumerate(reader, start=1):
            if len(cells) != len(header):
                col = header[len(cells)] if len(cells) < len(header) else f"#{len(cells)} (no header)"
                return (f"column {col!r}, data row {row}: {len(cells)} cells for "
                        f"{len(header)} columns; every row needs one value per column")
            for name, cell in zip(header, cells):
                try:
                    float(cell)
                except ValueError:
                    return (f"column {name!r}, data row {row}: {cell!r} is not a number; "
                            "store numbers only")
    return None


def _read_csv(path: Path, header: list[str]) -> pa.Table:
    """All columns as float64, parsed by pyarrow (multithreaded, no Python loop)."""
    try:
        table = pacsv.read_csv(
            path,
            read_options=pacsv.ReadOptions(use_threads=True),
            convert_options=pacsv.ConvertOptions(
                column_types={c: pa.float64() for c in header}, strings_can_be_null=False
            ),
        )
    except pa.ArrowInvalid as exc:
        where = _locate_csv_problem(path, header) or f"({exc})"
        raise LogError(f"{path}: {where}") from None
    return table


def _write_csv_rows(table: pa.Table, tmp: Path) -> None:
    """Header by the csv module (plain, quoted only when needed), rows by pyarrow."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(table.column_names)
    with open(tmp, "wb") as f:
        f.write(buf.getvalue().encode("utf-8"))
        # Arrow prints the shortest decimal that parses back to the same double.
        pacsv.write_csv(table, f, pacsv.WriteOptions(include_header=False, quoting_style="needed"))


# --------------------------------------------------------------------------- writing


def _table(log: JointLog, with_units: bool) -> pa.Table:
    """The log as a float64 arrow table, columns in file order."""
    units = log.units()
    fields, arrays = [], []
    for name, col in log.columns().items():
        meta = {b"unit": units.get(name, "").encode()} if with_units else None
        fields.append(pa.field(name, pa.float64(), nullable=False, metadata=meta))
        arrays.append(pa.array(np.asarray(col, dtype=np.float64)))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def write_log(log: JointLog, path: str | Path, *, fmt: str | None = None, overwrite: bool = False) -> Path:
    """Write a log atomically in one of :data:`FORMATS`.

    Args:
        log: a valid log (checked with :func:`validate_log` first).
        path: output file (csv, parquet) or bag directory; see the module docstring for how
            the format follows from ``path`` and ``fmt``.
        fmt: ``"csv"``, ``"parquet"``, ``"ros2-sqlite3"`` or ``"ros2-mcap"``; None: by suffix.
        overwrite: replace an existing output (a CSV's sidecar too).

    Returns:
        ``path`` as a Path.

    Raises:
        OutputExistsError: the output (or a CSV's sidecar) exists and ``overwrite`` is False.
        LogError: the log is not valid (or, for bags, its times do not fit integer ns).
        ConfigError: unknown or contradictory format.
    """
    p = Path(path)
    fmt = infer_format(p, fmt, writing=True)
    validate_log(log, str(p))
    meta = _meta_json(log)
    if fmt == "csv":
        side = sidecar_path(p)
        check_writable(p, overwrite)  # both refused before either is written
        check_writable(side, overwrite)
        text = json.dumps(meta, indent=2, allow_nan=False) + "\n"
        with atomic_path(p, overwrite) as tmp:
            _write_csv_rows(_table(log, with_units=False), tmp)
            # The sidecar lands first: a reader never sees the new CSV with an old sidecar.
            with atomic_path(side, overwrite) as tmp_side:
                tmp_side.write_text(text, encoding="utf-8")
    elif fmt == "parquet":
        table = _table(log, with_units=True)
        text = json.dumps(meta, allow_nan=False).encode()
        table = table.replace_schema_metadata({PARQUET_META_KEY: text})
        with atomic_path(p, overwrite) as tmp:
            pq.write_table(table, tmp, compression="zstd")
    else:
        from ident import rosbag_io

        rosbag_io.stamps_ns(np.asarray(log.t, dtype=np.float64), str(p))  # refuse before writing
        meta["joint_state_topic"] = rosbag_io.JOINT_STATE_TOPIC
        meta["extra_columns"] = list(log.extra)
        data = rosbag_io.BagData(
            t=np.asarray(log.t, dtype=np.float64), q=log.q, dq=log.dq, effort=log.input,
            joint_names=log.joint_names, extra=log.extra, stored=meta,
            topic=rosbag_io.JOINT_STATE_TOPIC,
        )
        with atomic_path(p, overwrite, directory=True) as tmp:
            rosbag_io.write_bag(tmp, data, BAG_FORMATS[fmt], str(p))  # type: ignore[arg-type]
    return p


# --------------------------------------------------------------------------- reading


def _check_options(joint_names: Sequence[str] | None, input_kind: str | None,
                   effort_map: EffortMap | None, time_source: str) -> tuple[str, ...] | None:
    if input_kind not in (None, *INPUT_PREFIX):
        raise ConfigError(f"input_kind {input_kind!r} is unknown; use one of {sorted(INPUT_PREFIX)}")
    if time_source not in ("header", "receive"):
        raise ConfigError(f"time_source {time_source!r} is unknown; use 'header' or 'receive'")
    if effort_map is not None and input_kind == "voltage":
        raise ConfigError("an effort map yields torque; it cannot be combined with input_kind='voltage'")
    if joint_names is None:
        return None
    if isinstance(joint_names, str) or not all(isinstance(x, str) for x in joint_names):
        raise ConfigError(f"joint_names must be a sequence of joint-name strings, got {joint_names!r}")
    names = tuple(joint_names)
    if not names or len(set(names)) != len(names):
        raise ConfigError(f"joint_names must be non-empty and without repeats, got {list(names)}")
    return names


def _select(log: JointLog, names: tuple[str, ...], source: str) -> JointLog:
    """The log restricted to ``names``, in that order (no copy when nothing changes)."""
    if names == log.joint_names:
        return log
    known = {x: j for j, x in enumerate(log.joint_names)}
    for x in names:
        if x not in known:
            raise LogError(
                f"{source}: header row, column 'joint_names': unknown joint name {x!r}; the "
                f"log's joints are {list(log.joint_names)}: request only those"
            )
    idx = [known[x] for x in names]
    pick = lambda a: None if a is None else a[:, idx]  # noqa: E731
    return replace(log, q=pick(log.q), dq=pick(log.dq), input=pick(log.input), joint_names=names)


def _finish(
    log: JointLog, source: str, *, names_known: bool, kind_known: bool,
    joint_names: tuple[str, ...] | None, input_kind: str | None, effort_map: EffortMap | None,
) -> JointLog:
    """Shared by every format: validate, resolve kind and joint names, apply the effort map."""
    validate_log(log, source)  # on the file's own columns, so messages match the file
    if log.input is not None:
        if kind_known and input_kind is not None and input_kind != log.input_kind:
            raise LogError(
                f"{source}: header row: the log's input is {log.input_kind} (columns "
                f"'{INPUT_PREFIX[log.input_kind]}1..'), not {input_kind}; drop input_kind= or "
                "read another log"
            )
        if not kind_known:
            log = replace(log, input_kind=input_kind or "torque")
    if joint_names is not None:
        if names_known:
            log = _select(log, joint_names, source)
        elif len(joint_names) != log.n_joints:
            raise LogError(
                f"{source}: header row: the file has {log.n_joints} joints (columns "
                f"'q1'..'q{log.n_joints}', no metadata with names) but joint_names lists "
                f"{len(joint_names)}: give one name per q column"
            )
        else:
            log = replace(log, joint_names=joint_names)
    if effort_map is not None:
        log = _apply_effort_map(log, effort_map, source)
    return log


def _apply_effort_map(log: JointLog, em: EffortMap, source: str) -> JointLog:
    if "effort_map" in log.metadata:
        raise LogError(
            f"{source}: header row: metadata['effort_map'] says an effort map was applied "
            "already; read this log without effort_map="
        )
    if log.input is None:
        raise LogError(
            f"{source}: header row: effort_map given but the log has no effort/input columns "
            "('tau1..'); read it without effort_map="
        )
    if log.input_kind != "torque":
        raise LogError(
            f"{source}: header row: effort_map given but the input is {log.input_kind} "
            f"(columns '{INPUT_PREFIX[log.input_kind]}1..'); an effort map turns current into torque"
        )
    if em.n_joints != log.n_joints:
        raise ConfigError(
            f"{source}: effort map has {em.n_joints} joints, the log {log.n_joints} "
            f"{list(log.joint_names)}; give one scale/sign/offset per joint in that order"
        )
    tau = em.apply(log.input)
    bad = _first_nonfinite(tau)
    if bad is not None:
        raise LogError(
            f"{source}: column 'tau{bad[1] + 1}', data row {bad[0] + 1}: the effort map gives a "
            "non-finite torque; check scale and offset"
        )
    return replace(log, input=tau, input_kind="torque",
                   metadata={**log.metadata, "effort_map": em.to_metadata()})


def _raw_table_log(path: Path, fmt: str) -> tuple[JointLog, bool]:
    """(log with the file's own columns, joint names known) for csv and parquet."""
    source = str(path)
    if fmt == "csv":
        side = sidecar_path(path)
        stored = _loads_meta(side.read_bytes(), str(side)) if side.is_file() else None
        where = str(side) if stored is not None else source
        columns = _csv_header(path)
    else:
        try:
            schema = pq.read_schema(path)
        except (pa.ArrowInvalid, OSError) as exc:
            raise LogError(f"{path}: not a readable parquet file ({exc})") from None
        raw = (schema.metadata or {}).get(PARQUET_META_KEY)
        stored = _loads_meta(raw, f"{path} (schema metadata)") if raw is not None else None
        where = source
        columns = list(schema.names)
    # Header problems first (they list the columns present), before parsing any data.
    layout = _layout(columns, source)
    names, metadata = _stored_names(stored, layout, where, columns)
    if fmt == "csv":
        table = _read_csv(path, columns)
    else:
        try:
            table = pq.read_table(path)
        except (pa.ArrowInvalid, OSError) as exc:
            raise LogError(f"{path}: parquet data not readable ({exc})") from None
    N = table.num_rows
    cols = {name: table.column(name) for name in table.column_names}
    del table  # `cols` holds the only references now, so each column is freed once copied
    generic = tuple(f"q{j + 1}" for j in range(layout.n))
    log = _columns_to_log(cols, N, layout, names or generic, layout.input_kind, metadata, source)
    return log, names is not None


def read_log(
    path: str | Path,
    joint_names: Sequence[str] | None = None,
    *,
    input_kind: str | None = None,
    effort_map: EffortMap | None = None,
    time_source: str = "header",
    topic: str | None = None,
) -> JointLog:
    """Read and validate a joint log (csv, parquet or ROS 2 bag).

    Args:
        path: a ``.csv``/``.parquet``/``.pq`` file or a rosbag2 directory.
        joint_names: (n,) joints to return, in this order. With stored names (metadata,
            bag messages) joints are picked by name and others dropped; for a CSV without
            sidecar it names the q columns (one name each). None: the stored names, the
            names of the first bag message, or ``q1..qn``.
        input_kind: what a bag's ``effort`` is (``"torque"`` by default, or ``"voltage"``);
            for files that say it themselves it must agree.
        effort_map: turn a recorded effort (motor current) into torque; recorded in
            ``metadata["effort_map"]``.
        time_source: bags only: ``"header"`` stamps or ``"receive"`` (bag) times.
        topic: bags only: the JointState topic when there are several.

    Returns:
        The log; t (N,) s, q (N, n) rad, dq (N, n) rad/s or None, input (N, n) or None.

    Raises:
        LogError: the file is not a valid log (message: file, column, data row, remedy).
        ConfigError: invalid arguments.
    """
    p = Path(path)
    names = _check_options(joint_names, input_kind, effort_map, time_source)
    fmt, open_path = _reading_format(p)
    source = str(p)
    if fmt != "ros2":
        if time_source != "header" or topic is not None:
            raise ConfigError(f"{p}: time_source= and topic= apply to ROS 2 bags only")
        log, names_known = _raw_table_log(open_path, fmt)
        return _finish(log, source, names_known=names_known, kind_known=True,
                       joint_names=names, input_kind=input_kind, effort_map=effort_map)

    from ident import rosbag_io

    bag = rosbag_io.read_bag(open_path, source, names, time_source, topic)  # type: ignore[arg-type]
    if bag.stored is not None:
        stored = _parse_meta(bag.stored, f"{p} (topic {rosbag_io.METADATA_TOPIC})")
        kind, kind_known, metadata = stored["input_kind"], True, stored["metadata"]
        if (kind is None) != (bag.effort is None):
            raise LogError(
                f"{p}: column 'effort', data row 1: metadata says input_kind {kind!r} but the "
                f"messages {'carry' if bag.effort is not None else 'lack'} effort; the metadata "
                "belongs to another log"
            )
    else:
        kind, kind_known = ("torque" if bag.effort is not None else None), False
        metadata = {"source_topic": bag.topic, "time_source": time_source}
    log = JointLog(t=bag.t, q=bag.q, joint_names=bag.joint_names, input=bag.effort,
                   input_kind=kind, dq=bag.dq, extra=bag.extra, metadata=metadata)
    # Bag joints are already matched by name: selection is the identity here.
    return _finish(log, source, names_known=True, kind_known=kind_known,
                   joint_names=names, input_kind=input_kind, effort_map=effort_map)


def read_logs(paths: Iterable[str | Path], **kwargs: Any) -> list[JointLog]:
    """:func:`read_log` on each path with the same keyword arguments, in order."""
    return [read_log(p, **kwargs) for p in paths]
