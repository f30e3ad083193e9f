"""Joint-log files: exact round trips, bag name matching, effort maps, errors, atomic writes."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from errors import ConfigError, LogError, OutputExistsError
from ident import log_files, rosbag_io
from ident.log import JointLog
from ident.log_files import (
    EffortMap,
    infer_format,
    read_log,
    read_logs,
    sidecar_path,
    validate_log,
    write_log,
)

NAMES = ("shoulder", "elbow", "wrist")
# (format name, output name): the sqlite3 bag has no telling suffix, so it needs fmt=.
OUTPUTS = [("csv", "run.csv"), ("parquet", "run.parquet"), ("ros2-mcap", "run.mcap"),
           ("ros2-sqlite3", "run_bag")]
BAGS = ("ros2-mcap", "ros2-sqlite3")


def make_log(n_samples: int = 25, kind: str | None = "torque", with_dq: bool = True,
             extras: bool = True, seed: int = 0) -> JointLog:
    """A synthetic log with uneven sampling and values that use all 53 mantissa bits."""
    rng = np.random.default_rng(seed)
    t = 0.25 + np.cumsum(rng.uniform(1e-3, 3e-3, n_samples))  # not on whole nanoseconds
    n = len(NAMES)
    return JointLog(
        t=t,
        q=rng.standard_normal((n_samples, n)),
        joint_names=NAMES,
        input=None if kind is None else rng.standard_normal((n_samples, n)) * 7.0,
        input_kind=kind,
        dq=rng.standard_normal((n_samples, n)) if with_dq else None,
        extra={"x_ref": rng.standard_normal(n_samples), "y_ref": rng.uniform(-1, 1, n_samples)}
        if extras else {},
        metadata={"sample_period": 0.002, "source": "test", "units": {"x_ref": "m", "y_ref": "m"},
                  "params": {"m": [1.5, 0.1], "nested": {"ok": True}}, "input_hold": "zoh"},
    )


def write(log: JointLog, tmp_path: Path, fmt: str, name: str, **kw) -> Path:
    return write_log(log, tmp_path / name, fmt=fmt if fmt in BAGS else None, **kw)


def digest(path: Path) -> str:
    """Hash of a file, or of every file (name and bytes) of a directory."""
    h = hashlib.sha256()
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    for f in files:
        if f.is_file():
            h.update(str(f.relative_to(path.parent)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def assert_same(got: JointLog, want: JointLog, bag: bool) -> None:
    assert got.joint_names == want.joint_names
    assert got.input_kind == want.input_kind
    if bag:
        assert np.max(np.abs(got.t - want.t)) <= 1e-9  # bags store integer ns
    else:
        assert got.t.tobytes() == want.t.tobytes()
    for a, b in ((got.q, want.q), (got.dq, want.dq), (got.input, want.input)):
        assert (a is None) == (b is None)
        if a is not None:
            assert a.dtype == np.float64 and a.tobytes() == np.ascontiguousarray(b).tobytes()
    assert list(got.extra) == list(want.extra)
    for key in want.extra:
        assert got.extra[key].tobytes() == want.extra[key].tobytes()
    assert got.metadata == want.metadata


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize("fmt,name", OUTPUTS)
@pytest.mark.parametrize("kind,with_dq,extras", [("torque", True, True), ("voltage", False, True),
                                                 ("torque", False, False), (None, True, False)])
def test_every_format_round_trips_exactly(tmp_path, fmt, name, kind, with_dq, extras):
    log = make_log(kind=kind, with_dq=with_dq, extras=extras)
    path = write(log, tmp_path, fmt, name)
    assert_same(read_log(path), log, bag=fmt in BAGS)


@pytest.mark.parametrize("fmt,name", OUTPUTS)
def test_written_log_rewritten_from_its_reading_is_identical(tmp_path, fmt, name):
    first = read_log(write(make_log(), tmp_path, fmt, name))
    second = read_log(write(first, tmp_path / "again", fmt, name))
    assert_same(second, first, bag=False)  # once on whole ns, bag times are stable too


def test_csv_floats_round_trip_bit_exactly_for_extreme_values(tmp_path):
    rng = np.random.default_rng(3)
    bits = rng.integers(0, 2**63, 5000, dtype=np.uint64).view(np.float64)
    values = np.concatenate([bits[np.isfinite(bits)][:4000],
                             [0.0, -0.0, 5e-324, 1.7976931348623157e308, 0.1, 1 / 3]])
    N = values.shape[0]
    log = JointLog(t=np.arange(N, dtype=np.float64) * 0.1 + 1e-7, q=values[:, None],
                   joint_names=("j",), extra={"w": values[::-1].copy()})
    got = read_log(write_log(log, tmp_path / "x.csv"))
    assert got.q.tobytes() == log.q.tobytes()
    assert got.t.tobytes() == log.t.tobytes()
    assert got.extra["w"].tobytes() == log.extra["w"].tobytes()


def test_csv_is_plain_text_that_numpy_reads_as_is(tmp_path):
    log = make_log(extras=False)
    path = write_log(log, tmp_path / "run.csv")
    header = path.read_text().splitlines()[0]
    assert header == "t,q1,q2,q3,dq1,dq2,dq3,tau1,tau2,tau3"
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert table.shape == (25, 10)
    assert table[:, 1:4].tobytes() == log.q.tobytes()


def test_parquet_columns_carry_their_units(tmp_path):
    import pyarrow.parquet as pq

    path = write_log(make_log(kind="voltage"), tmp_path / "run.pq")
    schema = pq.read_schema(path)
    assert schema.field("v2").metadata[b"unit"] == b"V"
    assert schema.field("x_ref").metadata[b"unit"] == b"m"
    assert schema.field("t").metadata[b"unit"] == b"s"


def test_csv_without_sidecar_reads_with_generic_or_given_names(tmp_path):
    log = make_log()
    path = write_log(log, tmp_path / "run.csv")
    sidecar_path(path).unlink()
    plain = read_log(path)
    assert plain.joint_names == ("q1", "q2", "q3")
    assert plain.metadata == {}
    assert plain.q.tobytes() == log.q.tobytes() and plain.input_kind == "torque"
    assert list(plain.extra) == ["x_ref", "y_ref"]
    named = read_log(path, joint_names=NAMES)
    assert named.joint_names == NAMES
    with pytest.raises(LogError, match=r"run\.csv.*3 joints.*lists 2"):
        read_log(path, joint_names=NAMES[:2])


def test_joint_names_select_and_reorder_stored_joints(tmp_path):
    log = make_log()
    for fmt, name in OUTPUTS:
        got = read_log(write(log, tmp_path, fmt, name), joint_names=("wrist", "shoulder"))
        assert got.joint_names == ("wrist", "shoulder")
        assert got.q.tobytes() == np.ascontiguousarray(log.q[:, [2, 0]]).tobytes()
        assert got.input.tobytes() == np.ascontiguousarray(log.input[:, [2, 0]]).tobytes()


def test_read_logs_reads_every_path_in_order(tmp_path):
    a = write_log(make_log(seed=1), tmp_path / "a.csv")
    b = write_log(make_log(seed=2), tmp_path / "b.parquet")
    logs = read_logs([a, b], joint_names=("elbow",))
    assert [x.joint_names for x in logs] == [("elbow",), ("elbow",)]
    assert logs[1].q[:, 0].tobytes() == make_log(seed=2).q[:, 1].tobytes()


# ------------------------------------------------------------------ foreign bags


def write_foreign_bag(path: Path, messages: list[dict], storage: str = "sqlite3") -> Path:
    """A bag as a robot records it: JointState only, per-message names, no metadata topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection("/robot/joint_states", rosbag_io.JOINT_STATE, typestore=ts)
        for m in messages:
            sec, nanosec = divmod(m["stamp"], 10**9)
            msg = T[rosbag_io.JOINT_STATE](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=""),
                name=list(m["name"]),
                position=np.asarray(m["position"], dtype=np.float64),
                velocity=np.asarray(m.get("velocity", []), dtype=np.float64),
                effort=np.asarray(m.get("effort", []), dtype=np.float64),
            )
            writer.write(conn, m.get("recv", m["stamp"]), ts.serialize_cdr(msg, rosbag_io.JOINT_STATE))
    return path


def shuffled_messages(log: JointLog, extra_joint: bool, with_velocity: bool = True,
                      recv_delay_ns: int = 0) -> list[dict]:
    """One message per sample, joints in a different order each time, maybe a gripper too."""
    rng = np.random.default_rng(7)
    msgs = []
    for k in range(log.n_samples):
        names = list(log.joint_names) + (["gripper"] if extra_joint else [])
        order = rng.permutation(len(names))
        pos = np.append(log.q[k], 0.04)[: len(names)]
        vel = np.append(log.dq[k], 0.0)[: len(names)]
        eff = np.append(log.input[k], 1.0)[: len(names)]
        stamp = int(round(log.t[k] * 1e9))
        msgs.append({"stamp": stamp, "recv": stamp + recv_delay_ns + 1000 * k,
                     "name": [names[i] for i in order], "position": pos[order],
                     "velocity": vel[order] if with_velocity else [], "effort": eff[order]})
    return msgs


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_bag_messages_with_shuffled_names_and_an_extra_joint_are_matched_by_name(tmp_path, storage):
    log = make_log(extras=False)
    bag = write_foreign_bag(tmp_path / "robot_bag", shuffled_messages(log, extra_joint=True), storage)
    got = read_log(bag, joint_names=NAMES)
    assert got.joint_names == NAMES
    assert got.q.tobytes() == log.q.tobytes()
    assert got.dq.tobytes() == log.dq.tobytes()
    assert got.input.tobytes() == log.input.tobytes() and got.input_kind == "torque"
    assert got.metadata == {"source_topic": "/robot/joint_states", "time_source": "header"}
    assert np.max(np.abs(got.t - log.t)) <= 1e-9


def test_bag_without_joint_names_takes_the_joints_of_the_first_message(tmp_path):
    log = make_log(extras=False)
    msgs = shuffled_messages(log, extra_joint=False)
    got = read_log(write_foreign_bag(tmp_path / "b", msgs))
    assert set(got.joint_names) == set(NAMES) and got.joint_names == tuple(msgs[0]["name"])
    j = got.joint_names.index("elbow")
    assert got.q[:, j].tobytes() == log.q[:, 1].tobytes()


def test_bag_message_with_an_unrequested_joint_fails_without_joint_names(tmp_path):
    log = make_log(extras=False)
    msgs = shuffled_messages(log, extra_joint=False)
    msgs[4] = shuffled_messages(log, extra_joint=True)[4]
    with pytest.raises(LogError, match=r"robot_bag.*'name'.*data row 5.*'gripper'.*joint_names"):
        read_log(write_foreign_bag(tmp_path / "robot_bag", msgs))


def test_bag_missing_a_requested_joint_names_that_joint(tmp_path):
    bag = write_foreign_bag(tmp_path / "robot_bag", shuffled_messages(make_log(), extra_joint=False))
    with pytest.raises(LogError) as err:
        read_log(bag, joint_names=("shoulder", "hand"))
    msg = str(err.value)
    assert "robot_bag" in msg and "'hand'" in msg and "data row 1" in msg and "'name'" in msg
    assert "elbow" in msg  # lists the known joints


def test_bag_with_empty_velocity_arrays_gives_dq_none(tmp_path):
    log = make_log(extras=False)
    msgs = shuffled_messages(log, extra_joint=False, with_velocity=False)
    for m in msgs:
        m["effort"] = []
    got = read_log(write_foreign_bag(tmp_path / "b", msgs), joint_names=NAMES)
    assert got.dq is None and got.input is None and got.input_kind is None
    assert got.q.tobytes() == log.q.tobytes()


def test_bag_with_velocity_in_only_some_messages_is_refused(tmp_path):
    msgs = shuffled_messages(make_log(), extra_joint=False)
    msgs[2]["velocity"] = []
    with pytest.raises(LogError, match=r"robot_bag.*'velocity', data row 3.*empty"):
        read_log(write_foreign_bag(tmp_path / "robot_bag", msgs), joint_names=NAMES)


def test_bag_time_comes_from_header_stamps_or_receive_times(tmp_path):
    log = make_log(extras=False)
    bag = write_foreign_bag(tmp_path / "b", shuffled_messages(log, False, recv_delay_ns=5_000_000))
    header = read_log(bag, joint_names=NAMES)
    receive = read_log(bag, joint_names=NAMES, time_source="receive")
    assert np.max(np.abs(header.t - log.t)) <= 1e-9
    expected = (np.rint(log.t * 1e9).astype(np.int64) + 5_000_000 + 1000 * np.arange(25)) / 1e9
    assert receive.t.tobytes() == expected.tobytes()
    assert receive.metadata["time_source"] == "receive"


def test_bag_with_header_stamps_out_of_order_is_refused_with_both_times(tmp_path):
    msgs = shuffled_messages(make_log(), extra_joint=False)
    msgs[6]["stamp"] = msgs[4]["stamp"]  # received in order, stamped wrongly
    with pytest.raises(LogError, match=r"robot_bag.*column 't', data row 7: t = .* not after data row 6"):
        read_log(write_foreign_bag(tmp_path / "robot_bag", msgs), joint_names=NAMES)


def test_bag_effort_kind_comes_from_the_input_kind_argument(tmp_path):
    bag = write_foreign_bag(tmp_path / "b", shuffled_messages(make_log(), extra_joint=False))
    assert read_log(bag, joint_names=NAMES).input_kind == "torque"
    assert read_log(bag, joint_names=NAMES, input_kind="voltage").input_kind == "voltage"


def test_bag_nan_position_names_the_joint_column_and_row(tmp_path):
    log = make_log(extras=False)
    msgs = shuffled_messages(log, extra_joint=False)
    m = msgs[9]
    m["position"][m["name"].index("elbow")] = np.nan
    with pytest.raises(LogError, match=r"robot_bag.*'q2' \(joint 'elbow'\), data row 10.*not finite"):
        read_log(write_foreign_bag(tmp_path / "robot_bag", msgs), joint_names=NAMES)


def test_bag_refuses_times_that_share_a_nanosecond(tmp_path):
    log = make_log(n_samples=3, extras=False)
    log = JointLog(t=np.array([1.0, 1.0 + 1e-10, 2.0]), q=log.q, joint_names=NAMES)
    with pytest.raises(LogError, match=r"run\.mcap.*column 't', data rows 1 and 2.*nanosecond"):
        write_log(log, tmp_path / "run.mcap")
    assert list(tmp_path.iterdir()) == []


def test_bag_topic_choice(tmp_path):
    bag = write_foreign_bag(tmp_path / "b", shuffled_messages(make_log(), extra_joint=False))
    assert read_log(bag, topic="/robot/joint_states", joint_names=NAMES).n_samples == 25
    with pytest.raises(LogError, match=r"no sensor_msgs/msg/JointState topic '/other'.*robot/joint_states"):
        read_log(bag, topic="/other")


# ------------------------------------------------------------------ effort map


@pytest.mark.parametrize("fmt,name", OUTPUTS)
def test_effort_map_turns_current_into_torque_and_is_recorded(tmp_path, fmt, name):
    log = make_log()
    em = EffortMap(scale=[0.5, 2.0, 0.125], sign=[1, -1, 1], offset=[0.0, 0.25, -1.0])
    got = read_log(write(log, tmp_path, fmt, name), effort_map=em)
    want = np.array([1.0, -1.0, 1.0]) * np.array([0.5, 2.0, 0.125]) * log.input + np.array([0.0, 0.25, -1.0])
    assert got.input.tobytes() == want.tobytes() and got.input_kind == "torque"
    assert got.metadata["effort_map"]["scale"] == [0.5, 2.0, 0.125]
    assert got.metadata["effort_map"]["sign"] == [1.0, -1.0, 1.0]
    assert {k: v for k, v in got.metadata.items() if k != "effort_map"} == log.metadata
    # A mapped log written and read again is not mapped twice.
    again = write(got, tmp_path / "mapped", fmt, name)
    assert read_log(again).input.tobytes() == got.input.tobytes()
    with pytest.raises(LogError, match="applied already"):
        read_log(again, effort_map=em)


def test_effort_map_follows_the_selected_joint_order(tmp_path):
    log = make_log()
    path = write_log(log, tmp_path / "run.parquet")
    em = EffortMap(scale=[3.0, 1.0], sign=[1, 1], offset=[0.0, 0.0])
    got = read_log(path, joint_names=("wrist", "elbow"), effort_map=em)
    assert got.input[:, 0].tobytes() == (3.0 * log.input[:, 2]).tobytes()


def test_effort_map_is_refused_for_voltage_logs_and_bad_maps(tmp_path):
    path = write_log(make_log(kind="voltage"), tmp_path / "run.csv")
    em = EffortMap(scale=[1.0] * 3, sign=[1] * 3, offset=[0.0] * 3)
    with pytest.raises(LogError, match=r"run\.csv.*input is voltage"):
        read_log(path, effort_map=em)
    with pytest.raises(ConfigError, match="sign"):
        EffortMap(scale=[1.0], sign=[0.5], offset=[0.0])
    with pytest.raises(ConfigError, match="2 joints"):
        read_log(write_log(make_log(), tmp_path / "t.csv"), effort_map=EffortMap([1, 1], [1, 1], [0, 0]))


# ------------------------------------------------------------------ bad logs

GOOD_HEADER = "t,q1,q2,tau1,tau2"
GOOD_ROWS = ["0.0,0.1,0.2,1.0,2.0", "0.1,0.1,0.2,1.0,2.0", "0.2,0.1,0.2,1.0,2.0",
             "0.3,0.1,0.2,1.0,2.0"]


def bad_csv(rows: list[str], header: str = GOOD_HEADER) -> str:
    return "\n".join([header, *rows]) + "\n"


def with_cell(row: int, col: int, value: str) -> list[str]:
    rows = [r.split(",") for r in GOOD_ROWS]
    rows[row - 1][col] = value
    return [",".join(r) for r in rows]


BAD_CSVS = {
    "missing column": (bad_csv([r.split(",", 2)[0] + "," + r.split(",", 2)[2] for r in GOOD_ROWS],
                               "t,q2,tau1,tau2"),
                       ["'q1'", "header row", "columns present: t, q2, tau1, tau2"]),
    "missing middle column": (bad_csv(GOOD_ROWS, "t,q1,q3,tau1,tau2"),
                              ["'q2'", "header row", "columns present"]),
    "missing time": (bad_csv(GOOD_ROWS, "time,q1,q2,tau1,tau2"), ["'t'", "header row"]),
    "nan": (bad_csv(with_cell(3, 2, "nan")), ["'q2'", "data row 3"]),
    "empty cell": (bad_csv(with_cell(2, 3, "")), ["'tau1'", "data row 2"]),
    "inf": (bad_csv(with_cell(4, 4, "inf")), ["'tau2'", "data row 4", "not finite"]),
    "text cell": (bad_csv(with_cell(2, 1, "abc")), ["'q1'", "data row 2", "'abc' is not a number"]),
    "short row": (bad_csv(GOOD_ROWS[:2] + ["0.2,0.1,0.2,1.0"]), ["'tau2'", "data row 3"]),
    "time backwards": (bad_csv(with_cell(3, 0, "0.05")),
                       ["'t'", "data row 3", "0.05", "0.1", "strictly increasing"]),
    "time repeated": (bad_csv(with_cell(2, 0, "0.0")), ["'t'", "data row 2", "not after data row 1"]),
    "mixed tau and v": (bad_csv(GOOD_ROWS, "t,q1,q2,tau1,v2"),
                        ["mixed tau and v", "'tau1'", "'v2'", "header row"]),
    "input of a missing joint": (bad_csv(GOOD_ROWS, "t,q1,q2,tau1,tau3"), ["'tau2'", "header row"]),
    "empty log": (bad_csv([]), ["empty log", "'t'", "data row 1"]),
    "no header": ("", ["empty log", "'t'", "header row"]),
}


@pytest.mark.parametrize("case", list(BAD_CSVS))
def test_bad_csv_is_refused_naming_file_column_and_row(tmp_path, case):
    text, expected = BAD_CSVS[case]
    path = tmp_path / "bad_log.csv"
    path.write_text(text)
    before = digest(path)
    with pytest.raises(LogError) as err:
        read_log(path)
    msg = str(err.value)
    assert "bad_log.csv" in msg
    for part in expected:
        assert part in msg, (part, msg)
    assert digest(path) == before  # a failed read leaves the file alone too


def test_unknown_joint_name_lists_the_known_ones(tmp_path):
    path = write_log(make_log(), tmp_path / "run.csv")
    with pytest.raises(LogError) as err:
        read_log(path, joint_names=("shoulder", "hip"))
    msg = str(err.value)
    assert "run.csv" in msg and "'hip'" in msg and "'joint_names'" in msg and "header row" in msg
    assert "['shoulder', 'elbow', 'wrist']" in msg


def test_bad_parquet_values_name_file_column_and_row(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    q2 = pa.array([0.1, None, 0.3])
    pq.write_table(pa.table({"t": [0.0, 1.0, 2.0], "q1": [0.0, 0.1, 0.2], "q2": q2}), tmp_path / "p.parquet")
    with pytest.raises(LogError, match=r"p\.parquet: column 'q2', data row 2: value is missing"):
        read_log(tmp_path / "p.parquet")
    pq.write_table(pa.table({"t": [0.0, 1.0, 0.5], "q1": [0, 1, 2]}), tmp_path / "o.parquet")
    backwards = r"o\.parquet: column 't', data row 3: t = 0\.5 s is not after data row 2: t = 1\.0 s"
    with pytest.raises(LogError, match=backwards):
        read_log(tmp_path / "o.parquet")


def test_stale_sidecar_is_refused(tmp_path):
    path = write_log(make_log(), tmp_path / "run.csv")
    other = write_log(make_log(kind="voltage"), tmp_path / "other.csv")
    sidecar_path(path).write_bytes(sidecar_path(other).read_bytes())
    with pytest.raises(LogError, match=r"run\.csv\.meta\.json: header row: metadata says input_kind 'voltage'"):
        read_log(path)


@pytest.mark.parametrize("mutate,expected", [
    (lambda L: {"q": L.q[:-1]}, ["(q)", "wrong shape (24, 3)", "(25, 3)", "data row 1"]),
    (lambda L: {"dq": L.dq[:, :2]}, ["(dq)", "wrong shape"]),
    (lambda L: {"t": np.where(np.arange(25) == 11, np.nan, L.t)}, ["'t'", "data row 12", "not finite"]),
    (lambda L: {"input": np.where(np.arange(75).reshape(25, 3) == 44, np.inf, L.input)},
     ["'tau3' (joint 'wrist')", "data row 15"]),
    (lambda L: {"extra": {"q4": L.t}}, ["'q4'", "header row", "rename"]),
    (lambda L: {"extra": {"x": L.t[:3]}}, ["'x'", "wrong shape"]),
    (lambda L: {"input_kind": None}, ["input_kind", "header row"]),
    (lambda L: {"t": L.t[::-1].copy()}, ["'t'", "data row 2", "strictly increasing"]),
    (lambda L: {"t": L.t[:0], "q": L.q[:0]}, ["empty log", "'t'", "data row 1"]),
    (lambda L: {"metadata": {"x": np.float32(1.0)}}, ["metadata", "JSON"]),
])
def test_invalid_log_is_refused_on_write_and_nothing_is_written(tmp_path, mutate, expected):
    from dataclasses import replace

    log = replace(make_log(), **mutate(make_log()))
    target = tmp_path / "out.parquet"
    with pytest.raises(LogError) as err:
        write_log(log, target)
    msg = str(err.value)
    assert "out.parquet" in msg
    for part in expected:
        assert part in msg, (part, msg)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(LogError):
        validate_log(log, "memory")


def test_validate_log_accepts_a_good_log():
    validate_log(make_log(), "memory")
    validate_log(make_log(kind=None, with_dq=False, extras=False), "memory")


# ------------------------------------------------------------------ inputs untouched, atomic output


@pytest.mark.parametrize("fmt,name", OUTPUTS)
def test_reading_leaves_the_input_unchanged_even_when_it_fails(tmp_path, fmt, name):
    path = write(make_log(), tmp_path, fmt, name)
    watched = [path, sidecar_path(path)] if fmt == "csv" else [path]
    before = [digest(p) for p in watched]
    read_log(path)
    read_log(path, joint_names=("elbow",), effort_map=EffortMap([2.0], [-1], [0.5]))
    with pytest.raises(LogError):
        read_log(path, joint_names=("hand",))
    assert [digest(p) for p in watched] == before


def test_foreign_bag_is_unchanged_after_reading(tmp_path):
    bag = write_foreign_bag(tmp_path / "robot_bag", shuffled_messages(make_log(), True), "sqlite3")
    before = digest(bag)
    read_log(bag, joint_names=NAMES, time_source="receive")
    with pytest.raises(LogError, match="'hand'"):
        read_log(bag, joint_names=("hand",))
    assert digest(bag) == before


@pytest.mark.parametrize("fmt,name", OUTPUTS)
def test_write_refuses_to_overwrite_unless_asked(tmp_path, fmt, name):
    first, second = make_log(seed=1), make_log(seed=2)
    path = write(first, tmp_path, fmt, name)
    before = digest(path)
    with pytest.raises(OutputExistsError, match="already exists"):
        write(second, tmp_path, fmt, name)
    assert digest(path) == before
    write(second, tmp_path, fmt, name, overwrite=True)
    assert read_log(path).q.tobytes() == second.q.tobytes()


def test_csv_write_refuses_when_only_the_sidecar_exists(tmp_path):
    sidecar_path(tmp_path / "run.csv").write_text("{}")
    with pytest.raises(OutputExistsError, match=r"run\.csv\.meta\.json"):
        write_log(make_log(), tmp_path / "run.csv")
    assert not (tmp_path / "run.csv").exists()


def test_failing_csv_write_leaves_no_partial_file(tmp_path, monkeypatch):
    def broken(table, f, options):
        f.write(b"0.1,0.2,")
        raise OSError("disk full")

    monkeypatch.setattr(log_files.pacsv, "write_csv", broken)
    with pytest.raises(OSError, match="disk full"):
        write_log(make_log(), tmp_path / "run.csv")
    assert list(tmp_path.iterdir()) == []


def test_failing_parquet_write_leaves_no_partial_file(tmp_path, monkeypatch):
    def broken(table, where, compression):
        Path(where).write_bytes(b"PAR1 half")
        raise OSError("disk full")

    monkeypatch.setattr(log_files.pq, "write_table", broken)
    with pytest.raises(OSError, match="disk full"):
        write_log(make_log(), tmp_path / "run.parquet")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fmt,name", [o for o in OUTPUTS if o[0] in BAGS])
def test_failing_bag_write_leaves_no_partial_bag(tmp_path, monkeypatch, fmt, name):
    real = rosbag_io._typestore()

    class FailsAfterTen:
        types = real.types
        calls = 0

        def generate_msgdef(self, *a, **k):
            return real.generate_msgdef(*a, **k)

        def hash_rihs01(self, *a, **k):
            return real.hash_rihs01(*a, **k)

        def serialize_cdr(self, msg, typ):
            FailsAfterTen.calls += 1
            if FailsAfterTen.calls > 10:
                raise OSError("disk full")
            return real.serialize_cdr(msg, typ)

    monkeypatch.setattr(rosbag_io, "_typestore", FailsAfterTen)
    with pytest.raises(OSError, match="disk full"):
        write(make_log(), tmp_path, fmt, name)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ format inference


def test_format_follows_suffix_or_fmt_and_bags_are_directories(tmp_path):
    assert infer_format(tmp_path / "a.CSV", writing=True) == "csv"
    assert infer_format(tmp_path / "a.pq", writing=True) == "parquet"
    assert infer_format(tmp_path / "a.mcap", writing=True) == "ros2-mcap"
    assert infer_format(tmp_path / "bag", "ros2-sqlite3", writing=True) == "ros2-sqlite3"
    with pytest.raises(ConfigError, match="fmt="):
        infer_format(tmp_path / "bag", writing=True)
    with pytest.raises(ConfigError, match="make them agree"):
        infer_format(tmp_path / "a.csv", "parquet", writing=True)
    with pytest.raises(ConfigError, match="needs the suffix"):
        infer_format(tmp_path / "a", "csv", writing=True)
    bag = write_log(make_log(), tmp_path / "bag", fmt="ros2-sqlite3")
    assert infer_format(bag) == "ros2-sqlite3"
    assert infer_format(write_log(make_log(), tmp_path / "b.mcap")) == "ros2-mcap"
    db3 = next(bag.glob("*.db3"))
    assert read_log(db3).q.tobytes() == make_log().q.tobytes()  # a bag's storage file = its bag
    (tmp_path / "not_a_bag").mkdir()
    with pytest.raises(LogError, match="not_a_bag.*metadata.yaml"):
        read_log(tmp_path / "not_a_bag")
    with pytest.raises(LogError, match="nothing.csv: no such file"):
        read_log(tmp_path / "nothing.csv")
    (tmp_path / "x.txt").write_text("t,q1\n0,1\n")
    with pytest.raises(LogError, match=r"x\.txt.*\.csv"):
        read_log(tmp_path / "x.txt")


def test_bag_only_options_are_refused_for_files(tmp_path):
    path = write_log(make_log(), tmp_path / "run.csv")
    with pytest.raises(ConfigError, match="ROS 2 bags only"):
        read_log(path, time_source="receive")
    with pytest.raises(ConfigError, match="time_source"):
        read_log(path, time_source="wall")
    with pytest.raises(ConfigError, match="joint_names"):
        read_log(path, joint_names="shoulder")
