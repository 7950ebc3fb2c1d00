"""Tests of the experiment runner of the ros1 export, end to end under ROS 1.

A real ``roscore``, the bundled simulated joint as a ROS node (``toolkit.export.ros1_rig``, which
logs every pulse it applies), the exported runner executing a plan of rectangular and general
pulses, and ``rosbag record`` of the joint states and the effort: the runner's CSV, the bag and
the joint's own log must hold the same experiments (the planned torque samples, the same
readings before and after), and ``toolkit ingest`` of the CSV and of the bag must give the
response table the joint's own log gives. The runner is interrupted once (SIGINT) and resumed:
no experiment lost, none twice.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.conftest import import_or_skip
from tests.test_export_c import toy_table
from tests.test_export_ros1 import (
    SYSTEM_PATH,
    SYSTEM_PYTHON,
    _records,
    _ros1_missing,
    require,
    ros_session,
)
from tests.test_export_ros1 import paper_table as paper_table  # a fixture
from toolkit.certify import field_check
from toolkit.controller import ControllerTable
from toolkit.export import export
from toolkit.ingest import BagOptions, ingest, read_bag
from toolkit.plans import Plan
from toolkit.sim import load_rig

RIG = load_rig("paper")
PERIOD = RIG.sample_period


def _plan() -> Plan:
    """Two rectangular pulses and a two-level one, three repeats each."""
    frame = pd.DataFrame(
        {
            "amplitude": [12.0, -16.0, np.nan],
            "duration": [0.003, 0.005, np.nan],
            "torque": [None, None, np.array([14.5, 14.5, 14.5, 7.25, 7.25])],
            "sample_period": [PERIOD] * 3,
            "repeats": [3, 3, 3],
        }
    )
    return Plan(frame, {"kind": "test"})


def _rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _rig_table(records: list[dict]) -> pa.Table:
    """The joint's own log as experiments."""
    n = len(records)
    return pa.table(
        {
            "experiment_id": [f"rig-{r['pulse']}" for r in records],
            "amplitude": pa.nulls(n, pa.float64()),
            "duration": pa.nulls(n, pa.float64()),
            "torque": pa.array([r["samples"] for r in records], pa.list_(pa.float64())),
            "sample_period": [PERIOD] * n,
            "initial_position": pa.array([r["reading_before"] for r in records], pa.int64()),
            "final_position": pa.array([r["reading_after"] for r in records], pa.int64()),
        }
    )


#: The controller node's error at each pulse period (std_msgs/Int64 [counts]).
ERROR_TOPIC = "/pulse_controller/error"


def _messages(bag: Path, topic: str) -> list:
    """The ``data`` of every message of a topic of a ROS 1 bag, in log order."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        assert connections, f"no {topic} in {bag}"
        return [
            reader.deserialize(raw, c.msgtype).data
            for c, _, raw in reader.messages(connections=connections)
        ]


def stop_recorder(ros, recorder: subprocess.Popen, bag: Path) -> None:
    """SIGINT to ``rosbag record`` and wait (up to 60 s) until it has closed the bag: its C++
    recorder writes ``NAME.bag.active`` and renames it when done. The Python wrapper around it
    may exit first (Debian's 1.15 raises in its SIGINT handler), so the bag is waited for, not
    the wrapper, before anything left in the group is killed."""
    os.killpg(recorder.pid, signal.SIGINT)
    deadline = time.monotonic() + 60
    while not bag.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    ros.stop(recorder)
    assert bag.exists(), f"rosbag record left no {bag.name}: {ros.log('rosbag')}"


def _wait(proc: subprocess.Popen, seconds: float, what: str, log: str) -> None:
    try:
        proc.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{what} did not finish in {seconds} s: {log}") from None


@pytest.mark.ros
def test_runner_executes_a_plan_and_its_bag_gives_the_same_experiments(tmp_path: Path) -> None:
    require(_ros1_missing())
    if not Path("/usr/bin/rosbag").exists():
        require("rosbag is not installed (Debian: apt-get install python3-rosbag)")
    import_or_skip("rosbags", "rosbags is not installed (pip install 'pulse-toolkit[bags]')")
    package = tmp_path / "pulse_controller"
    export(toy_table(), target="ros1", uncertified=True, out=package,
           counts_per_rev=RIG.counts_per_rev, joint_name="j1")  # fmt: skip
    plan = _plan()
    plan_json = tmp_path / "plan.json"
    plan.write(plan_json)
    shapes = json.loads(plan_json.read_text())["shapes"]
    planned = [s["samples"] for s in shapes for _ in range(s["repeats"])]
    assert planned[0] == [12.0] * 3 and planned[3] == [-16.0] * 5
    out, rig_log, bag = tmp_path / "experiments.csv", tmp_path / "rig.jsonl", tmp_path / "run.bag"
    home = tmp_path / "home"
    home.mkdir()
    runner = [
        SYSTEM_PYTHON,
        str(package / "scripts/pulse_controller_runner"),
        f"_plan:={plan_json}",
        f"_out:={out}",
        f"_counts_per_rev:={RIG.counts_per_rev}",
        "_joint_name:=j1",
        "_min_subscribers:=2",  # the joint and the recorder
    ]
    with ros_session(home) as ros:
        ros.spawn_rig(300000, 5, rig_log)
        recorder = ros.spawn(
            "rosbag",
            ["rosbag", "record", "--tcpnodelay", "-O", str(bag), "/joint_states",
             "/effort_command"],
        )  # fmt: skip
        ros.wait_sent("/rig", "/joint_states", "/record")  # the recorder subscribed
        first = ros.spawn("runner", runner)
        deadline = time.monotonic() + 60
        while len(_rows(out)) < 3 and time.monotonic() < deadline:
            assert first.poll() is None, ros.log("runner")
            time.sleep(0.05)
        os.killpg(first.pid, signal.SIGINT)  # stop: the experiment under way finishes
        _wait(first, 30, "the interrupted runner", ros.log("runner"))
        assert first.returncode == 0, ros.log("runner")
        stopped = len(_rows(out))
        assert 3 <= stopped < 9, stopped
        assert f"stopped after {stopped} of 9 experiments" in ros.log("runner")
        second = ros.spawn("runner2", runner)
        _wait(second, 120, "the resumed runner", ros.log("runner2"))
        assert second.returncode == 0, ros.log("runner2")
        assert f"9 experiments in {plan_json}, {stopped} already in {out}" in ros.log("runner2")
        # the recorder has the rest after the last pulse: 20 more states (0.2 s, settle 0.05 s)
        ros.wait_sent("/rig", "/joint_states", "/record", more=20)
        stop_recorder(ros, recorder, bag)
    rows = _rows(out)
    records = _records(rig_log)
    assert len(rows) == 9 and len({r["experiment_id"] for r in rows}) == 9
    assert len(records) == 9
    for row, rec, samples in zip(rows, records, planned, strict=True):
        assert rec["samples"] == samples  # the planned pulse reached the joint, bit for bit
        assert int(row["initial_position"]) == rec["reading_before"]
        assert int(row["final_position"]) == rec["reading_after"]
    assert rows[0]["amplitude"] == "12.0" and rows[0]["duration"] == "0.003"
    assert rows[6]["torque"] == "14.5 14.5 14.5 7.25 7.25"
    # the bag holds the same nine experiments
    options = BagOptions(counts_per_rev=RIG.counts_per_rev, sample_period=PERIOD)
    saved = tmp_path / "from_bag.parquet"
    response = ingest(bag, bag=options, fit=False, save_experiments=saved)
    from_bag = response.to_frame()
    cut = pq.read_table(saved)
    assert cut.column("torque").to_pylist() == [r["samples"] for r in records], (
        response.summary(verbose=True)  # what the cut left out, and why
    )
    disp = np.subtract(cut.column("final_position"), cut.column("initial_position"))
    assert disp.tolist() == [r["reading_after"] - r["reading_before"] for r in records]
    # The runner rests rest_margin (0.02 s) beyond the settle span before each pulse: in the
    # recorder's log times, a few ms off the runner's, every rest still lasts 10 ms beyond it.
    # (Waiting exactly the settle span, the runner left runs of 47-50 ms in the bag under load.)
    slack = BagOptions(counts_per_rev=RIG.counts_per_rev, sample_period=PERIOD, settle=0.06)
    longer = read_bag(bag, slack)
    assert longer.table.column("torque").to_pylist() == [r["samples"] for r in records], (
        longer.left_out
    )
    from_csv = ingest(out, fit=False).to_frame()
    from_rig = ingest(_rig_table(records), fit=False).to_frame()
    keep = [c for c in from_rig.columns if "settl" not in c]
    assert from_bag[keep].equals(from_rig[keep])
    assert from_csv[keep].equals(from_rig[keep])
    assert len(from_rig) == 3 and list(from_rig["n"]) == [3, 3, 3]


@pytest.mark.ros
def test_runner_refuses_a_plan_that_is_not_json(tmp_path: Path) -> None:
    require(_ros1_missing())
    package = tmp_path / "pulse_controller"
    export(
        toy_table(), target="ros1", uncertified=True, out=package, counts_per_rev=RIG.counts_per_rev
    )
    plan = tmp_path / "plan.parquet"
    _plan().write(plan)
    home = tmp_path / "home"
    home.mkdir()
    with ros_session(home) as ros:
        proc = ros.spawn(
            "runner",
            [SYSTEM_PYTHON, str(package / "scripts/pulse_controller_runner"), f"_plan:={plan}",
             f"_out:={tmp_path / 'x.csv'}", f"_counts_per_rev:={RIG.counts_per_rev}"],
        )  # fmt: skip
        _wait(proc, 30, "the runner", ros.log("runner"))
        assert proc.returncode == 1
        assert (
            f"{plan} is not a plan as JSON (write one with `toolkit plan ... --out plan.json`)"
            in (ros.log("runner"))
        )
        missing = ros.spawn(
            "missing",
            [SYSTEM_PYTHON, str(package / "scripts/pulse_controller_runner"),
             f"_plan:={tmp_path / 'nope.json'}", f"_out:={tmp_path / 'x.csv'}",
             f"_counts_per_rev:={RIG.counts_per_rev}"],
        )  # fmt: skip
        _wait(missing, 30, "the runner", ros.log("missing"))
        assert missing.returncode == 1
        assert f"cannot read the plan {tmp_path / 'nope.json'}: No such file" in ros.log("missing")
        assert "Traceback" not in ros.log("runner") + ros.log("missing")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("kind", ["rect", "general"])
def test_plan_json_lists_the_samples_to_emit(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "plan.json"
    _plan().write(path)
    doc = json.loads(path.read_text())
    assert doc["metadata"] == {"kind": "test"}
    shape = doc["shapes"][0 if kind == "rect" else 2]
    if kind == "rect":
        assert shape == {
            "amplitude": 12.0, "duration": 0.003, "torque": None, "samples": [12.0] * 3,
            "sample_period": PERIOD, "repeats": 3,
        }  # fmt: skip
    else:
        assert shape["torque"] == shape["samples"] == [14.5, 14.5, 14.5, 7.25, 7.25]
        assert shape["amplitude"] is None and shape["duration"] is None
    path.write_text("")
    _plan().write(path)  # rewritten whole, byte for byte the same
    assert json.loads(path.read_text()) == doc


@pytest.mark.ros
def test_runner_needs_only_rospy_and_the_standard_library(tmp_path: Path) -> None:
    import ast

    package = tmp_path / "pulse_controller"
    export(
        toy_table(),
        target="ros1",
        uncertified=True,
        out=package,
        counts_per_rev=4096,
        joint_name="j1",
    )
    script = package / "scripts/pulse_controller_runner"
    assert os.access(script, os.X_OK) and script.read_text().startswith("#!/usr/bin/env python3")
    imported = set()
    for n in ast.walk(ast.parse(script.read_text())):
        if isinstance(n, ast.Import):
            imported |= {a.name.split(".")[0] for a in n.names}
        elif isinstance(n, ast.ImportFrom):
            imported.add((n.module or "").split(".")[0])
    ros = {"rospy", "sensor_msgs", "std_msgs"}
    assert imported - ros <= set(sys.stdlib_module_names), imported - ros
    assert imported & ros == ros
    if Path("/usr/bin/roslaunch").exists():
        out = subprocess.run(
            ["roslaunch", "--dump-params", "pulse_controller", "pulse_controller_runner.launch",
             "plan:=/p.json", "out:=/e.csv", "move_span:=40"],
            env={"PATH": SYSTEM_PATH, "HOME": str(tmp_path), "ROS_HOME": str(tmp_path / "ros"),
                 "ROS_PACKAGE_PATH": str(tmp_path)},
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        assert "/pulse_controller_runner/plan: /p.json" in out.stdout
        assert "/pulse_controller_runner/counts_per_rev: 4096" in out.stdout
        assert "/pulse_controller_runner/joint_name: j1" in out.stdout
        assert "/pulse_controller_runner/move_span: 40" in out.stdout
        assert "/pulse_controller_runner/rest_margin: 0.02" in out.stdout


@pytest.mark.ros
def test_controller_at_work_recorded_in_a_bag_is_field_checked(
    paper_table: ControllerTable,
    tmp_path: Path,
) -> None:
    """The exported controller node positions the simulated joint to a series of targets while
    ``rosbag record`` runs; every pulse it applied is an experiment from rest in the bag, and the
    field check of the table on that bag agrees with the table's own certificate at every d
    operation exercised (and lists the others as gaps)."""
    require(_ros1_missing())
    if not Path("/usr/bin/rosbag").exists():
        require("rosbag is not installed (Debian: apt-get install python3-rosbag)")
    import_or_skip("rosbags", "rosbags is not installed (pip install 'pulse-toolkit[bags]')")
    package = tmp_path / "pulse_controller"
    export(paper_table, target="ros1", uncertified=True, out=package,
           counts_per_rev=RIG.counts_per_rev, joint_name="j1")  # fmt: skip
    start = 500_000
    targets = [start + d for d in (90, 20, -60, 40, -110, -20, 70)]
    rig_log, bag = tmp_path / "rig.jsonl", tmp_path / "work.bag"
    home = tmp_path / "home"
    home.mkdir()
    with ros_session(home) as ros:
        ros.run(
            ["rosparam", "load", str(package / "config/pulse_controller.yaml"), "/pulse_controller"]
        )
        ros.spawn_rig(start, 8, rig_log, "--rate", "500")
        recorder = ros.spawn(
            "rosbag",
            ["rosbag", "record", "--tcpnodelay", "-O", str(bag), "/joint_states",
             "/effort_command", ERROR_TOPIC],
        )  # fmt: skip
        ros.wait_sent("/rig", "/joint_states", "/record")
        node = ros.spawn("node", [SYSTEM_PYTHON, str(package / "scripts/pulse_controller_node")])
        # the recorder connected to the node's effort and error publishers
        ros.wait_sent("/pulse_controller", "/effort_command", "/record")
        ros.wait_sent("/pulse_controller", ERROR_TOPIC, "/record")
        for target in targets:
            pub = ros.spawn(
                "target", ["rostopic", "pub", "-l", "/target", "std_msgs/Int64", f"data: {target}"]
            )
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                assert node.poll() is None, ros.log("node")
                records = _records(rig_log)
                at = records[-1]["reading_after"] if records else start
                if abs(target - at) <= paper_table.deadzone:
                    break
                time.sleep(0.05)
            else:
                raise AssertionError(f"target {target} not reached: {ros.log('node')}")
            time.sleep(8 * paper_table.pulse_period)  # settled: no pulse follows
            ros.stop(pub)
        ros.stop(node)
        # the recorder has the rest after the last pulse: 50 more states (0.1 s at 500 Hz)
        ros.wait_sent("/rig", "/joint_states", "/record", more=50)
        stop_recorder(ros, recorder, bag)
    records = _records(rig_log)
    assert len(records) >= len(targets)
    # at rest: 20 ms at one count (10 joint states at 500 Hz); the node pulses every 0.1 s
    options = BagOptions(counts_per_rev=RIG.counts_per_rev, sample_period=PERIOD, settle=0.02)
    cut = read_bag(bag, options)
    # every pulse the joint logged is in the bag, or left out there with its reason (under load
    # a late sample can stretch a pulse beyond the jitter allowed)
    assert cut.table.num_rows + len(cut.left_out) == len(records), cut.left_out
    assert cut.table.num_rows >= len(records) // 2
    logged = {(r["reading_before"], r["reading_after"]): r["samples"] for r in records}
    for before, after, torque in zip(
        cut.table.column("initial_position").to_pylist(),
        cut.table.column("final_position").to_pylist(),
        cut.table.column("torque").to_pylist(),
        strict=True,
    ):
        assert logged[(before, after)] == torque
    check = field_check(paper_table, bag, bag=options)
    seen = check.frame[check.frame["n"] > 0]
    # the error each pulse was emitted for, as the node published it (~error, every pulse
    # period): the target minus the latest reading it had, the reading before the pulse when its
    # states come on time (under load a late one can be a reading of the joint still moving)
    errors = _messages(bag, ERROR_TOPIC)
    pulsed = [e for e in errors if len(paper_table.pulse(e))]
    assert len(pulsed) == len(records), (errors, [r["samples"] for r in records])
    for rec, error in zip(records, pulsed, strict=True):
        assert rec["samples"] == [float(v) for v in paper_table.pulse(error)]
    emitted = set(pulsed)
    # exercised: exactly the d whose pulse is among the pulses the bag holds
    in_bag = {tuple(t) for t in cut.table.column("torque").to_pylist()}
    expected = {
        d
        for d in range(-paper_table.range, paper_table.range + 1)
        if abs(d) > paper_table.deadzone and tuple(float(v) for v in paper_table.pulse(d)) in in_bag
    }
    assert {int(d) for d in seen["d"]} == expected
    assert {e for e in emitted if abs(e) <= paper_table.range} & expected
    assert check.disagree == [], check.summary()
    assert check.holds, check.summary()
    assert len(check.gaps) == len(check.frame) - len(seen) > 0
