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
