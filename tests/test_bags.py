"""Tests of toolkit.ingest.bags: experiments cut out of ROS bags, written here with ``rosbags``.

The recordings are made the way a rig's are: the bundled simulated joint (``RigBridge``, the
physics of the ROS 1 rig node) driven by a sequence of pulses, its joint states published at
100 Hz while at rest, each pulse's effort samples at the sample period then one 0.0, and no joint
state while the simulator integrates a pulse (as the rig node does). The same recording is
written as a ROS 1 ``.bag`` and as ROS 2 bags in ``.db3`` and ``.mcap`` (no ROS 2 runtime runs
here: ``rosbags`` writes and reads them), and each must give back exactly the experiments the
joint logged: the torque samples, the readings before and after, and the response table that the
same experiments give when ingested from a table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tests.conftest import import_or_skip
from toolkit.cli import app
from toolkit.errors import DataError, UsageError
from toolkit.ingest import BagOptions, ingest, read_bag
from toolkit.sim import load_rig
from toolkit.sim.ros1_rig import RigBridge

rosbags = import_or_skip("rosbags", "rosbags is not installed (pip install 'pulse-toolkit[bags]')")

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

RIG = load_rig("paper")
PERIOD = RIG.sample_period  # 1 ms
MS = 1_000_000  # [ns]
STATE_EVERY = 10 * MS  # joint states at 100 Hz
JOINT_STATES, EFFORT = "/joint_states", "/effort_command"


@dataclass
class Message:
    topic: str
    time: int  # log time [ns]
    value: object  # effort [N·m], or (names, positions [rad], header stamp [ns])


def pulses() -> list[list[float]]:
    """Rectangular pulses of the paper grid in both directions, and a two-level blend."""
    shapes = [[a] * n for a, n in ((12.0, 3), (-12.0, 3), (16.0, 5), (-9.0, 9), (20.0, 2))]
    return [*shapes, [14.5] * 3 + [7.25] * 2]


def recording(
    shapes: list[list[float]],
    *,
    seed: int = 3,
    start: int = 200_000,
    joint: str = "j1",
    rest_ms: list[int] | None = None,
    cut_after: int | None = None,
) -> tuple[list[Message], list[dict]]:
    """The messages of a session applying ``shapes`` from rest, and the joint's own log.

    Before pulse k the joint is at rest for ``rest_ms[k]`` (default 100) [ms]; with
    ``cut_after`` the recording stops after that many samples of the last pulse."""
    bridge = RigBridge(RIG, start=start, seed=seed)
    messages: list[Message] = []
    log = []
    t = 0

    def states(until: int) -> None:
        nonlocal t
        while t < until:
            messages.append(Message(JOINT_STATES, t, ([joint], [bridge.position], t)))
            t += STATE_EVERY

    for index, samples in enumerate(shapes):
        states(t + (rest_ms[index] if rest_ms else 100) * MS)
        t0 = t
        if cut_after is not None and index == len(shapes) - 1:
            messages += [Message(EFFORT, t0 + k * MS, v) for k, v in enumerate(samples[:cut_after])]
            return messages, log
        for k, value in enumerate([*samples, 0.0]):
            messages.append(Message(EFFORT, t0 + k * MS, value))
            record = bridge.effort(value)
        assert record is not None
        log.append(
            {
                "torque": list(samples),
                "initial_position": record.reading_before,
                "final_position": record.reading_after,
            }
        )
        t = t0 + (len(samples) + 20) * MS  # no joint state while the simulator integrates
    states(t + 100 * MS)
    return messages, log


def write_bag(path: Path, messages: list[Message], kind: str) -> Path:
    """Write the messages as a ROS 1 bag (``bag``) or a ROS 2 bag folder (``db3``, ``mcap``)."""
    store = get_typestore(Stores.ROS1_NOETIC if kind == "bag" else Stores.ROS2_HUMBLE)
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Float64 = store.types["std_msgs/msg/Float64"]
    if kind == "bag":
        writer = Writer1(path)
        serialize = store.serialize_ros1
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    with writer:
        conns = {
            JOINT_STATES: writer.add_connection(
                JOINT_STATES, "sensor_msgs/msg/JointState", typestore=store
            ),
            EFFORT: writer.add_connection(EFFORT, "std_msgs/msg/Float64", typestore=store),
        }
        for m in sorted(messages, key=lambda m: m.time):
            if m.topic == EFFORT:
                msg = Float64(data=float(m.value))
                typename = "std_msgs/msg/Float64"
            else:
                names, positions, stamp = m.value
                header_args = {"stamp": Time(sec=stamp // 10**9, nanosec=stamp % 10**9)}
                if kind == "bag":
                    header_args["seq"] = 0
                header = Header(**header_args, frame_id="")
                msg = JointState(
                    header=header,
                    name=list(names),
                    position=np.asarray(positions, dtype=np.float64),
                    velocity=np.zeros(0),
                    effort=np.zeros(0),
                )
                typename = "sensor_msgs/msg/JointState"
            writer.write(conns[m.topic], m.time + 1_000_000_000, serialize(msg, typename))
    return path


OPTIONS = BagOptions(counts_per_rev=RIG.counts_per_rev)


def _with(**changes: object) -> BagOptions:
    return BagOptions(counts_per_rev=RIG.counts_per_rev, **changes)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def session() -> tuple[list[Message], list[dict]]:
    return recording(pulses())


@pytest.mark.parametrize("kind", ["bag", "db3", "mcap"])
def test_a_bag_gives_back_the_experiments_the_joint_logged(
    session: tuple[list[Message], list[dict]], tmp_path: Path, kind: str
) -> None:
    messages, log = session
    name = "session.bag" if kind == "bag" else f"session_{kind}"
    bag = write_bag(tmp_path / name, messages, kind)
    got = read_bag(bag, OPTIONS)
    assert got.left_out == [] and got.sample_period == pytest.approx(PERIOD, abs=1e-12)
    t = got.table
    assert t.num_rows == len(log)
    assert t.column("torque").to_pylist() == [row["torque"] for row in log]
    assert t.column("initial_position").to_pylist() == [r["initial_position"] for r in log]
    assert t.column("final_position").to_pylist() == [r["final_position"] for r in log]
    assert len({r["final_position"] - r["initial_position"] for r in log}) == len(log)
    for record, row in zip(t.column("position").to_pylist(), log, strict=True):
        assert record[0] == row["initial_position"] and record[-1] == row["final_position"]
    if kind != "bag":  # a storage file inside the folder is read as its folder
        storage = next(p for p in bag.iterdir() if p.suffix == f".{kind}")
        assert read_bag(storage, OPTIONS).table.equals(t)


def test_the_response_is_the_one_the_same_experiments_give(
    session: tuple[list[Message], list[dict]], tmp_path: Path
) -> None:
    messages, log = session
    bag = write_bag(tmp_path / "session.bag", messages, "bag")
    table = pa.table(
        {
            "experiment_id": [f"e{k}" for k in range(len(log))],
            "amplitude": pa.nulls(len(log), pa.float64()),
            "duration": pa.nulls(len(log), pa.float64()),
            "torque": pa.array([r["torque"] for r in log], pa.list_(pa.float64())),
            "sample_period": [PERIOD] * len(log),
            "initial_position": pa.array([r["initial_position"] for r in log], pa.int64()),
            "final_position": pa.array([r["final_position"] for r in log], pa.int64()),
        }
    )
    saved = tmp_path / "experiments.parquet"
    from_bag = ingest(bag, bag=OPTIONS, fit=False, save_experiments=saved).to_frame()
    from_log = ingest(table, fit=False).to_frame()
    keep = [c for c in from_log.columns if "settl" not in c]
    assert from_bag[keep].equals(from_log[keep])
    assert pq.read_table(saved).num_rows == len(log)
    assert set(from_bag["shape_id"]) >= {"rect:A=+12.000000:tau=0.0030000"}


def test_pulses_without_rest_or_cut_off_are_left_out_and_reported(tmp_path: Path) -> None:
    """Pulse 1 is followed by only 30 ms of rest (less than the 50 ms settle span) before
    pulse 2: left out. Pulse 2 rested 30 ms before it (three states at one count) and 100 ms
    after: kept. The recording stops after 2 samples of pulse 3: left out."""
    shapes = pulses()[:3]
    messages, log = recording(shapes, rest_ms=[100, 30, 100], cut_after=2)
    got = read_bag(write_bag(tmp_path / "cut.bag", messages, "bag"), OPTIONS)
    assert got.table.column("torque").to_pylist() == [shapes[1]]
    assert got.table.column("final_position").to_pylist() == [log[1]["final_position"]]
    assert len(got.left_out) == 2
    assert got.left_out[0].startswith("pulse at t=1.100000 s: ")
    assert got.left_out[0].endswith(": did not come to rest before the next pulse")
    assert got.left_out[1].endswith(": cut off by the end of the recording")
    response = ingest(tmp_path / "cut.bag", bag=OPTIONS, fit=False)
    notes = response.metadata["notes"]
    assert f"{tmp_path / 'cut.bag'}: {got.left_out[1]}" in notes
    # a joint moving before a pulse: not at rest before it
    moving, _ = recording(shapes[:1])
    drift = [
        Message(m.topic, m.time, (m.value[0], [m.value[1][0] + k * 1e-5], m.value[2]))
        if m.topic == JOINT_STATES and m.time < 100 * MS
        else m
        for k, m in enumerate(moving)
    ]
    got = read_bag(write_bag(tmp_path / "drift.bag", drift, "bag"), OPTIONS)
    assert got.table.num_rows == 0
    assert got.left_out == ["pulse at t=1.100000 s: the joint was not at rest before it"]


def test_bad_bags_are_refused_naming_the_bag_topic_and_stamp(tmp_path: Path) -> None:
    messages, _ = recording(pulses()[:2])
    bag = write_bag(tmp_path / "ok.bag", messages, "bag")
    with pytest.raises(DataError, match=r"no topic /arm/joint_states in the bag \(it has: "):
        read_bag(
            bag, BagOptions(counts_per_rev=RIG.counts_per_rev, joint_states="/arm/joint_states")
        )
    with pytest.raises(DataError) as err:
        read_bag(bag, BagOptions(counts_per_rev=RIG.counts_per_rev, joint="elbow"))
    assert err.value.file == str(bag) and err.value.column == JOINT_STATES
    assert "no joint state of joint 'elbow'" in str(err.value)
    # two joints: the joint must be named
    two = [
        Message(m.topic, m.time, (["j1", "j2"], [m.value[1][0], 0.0], m.value[2]))
        if m.topic == JOINT_STATES
        else m
        for m in messages
    ]
    both = write_bag(tmp_path / "two.bag", two, "bag")
    with pytest.raises(DataError, match=r"name 2 joints \(j1, j2\): choose one with --joint"):
        read_bag(both, OPTIONS)
    assert (
        read_bag(both, BagOptions(counts_per_rev=RIG.counts_per_rev, joint="j1")).table.num_rows
        == 2
    )
    # pulse 1's second sample 25 ms late (beyond the sample period plus the 20 ms jitter
    # allowed), pulse 2's 19 ms late (within it): pulse 1 left out with its stamps, pulse 2 kept
    efforts = [k for k, m in enumerate(messages) if m.topic == EFFORT]
    n1 = len(pulses()[0]) + 1  # pulse 1's messages with its closing zero
    late = list(messages)
    for k, delay in ((efforts[1], 25 * MS), (efforts[n1 + 1], 19 * MS)):
        for j in efforts[efforts.index(k) : efforts.index(k) + 3]:  # the rest of that pulse too
            late[j] = Message(EFFORT, messages[j].time + delay, messages[j].value)
    got = read_bag(write_bag(tmp_path / "late.bag", late, "bag"), _with(sample_period=PERIOD))
    t1 = messages[efforts[0]].time + 10**9
    assert got.left_out == [
        f"pulse at t={t1 / 1e9:.6f} s: effort samples at an irregular period, 26.000 ms between "
        f"the samples at t={t1 / 1e9:.6f} s and t={(t1 + 26 * MS) / 1e9:.6f} s (the sample period "
        "is 1 ms, the jitter allowed 20 ms)",
    ], got.left_out
    assert got.table.column("torque").to_pylist() == [pulses()[1]]
    strict = read_bag(tmp_path / "late.bag", _with(sample_period=PERIOD, jitter=0.01))
    assert strict.table.num_rows == 0 and len(strict.left_out) == 2
    # the rig's clock goes back (a stamp older than the one before it)
    states = [k for k, m in enumerate(messages) if m.topic == JOINT_STATES]
    jump = list(messages)
    k = states[5]
    names, positions, _ = messages[k].value
    jump[k] = Message(JOINT_STATES, messages[k].time, (names, positions, 5 * MS))
    with pytest.raises(DataError, match=r"clock jump: the joint state stamped t=0\.005000 s"):
        read_bag(write_bag(tmp_path / "jump.bag", jump, "bag"), OPTIONS)
    # no pulse at all
    quiet = [m for m in messages if m.topic == JOINT_STATES] + [Message(EFFORT, 0, 0.0)]
    with pytest.raises(DataError, match="no pulse of two or more effort messages"):
        read_bag(write_bag(tmp_path / "quiet.bag", quiet, "bag"), OPTIONS)
    with pytest.raises(DataError, match=r"no pulse: every effort sample is 0\.0"):
        read_bag(
            tmp_path / "quiet.bag",
            BagOptions(counts_per_rev=RIG.counts_per_rev, sample_period=PERIOD),
        )
    # options
    for bad in (0, -1, 4096.0, True):
        with pytest.raises(UsageError, match="--counts-per-rev must be a positive integer"):
            BagOptions(counts_per_rev=bad)  # type: ignore[arg-type]
    with pytest.raises(UsageError, match="--sample-period must be positive"):
        BagOptions(counts_per_rev=1000, sample_period=0.0)
    with pytest.raises(UsageError, match="the jitter must not be negative"):
        BagOptions(counts_per_rev=1000, jitter=-1e-9)


def test_cli_ingests_a_bag_and_keeps_its_experiments(
    session: tuple[list[Message], list[dict]], tmp_path: Path
) -> None:
    messages, log = session
    bag = write_bag(tmp_path / "ros2", messages, "mcap")
    out, saved = tmp_path / "response.parquet", tmp_path / "experiments.parquet"
    runner = CliRunner()
    result = runner.invoke(app, ["ingest", str(bag), "--out", str(out)])
    assert result.exit_code == 2
    assert result.stderr.strip() == (
        f"error: {bag}: a ROS bag needs the encoder's resolution to convert joint positions: "
        "give --counts-per-rev"
    )
    assert not out.exists()
    args = ["ingest", str(bag), "--counts-per-rev", str(RIG.counts_per_rev), "--out", str(out)]
    result = runner.invoke(app, [*args, "--save-experiments", str(saved), "--no-fit"])
    assert result.exit_code == 0, result.output
    assert out.exists() and pq.read_table(saved).num_rows == len(log)
    assert pq.read_table(saved).column("final_position").to_pylist() == [
        r["final_position"] for r in log
    ]
    other = tmp_path / "other.parquet"
    result = runner.invoke(app, [*args[:-2], "--effort", "/cmd", "--out", str(other)])
    assert result.exit_code == 2
    assert result.stderr.startswith(f"error: {bag}, column '/cmd': no topic /cmd in the bag")
    assert not other.exists()


def test_a_runner_killed_mid_pulse_and_restarted(tmp_path: Path) -> None:
    """The effort stops after two samples of a pulse (no closing 0.0), the joint rests 200 ms,
    and a new pulse from rest follows: the fragment is left out as interrupted, the new pulse
    kept with its own samples; without the rest in the pause the two are one irregular pulse."""
    messages, _ = recording(pulses()[:1])
    end = max(m.time for m in messages)
    position = messages[-1].value[1][0]
    t0 = end + 100 * MS
    stream = list(messages)
    stream += [Message(EFFORT, t0 + k * MS, 16.0) for k in range(2)]  # killed here
    rest = []
    for k in range(1, 21):
        rest.append(Message(JOINT_STATES, t0 + 10 * MS * k, (["j1"], [position], t0 + 10 * MS * k)))
    t1 = t0 + 220 * MS
    restart = [Message(EFFORT, t1 + k * MS, v) for k, v in enumerate([9.0] * 4 + [0.0])]
    moved = position + 2 * math.pi * 37 / RIG.counts_per_rev
    after = [Message(JOINT_STATES, t1 + 30 * MS + 10 * MS * k,
                     (["j1"], [moved], t1 + 30 * MS + 10 * MS * k)) for k in range(10)]  # fmt: skip
    got = read_bag(write_bag(tmp_path / "killed.bag", stream + rest + restart + after, "bag"),
                   _with(sample_period=PERIOD))  # fmt: skip
    assert got.table.column("torque").to_pylist()[-1] == [9.0] * 4
    final = got.table.column("final_position").to_pylist()[-1]
    initial = got.table.column("initial_position").to_pylist()[-1]
    assert final - initial == 37
    (line,) = got.left_out
    assert line == (
        f"pulse at t={(t0 + 10**9) / 1e9:.6f} s: interrupted, no closing 0.0 (no effort sample "
        f"for 219.000 ms after t={(t0 + MS + 10**9) / 1e9:.6f} s)"
    )
    # the same pause without joint states: not known to be rest, one irregular pulse
    got = read_bag(write_bag(tmp_path / "dark.bag", stream + restart + after, "bag"),
                   _with(sample_period=PERIOD))  # fmt: skip
    assert got.table.num_rows == 1
    assert "effort samples at an irregular period, 219.000 ms" in got.left_out[0]


# A recording written by hand, message by message, where every figure of the experiment it
# gives is known in advance (the tests below pin the segmentation rule's boundaries and the
# messages; each names the mutants of toolkit/ingest/bags.py it kills).

CPR = RIG.counts_per_rev
T0 = 10**9  # write_bag logs each message 1 s after its time
EPOCH = 1_700_000_000 * 10**9  # a header stamp of ROS time [ns]


def _rad(count: int) -> float:
    """The JointState position [rad] of an encoder count."""
    return 2 * math.pi * count / CPR


def hand_bag(
    path: Path,
    efforts: list[tuple[int, float]],
    states: list[tuple[int, int]],
    *,
    joint: str = "j1",
    stamps: list[int] | None = None,
) -> Path:
    """A ROS 1 bag of effort messages (time [ns], value [N·m]) and joint states (time [ns],
    count), each state stamped with its time (or ``stamps``)."""
    messages = [Message(EFFORT, t, v) for t, v in efforts]
    messages += [
        Message(JOINT_STATES, t, ([joint], [_rad(c)], t if stamps is None else stamps[k]))
        for k, (t, c) in enumerate(states)
    ]
    return write_bag(path, messages, "bag")


def _pulse(t: int, samples: list[float]) -> list[tuple[int, float]]:
    """A pulse's effort messages from ``t`` [ns], one per ms, and its closing 0.0."""
    return [(t + k * MS, v) for k, v in enumerate([*samples, 0.0])]


def _rest(t: int, until: int, count: int, every: int = STATE_EVERY) -> list[tuple[int, int]]:
    """Joint states at one count from ``t`` to before ``until`` [ns]."""
    return [(s, count) for s in range(t, until, every)]


def test_a_hand_made_bag_gives_exactly_the_experiment_it_holds(tmp_path: Path) -> None:
    """Rest at count 100 (states every 10 ms), a pulse of 5, 5, -2.5 N·m from 100 ms and its
    0.0 at 103 ms, a state at 103 at 105 ms, then 104 from 110 ms: the rest after starts at
    110 ms and lasts the 50 ms settle span at 160 ms, so the position record holds the zero-order
    hold at the 61 instants 100 .. 160 ms. A second pulse starts exactly when that rest has
    lasted the settle span (160 ms): both are kept. Every column is pinned: the id is the bag's
    name and the first sample's log time, amplitude and duration are null, the sample period is
    the median interval (1 ms)."""
    efforts = _pulse(100 * MS, [5.0, 5.0, -2.5]) + _pulse(160 * MS, [3.0])
    states = [*_rest(0, 100 * MS, 100), (105 * MS, 103), *_rest(110 * MS, 240 * MS, 104)]
    got = read_bag(hand_bag(tmp_path / "hand.bag", efforts, states), OPTIONS)
    assert got.path == str(tmp_path / "hand.bag") and got.left_out == []
    assert got.sample_period == 0.001
    assert got.table.to_pylist() == [
        {
            "experiment_id": f"hand.bag@{T0 + 100 * MS}",
            "amplitude": None,
            "duration": None,
            "torque": [5.0, 5.0, -2.5],
            "sample_period": 0.001,
            "initial_position": 100,
            "final_position": 104,
            "position": [100] * 5 + [103] * 5 + [104] * 51,
        },
        {
            "experiment_id": f"hand.bag@{T0 + 160 * MS}",
            "amplitude": None,
            "duration": None,
            "torque": [3.0],
            "sample_period": 0.001,
            "initial_position": 104,
            "final_position": 104,
            "position": [104] * 61,
        },
    ]
    assert got.table.schema.field("position").type == pa.list_(pa.int64())
    assert got.table.schema.field("amplitude").type == pa.float64()


def test_is_bag_knows_the_bag_files_and_folders(tmp_path: Path) -> None:
    """ROS 1 ``.bag`` and ROS 2 storage files, in any case; a folder only with metadata.yaml."""
    from toolkit.ingest.bags import is_bag

    for name in ("a.bag", "b.BAG", "c.db3", "d.Mcap"):
        assert is_bag(tmp_path / name), name
    for name in ("e.parquet", "f.csv", "bag", "g.bag.json"):
        assert not is_bag(tmp_path / name), name
    folder = tmp_path / "ros2"
    folder.mkdir()
    assert not is_bag(folder)
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert is_bag(str(folder))
    (tmp_path / "h.bag").mkdir()  # a folder is a bag by its metadata, not by its name
    assert not is_bag(tmp_path / "h.bag")


def test_unreadable_bags_and_wrong_topics_are_refused_with_their_messages(tmp_path: Path) -> None:
    """A storage file outside a bag folder, a file rosbags cannot read, a bag without topics, a
    topic of another message type, and a non-finite effort: each refused naming the bag (and
    the topic as the column), with the message a user reads."""
    lone = tmp_path / "lone.db3"
    lone.write_bytes(b"")
    with pytest.raises(DataError) as err:
        read_bag(lone, OPTIONS)
    assert err.value.file == str(lone)
    assert "a ROS 2 bag is a folder with metadata.yaml beside its storage files; give the " \
        "folder" in str(err.value)  # fmt: skip
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(DataError, match=r"not a readable bag \(AnyReaderError: ") as err:
        read_bag(junk, OPTIONS)
    assert err.value.file == str(junk)
    empty = write_bag(tmp_path / "empty.bag", [], "bag")  # the topics, without a message
    with pytest.raises(DataError) as err:
        read_bag(empty, OPTIONS)
    assert str(err.value).endswith("topic /joint_states holds no joint states")
    assert err.value.file == str(empty) and err.value.column == JOINT_STATES
    with Writer1(tmp_path / "none.bag"):
        pass
    with pytest.raises(DataError) as err:
        read_bag(tmp_path / "none.bag", OPTIONS)
    assert str(err.value).endswith("no topic /joint_states in the bag (it has: no topics)")
    assert err.value.file == str(tmp_path / "none.bag") and err.value.column == JOINT_STATES
    ok = hand_bag(tmp_path / "ok.bag", _pulse(100 * MS, [5.0]), _rest(0, 200 * MS, 100))
    with pytest.raises(DataError) as err:
        read_bag(ok, _with(effort="/cmd"))
    assert str(err.value).endswith(
        "no topic /cmd in the bag (it has: /effort_command (std_msgs/msg/Float64), "
        "/joint_states (sensor_msgs/msg/JointState))"
    )
    assert err.value.file == str(ok) and err.value.column == "/cmd"
    with pytest.raises(DataError) as err:
        read_bag(ok, _with(effort=JOINT_STATES))
    assert str(err.value).endswith(
        "topic /joint_states is sensor_msgs/msg/JointState, not std_msgs/msg/Float64"
    )
    assert err.value.file == str(ok) and err.value.column == JOINT_STATES
    for bad in (math.nan, math.inf):
        efforts = [*_pulse(100 * MS, [5.0]), (150 * MS, bad)]
        path = hand_bag(tmp_path / f"{bad}.bag", efforts, _rest(0, 200 * MS, 100))
        with pytest.raises(DataError) as err:
            read_bag(path, OPTIONS)
        assert str(err.value).endswith(f"effort {bad} N·m is not finite at t=1.150000 s")
        assert err.value.file == str(path) and err.value.column == EFFORT
    with pytest.raises(UsageError, match=r"the settle span must be positive, got 0\.0"):
        BagOptions(counts_per_rev=1000, settle=0.0)
    # no pulse: without a sample period given, and with one
    quiet = hand_bag(tmp_path / "quiet.bag", [(100 * MS, 0.0)], _rest(0, 200 * MS, 100))
    for options, message in (
        (OPTIONS, "no pulse of two or more effort messages to take the sample period from: give "
                  "--sample-period"),
        (_with(sample_period=PERIOD), "no pulse: every effort sample is 0.0"),
    ):  # fmt: skip
        with pytest.raises(DataError) as err:
            read_bag(quiet, options)
        assert str(err.value) == f"{quiet}, column '{EFFORT}': {message}"
        assert err.value.file == str(quiet) and err.value.column == EFFORT
    # the least options allowed: one count per revolution, no jitter
    least = BagOptions(counts_per_rev=1, jitter=0.0)
    assert (least.counts_per_rev, least.jitter) == (1, 0.0)


def test_the_rest_rule_at_its_boundaries(tmp_path: Path) -> None:
    """Rest before: the states from exactly ``settle`` before the first sample up to (not at) it;
    two of them suffice. Rest after: the first run of one count that lasts exactly ``settle``,
    counted from the first state after (not at) the closing 0.0."""
    # pulse 1 at 100 ms: two states before it within 50 ms (60, 80 ms), one at 40 ms at another
    # count, one at its first sample's time at another count; its 0.0 at 101 ms, a state at 101 ms
    # (count 104, not after it), then 104 at 110 .. 160 ms (exactly 50 ms) and 105 from 170 ms
    states = [(40 * MS, 99), (60 * MS, 100), (80 * MS, 100), (100 * MS, 5), (101 * MS, 104)]
    states += [*_rest(110 * MS, 161 * MS, 104), *_rest(170 * MS, 300 * MS, 105)]
    got = read_bag(hand_bag(tmp_path / "edges.bag", _pulse(100 * MS, [4.0]), states), OPTIONS)
    assert got.left_out == []
    row = got.table.to_pylist()[0]
    assert (row["initial_position"], row["final_position"]) == (100, 104)
    assert row["position"] == [100] + [104] * 60
    # a state exactly settle before the first sample, at another count: not at rest
    states = [(40 * MS, 100), (50 * MS, 99), (60 * MS, 100), (80 * MS, 100)]
    states += _rest(110 * MS, 300 * MS, 104)
    efforts = _pulse(100 * MS, [4.0]) + _pulse(200 * MS, [3.0])  # the second from rest
    got = read_bag(hand_bag(tmp_path / "moved.bag", efforts, states), OPTIONS)
    assert got.table.column("torque").to_pylist() == [[3.0]]
    assert got.left_out == ["pulse at t=1.100000 s: the joint was not at rest before it"]
    # a single state within the settle span before it: not known to be rest
    states = [(40 * MS, 100), (90 * MS, 100), *_rest(110 * MS, 300 * MS, 104)]
    got = read_bag(hand_bag(tmp_path / "one.bag", _pulse(100 * MS, [4.0]), states), OPTIONS)
    assert got.left_out == ["pulse at t=1.100000 s: the joint was not at rest before it"]
    # a run of 104 lasting 40 ms, then the joint states end: no rest after it (and none before
    # the pulse that follows)
    states = [*_rest(0, 100 * MS, 100), *_rest(110 * MS, 151 * MS, 104)]
    efforts = _pulse(100 * MS, [4.0]) + _pulse(300 * MS, [3.0])
    got = read_bag(hand_bag(tmp_path / "short.bag", efforts, states), OPTIONS)
    assert got.left_out == [
        "pulse at t=1.100000 s: cut off by the end of the recording (no rest after it)",
        "pulse at t=1.300000 s: the joint was not at rest before it",
    ]
    # 50 ms of it, the last state of the recording: rest
    states.append((160 * MS, 104))
    got = read_bag(hand_bag(tmp_path / "end.bag", _pulse(100 * MS, [4.0]), states), OPTIONS)
    assert got.left_out == [] and got.table.column("final_position").to_pylist() == [104]


def test_a_zero_inside_a_pulse_and_the_regular_period_at_their_boundaries(tmp_path: Path) -> None:
    """A 0.0 followed exactly 1.5 sample periods later by a nonzero sample is inside the pulse;
    2 periods later it closes the pulse. An interval of exactly the sample period plus the jitter
    is regular; 1 ns more is not."""
    rest = _rest(0, 100 * MS, 100) + _rest(200 * MS, 400 * MS, 104)
    inside = [(100 * MS, 5.0), (101 * MS, 0.0), (102 * MS + MS // 2, 5.0), (103 * MS, 0.0)]
    got = read_bag(hand_bag(tmp_path / "inside.bag", inside, rest), _with(sample_period=PERIOD))
    assert got.left_out == []
    assert got.table.column("torque").to_pylist() == [[5.0, 0.0, 5.0]]
    split = [(100 * MS, 5.0), (101 * MS, 0.0), (103 * MS, 5.0), (104 * MS, 0.0)]
    got = read_bag(hand_bag(tmp_path / "split.bag", split, rest), _with(sample_period=PERIOD))
    assert got.table.column("torque").to_pylist() == [[5.0]]  # the second, from rest
    assert got.left_out == ["pulse at t=1.100000 s: did not come to rest before the next pulse"]
    # a recording that ends 1 ms after a 0.0 inside a pulse: one pulse, cut off
    ends = [(100 * MS, 5.0), (101 * MS, 0.0), (102 * MS, 5.0)]
    got = read_bag(hand_bag(tmp_path / "ends.bag", ends, rest), _with(sample_period=PERIOD))
    assert got.table.num_rows == 0
    assert got.left_out == ["pulse at t=1.100000 s: cut off by the end of the recording"]
    # a second 0.0 1 ms after the closing one is no sample of the pulse
    zeros = [(100 * MS, 5.0), (101 * MS, 0.0), (102 * MS, 0.0)]
    got = read_bag(hand_bag(tmp_path / "zeros.bag", zeros, rest), _with(sample_period=PERIOD))
    assert got.table.column("torque").to_pylist() == [[5.0]]
    # the sample period is the median interval of every pulse's messages, a cut-off one's too:
    # 3 and 1 ms in the pulse kept (closed by two 0.0), 1 ms in the one cut off at the end
    median = [(100 * MS, 5.0), (103 * MS, 5.0), (104 * MS, 0.0), (105 * MS, 0.0)]
    median += [(300 * MS, 5.0), (301 * MS, 5.0)]
    got = read_bag(hand_bag(tmp_path / "median.bag", median, rest), OPTIONS)
    assert got.sample_period == 0.001 and got.table.column("sample_period").to_pylist() == [0.001]
    assert got.left_out == ["pulse at t=1.300000 s: cut off by the end of the recording"]
    for late, kept in ((21 * MS, True), (21 * MS + 1, False)):
        efforts = [(100 * MS, 5.0), (100 * MS + late, 5.0), (101 * MS + late, 0.0)]
        path = hand_bag(tmp_path / f"late{late}.bag", efforts, rest)
        got = read_bag(path, _with(sample_period=PERIOD))
        assert (got.table.num_rows == 1) is kept and (got.left_out == []) is kept


def test_the_joint_is_read_by_its_name_and_other_states_are_skipped(tmp_path: Path) -> None:
    """States of two joints in either order, states naming only the other joint, and states that
    name the joint without a position: only the named joint's positions are read."""
    messages = [Message(EFFORT, t, v) for t, v in _pulse(100 * MS, [4.0])]
    for t in range(0, 300 * MS, 10 * MS):
        count = 100 if t < 100 * MS else 104
        messages.append(Message(JOINT_STATES, t, (["j2", "j1"], [_rad(900), _rad(count)], t)))
        messages.append(Message(JOINT_STATES, t + 3 * MS, (["j2"], [_rad(901)], t + 3 * MS)))
        messages.append(Message(JOINT_STATES, t + 6 * MS, (["j1"], [], t + 6 * MS)))
        late = t + 8 * MS  # the joints named in the other order
        messages.append(Message(JOINT_STATES, late, (["j1", "j2"], [_rad(count), _rad(902)], late)))
        last = t + 9 * MS  # two other joints
        messages.append(Message(JOINT_STATES, last, (["j3", "j2"], [_rad(903), _rad(903)], last)))
    bag = write_bag(tmp_path / "two.bag", messages, "bag")
    got = read_bag(bag, _with(joint="j1"))
    assert got.left_out == []
    row = got.table.to_pylist()[0]
    assert (row["initial_position"], row["final_position"]) == (100, 104)
    assert set(row["position"]) == {100, 104}
    other = read_bag(bag, _with(joint="j2"))  # j2 moves from 900 to 901 and back: never rests
    assert other.table.num_rows == 0
    with pytest.raises(DataError, match=r"name 3 joints \(j1, j2, j3\): choose one with") as err:
        read_bag(bag, OPTIONS)
    assert err.value.file == str(bag) and err.value.column == JOINT_STATES
    # no finite position of the joint: refused, naming the joint when it was given
    blind = [
        Message(m.topic, m.time, (m.value[0], [math.nan] * len(m.value[0]), m.value[2]))
        if m.topic == JOINT_STATES
        else m
        for m in messages
    ]
    bag = write_bag(tmp_path / "blind.bag", blind, "bag")
    with pytest.raises(DataError) as err:
        read_bag(bag, _with(joint="j1"))
    assert str(err.value).endswith("no joint state of joint 'j1' with a finite position")
    assert err.value.file == str(bag) and err.value.column == JOINT_STATES
    only = [m for m in blind if m.topic == EFFORT or m.value[0] == ["j1"]]
    bag = write_bag(tmp_path / "one_blind.bag", only, "bag")
    with pytest.raises(DataError) as err:
        read_bag(bag, OPTIONS)
    assert str(err.value).endswith(": no joint state with a finite position")
    assert err.value.column == JOINT_STATES


def test_a_clock_jump_is_told_by_the_stamped_states_only(tmp_path: Path) -> None:
    """States without a header stamp (0) are not compared; equal stamps are no jump; a stamp
    older than the last stamped one before it refuses the bag, naming both stamps and the log
    time of the older one."""
    efforts = _pulse(100 * MS, [4.0])
    states = [*_rest(0, 100 * MS, 100), *_rest(110 * MS, 300 * MS, 104)]
    stamps = [EPOCH + t for t, _ in states]  # the rig's clock: ROS time since the epoch
    stamps[3] = 0  # unstamped
    stamps[6] = stamps[5]  # the same stamp twice
    got = read_bag(hand_bag(tmp_path / "ok.bag", efforts, states, stamps=stamps), OPTIONS)
    assert got.table.num_rows == 1
    stamps[8] = 0
    stamps[9] = EPOCH + 65 * MS  # older than state 7's 70 ms, with the unstamped state 8 between
    with pytest.raises(DataError) as err:
        read_bag(hand_bag(tmp_path / "jump.bag", efforts, states, stamps=stamps), OPTIONS)
    assert str(err.value).endswith(
        "clock jump: the joint state stamped t=1700000000.065000 s (logged at t=1.090000 s) is "
        "older than the one before it, stamped t=1700000000.070000 s"
    )
    assert err.value.file == str(tmp_path / "jump.bag") and err.value.column == JOINT_STATES
    # 1 ns back, between stamps that are one float64 apart from the epoch: still a jump
    stamps = [EPOCH + t for t, _ in states]
    stamps[9] = stamps[8] - 1
    with pytest.raises(DataError, match=r"clock jump: the joint state stamped t=1700000000\.08"):
        read_bag(hand_bag(tmp_path / "ns.bag", efforts, states, stamps=stamps), OPTIONS)


def test_an_interrupted_pulse_at_the_boundaries_of_the_rest_in_its_pause(tmp_path: Path) -> None:
    """The states strictly inside the pause count, and one count held exactly ``settle`` is
    rest: the fragment before the pause is left out as interrupted and the pulse after it kept.
    Held 1 ms less, the two are one pulse at an irregular period."""
    before = _rest(0, 100 * MS, 100)
    after = _rest(300 * MS, 500 * MS, 110)
    efforts = [(100 * MS, 5.0), (101 * MS, 5.0), *_pulse(200 * MS, [6.0, 6.0])]
    for held, interrupted in ((50 * MS, True), (49 * MS, False)):
        # states at the effort's own log times (another count), and one count from 120 ms
        pause = [(101 * MS, 7), *_rest(120 * MS, 120 * MS + held, 103), (120 * MS + held, 103)]
        pause.append((200 * MS, 8))
        path = hand_bag(tmp_path / f"pause{held}.bag", efforts, before + pause + after)
        got = read_bag(path, _with(sample_period=PERIOD))
        (line,) = got.left_out
        if interrupted:
            assert line == (
                "pulse at t=1.100000 s: interrupted, no closing 0.0 (no effort sample for "
                "99.000 ms after t=1.101000 s)"
            )
            assert got.table.column("torque").to_pylist() == [[6.0, 6.0]]
            assert got.table.column("initial_position").to_pylist() == [103]
        else:
            assert "effort samples at an irregular period, 99.000 ms" in line
            assert got.table.num_rows == 0
    # the pause in the message to the µs: 99.00055 ms
    late = [(100 * MS, 5.0), (101 * MS, 5.0), *_pulse(200 * MS + 550, [6.0, 6.0])]
    pause = [*_rest(120 * MS, 180 * MS, 103)]
    got = read_bag(hand_bag(tmp_path / "us.bag", late, before + pause + after), OPTIONS)
    assert got.left_out[0].endswith("(no effort sample for 99.001 ms after t=1.101000 s)")
    # two states in the pause, 50 ms apart, suffice (the pulse after is then not known to have
    # started from rest: one state within the settle span before it)
    pause = [(120 * MS, 103), (170 * MS, 103)]
    got = read_bag(hand_bag(tmp_path / "two.bag", efforts, before + pause + after), OPTIONS)
    assert got.left_out == [
        "pulse at t=1.100000 s: interrupted, no closing 0.0 (no effort sample for 99.000 ms "
        "after t=1.101000 s)",
        "pulse at t=1.200000 s: the joint was not at rest before it",
    ]


def test_without_rosbags_a_bag_is_refused_naming_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Reading a bag needs the ``bags`` extra; without rosbags the message names it."""
    import sys

    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # the import fails
    (tmp_path / "a.bag").write_bytes(b"")
    with pytest.raises(UsageError) as err:
        read_bag(tmp_path / "a.bag", OPTIONS)
    assert str(err.value) == "reading ROS bags needs rosbags: pip install 'pulse-toolkit[bags]'"


def test_the_position_record_is_exact_at_log_times_since_the_epoch(tmp_path: Path) -> None:
    """Rosbag log times are ns since the epoch (~1.7e18), where float64 values are 256 ns apart:
    the sample instants are kept in integer ns, so a state logged 1 ns after an instant is held
    only from the next instant on (the instant at 105 ms, rounded to float64, would lie 56 ns
    past it). A regression test: the instants were computed in float64."""
    base = 1_700_000_000 * 10**9
    base += (200 - (base + T0 + 105 * MS) % 256) % 256  # the 105 ms instant: 200 mod 256
    efforts = [(base + t, v) for t, v in _pulse(100 * MS, [5.0, 5.0, -2.5])]
    states = [*_rest(0, 100 * MS, 100), (105 * MS + 1, 103), *_rest(110 * MS, 240 * MS, 104)]
    states = [(base + t, c) for t, c in states]
    got = read_bag(hand_bag(tmp_path / "epoch.bag", efforts, states), OPTIONS)
    (row,) = got.table.to_pylist()
    assert row["experiment_id"] == f"epoch.bag@{base + T0 + 100 * MS}"
    assert row["position"] == [100] * 6 + [103] * 4 + [104] * 51


def test_a_missing_bag_and_the_schema_of_an_empty_table(tmp_path: Path) -> None:
    """A bag that does not exist is named as a missing bag; a bag whose pulses are all left out
    gives an empty table with the experiments schema's types all the same."""
    from toolkit.errors import MissingFileError

    with pytest.raises(MissingFileError) as err:
        read_bag(tmp_path / "absent.bag", OPTIONS)
    assert str(err.value) == f"{tmp_path / 'absent.bag'}: no such bag"
    schema = pa.schema(
        {
            "experiment_id": pa.string(),
            "amplitude": pa.float64(),
            "duration": pa.float64(),
            "torque": pa.list_(pa.float64()),
            "sample_period": pa.float64(),
            "initial_position": pa.int64(),
            "final_position": pa.int64(),
            "position": pa.list_(pa.int64()),
        }
    )
    states = _rest(0, 100 * MS, 100)  # no rest after the pulse
    got = read_bag(hand_bag(tmp_path / "none.bag", _pulse(100 * MS, [4.0]), states), OPTIONS)
    assert got.table.num_rows == 0 and got.table.schema == schema
    states += _rest(110 * MS, 300 * MS, 104)
    got = read_bag(hand_bag(tmp_path / "one.bag", _pulse(100 * MS, [4.0]), states), OPTIONS)
    assert got.table.num_rows == 1 and got.table.schema == schema


def test_the_settle_span_the_next_pulse_and_the_last_instant_to_the_ns(tmp_path: Path) -> None:
    """A settle span of 1 s is 1e9 ns exactly (a run of exactly 1 s is rest); a pulse is left out
    when its rest has lasted the settle span only after the next pulse's first sample, even
    before that pulse's last; the record ends at the last sample instant at or before the end of
    the settle span (a rest that starts 1 ns before 110 ms lasts it at 160 ms - 1 ns: instants
    0 .. 59 ms)."""
    states = [*_rest(0, 1000 * MS, 100, 100 * MS), *_rest(1100 * MS, 2101 * MS, 104, 100 * MS)]
    path = hand_bag(tmp_path / "long.bag", _pulse(1000 * MS, [4.0]), states)
    got = read_bag(path, _with(settle=1.0))
    assert got.left_out == [] and got.table.column("final_position").to_pylist() == [104]
    # the rest after pulse 1 lasts 50 ms at 160 ms; pulse 2 from 159 to its 0.0 at 161 ms
    efforts = _pulse(100 * MS, [4.0]) + _pulse(159 * MS, [3.0, 3.0])
    states = [*_rest(0, 100 * MS, 100), *_rest(110 * MS, 300 * MS, 104)]
    got = read_bag(hand_bag(tmp_path / "next.bag", efforts, states), OPTIONS)
    assert got.left_out == ["pulse at t=1.100000 s: did not come to rest before the next pulse"]
    assert got.table.column("torque").to_pylist() == [[3.0, 3.0]]
    states = [*_rest(0, 100 * MS, 100), *_rest(110 * MS - 1, 300 * MS, 104)]
    got = read_bag(hand_bag(tmp_path / "last.bag", _pulse(100 * MS, [4.0]), states), OPTIONS)
    assert got.table.column("position").to_pylist() == [[100] * 10 + [104] * 50]


def test_the_sample_period_from_few_intervals_and_a_late_closing_zero(tmp_path: Path) -> None:
    """The sample period from one interval, and from the intervals of each pulse up to its
    closing 0.0 only (not to the message after it); a closing 0.0 later than the sample period
    plus the jitter makes the pulse irregular, also when the joint rested before it (no new
    pulse starts at a 0.0)."""
    rest = _rest(0, 100 * MS, 100) + _rest(200 * MS, 400 * MS, 104)
    got = read_bag(hand_bag(tmp_path / "one.bag", _pulse(100 * MS, [5.0]), rest), OPTIONS)
    assert got.sample_period == 0.001 and got.table.num_rows == 1
    # pulses of 1 ms and 3 + 1 ms, 49 ms from the first's 0.0 to a second 0.0
    efforts = [(100 * MS, 5.0), (101 * MS, 0.0), (150 * MS, 0.0)]
    efforts += [(200 * MS, 5.0), (203 * MS, 5.0), (204 * MS, 0.0)]
    got = read_bag(hand_bag(tmp_path / "few.bag", efforts, rest), OPTIONS)
    assert got.sample_period == 0.001
    pause = _rest(110 * MS, 190 * MS, 103)  # rest between the last sample and the 0.0
    efforts = [(100 * MS, 5.0), (101 * MS, 5.0), (200 * MS, 0.0)]
    got = read_bag(
        hand_bag(tmp_path / "late.bag", efforts, _rest(0, 100 * MS, 100) + pause + rest[10:]),
        _with(sample_period=PERIOD),
    )
    assert got.table.num_rows == 0
    (line,) = got.left_out
    assert line.startswith("pulse at t=1.100000 s: effort samples at an irregular period, 99.000")


def test_a_ros2_bag_without_message_definitions_is_read_with_the_humble_types(
    tmp_path: Path,
) -> None:
    """rosbag2 before Iron stores no message definitions; such a bag is deserialized with the
    ROS 2 Humble types (here a bag whose definitions are deleted)."""
    import sqlite3

    efforts = _pulse(100 * MS, [5.0, 5.0])
    states = [*_rest(0, 100 * MS, 100), *_rest(110 * MS, 300 * MS, 104)]
    messages = [Message(EFFORT, t, v) for t, v in efforts]
    messages += [Message(JOINT_STATES, t, (["j1"], [_rad(c)], t)) for t, c in states]
    bag = write_bag(tmp_path / "humble", messages, "db3")
    (storage,) = bag.glob("*.db3")
    with sqlite3.connect(storage) as db:
        db.execute("DELETE FROM message_definitions")
    db.close()
    got = read_bag(bag, OPTIONS)
    assert got.left_out == []
    assert got.table.column("torque").to_pylist() == [[5.0, 5.0]]
    assert got.table.column("final_position").to_pylist() == [104]


def test_a_long_sample_period_to_the_ns(tmp_path: Path) -> None:
    """At a sample period of 1 s, a 0.0 followed 1.5 s + 1 ns later by a nonzero sample closes
    the pulse, and with a jitter of 1.5 s an interval of 2.5 s + 1 ns is irregular: the
    thresholds are 1.5 sample periods and the sample period plus the jitter, to the ns."""
    s = 1000 * MS
    states = [*_rest(0, 100 * MS, 100), *_rest(1110 * MS, 4000 * MS, 104)]
    efforts = [(100 * MS, 5.0), (1100 * MS, 0.0), (2600 * MS + 1, 5.0), (3600 * MS + 1, 0.0)]
    got = read_bag(hand_bag(tmp_path / "close.bag", efforts, states), _with(sample_period=1.0))
    assert got.left_out == [] and got.table.column("torque").to_pylist() == [[5.0], [5.0]]
    states = [*_rest(0, 100 * MS, 100), *_rest(3700 * MS, 3800 * MS, 104)]
    efforts = [(100 * MS, 5.0), (100 * MS + 2 * s + s // 2 + 1, 5.0), (3600 * MS + 1, 0.0)]
    path = hand_bag(tmp_path / "late.bag", efforts, states)
    got = read_bag(path, _with(sample_period=1.0, jitter=1.5))
    (line,) = got.left_out
    assert "irregular period, 2500.000 ms between" in line and got.table.num_rows == 0
