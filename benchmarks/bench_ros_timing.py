"""Benchmark: the sample timing of the two ROS 1 nodes, roscpp (C runtime) against rospy.

Both nodes of one ``toolkit export --target ros1`` package (built with ``catkin_make``) emit
1,000 pulses each at the table's sample period (1 ms), under a real ``roscore`` on loopback:
a constant joint state (``rostopic pub -r 200``, stamped now) and a latched target 70 counts
away make every pulse period start the same 10-sample pulse (the toy table's blend for 70
counts) and its closing zero. The subscriber that stamps the arrivals is ``rosbag record
--tcpnodelay`` (roscpp: each message is stamped with the receive time in its callback); the bag
is read back with Debian's ``rosbag`` module.

Per node and over the first 1,000 complete pulses (11 messages each):

- sample-interval error: arrival of sample k+1 minus arrival of sample k, minus the sample
  period; p50, p99 and max of its absolute value [s];
- missed deadlines: samples arriving more than half a sample period after their deadline
  (first arrival of the pulse + k sample periods): the sample lands in the next period.

The baseline is the rospy node measured in the same run, on the same table, topics and
subscriber. Reported: both nodes' figures and the ratio of their p99 interval errors (rospy to
roscpp: how many times tighter the C++ node holds the period). The pulse period is shortened
from the design's 0.08 s to 0.02 s to emit 1,000 pulses in 20 s per node; it changes nothing the
timing depends on (the pulse is emitted the same way whatever the pause after it), but the table
no longer carries a convergence guarantee: it is for timing only. Targets: roscpp p99 under 10 %
of the sample period, no missed deadline. The figures depend on the machine and its load
(2 cores here; the other node is stopped while one is measured).

Run: ``.venv/bin/python benchmarks/bench_ros_timing.py [--pulses N]``. The last line is JSON.
Needs Debian's ros-core, python3-rosbag, catkin and libroscpp-dev.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.test_export_c import toy_table
from tests.test_export_ros1 import SYSTEM_PYTHON, catkin_build, ros_session
from tests.test_export_ros1_runner import stop_recorder
from toolkit.controller import ControllerTable, pulse
from toolkit.export import export

PULSE_PERIOD = 0.02
ERROR = 70
TARGET_P99_FRACTION = 0.10

READ_BAG = r"""
import json, sys, rosbag
with rosbag.Bag(sys.argv[1]) as bag:
    rows = [(t.to_sec(), m.data) for _, m, t in bag.read_messages(topics=["/effort_command"])]
json.dump(rows, sys.stdout)
"""


def table() -> ControllerTable:
    """The toy design with a 0.02 s pulse period (timing only: no guarantee)."""
    doc = toy_table().to_dict()
    doc["pulse_period"] = PULSE_PERIOD
    doc.pop("pulse_period_rule", None)
    return ControllerTable(doc)


def record(
    package: Path, node_cmd: list[str], pulses: int, home: Path
) -> list[tuple[float, float]]:
    """(arrival [s], effort [N·m]) of every effort message while the node emits ``pulses``."""
    home.mkdir()
    bag = home / "effort.bag"
    with ros_session(home) as ros:
        ros.run(
            ["rosparam", "load", str(package / "config/pulse_controller.yaml"), "/pulse_controller"]
        )
        recorder = ros.spawn(
            "rosbag",
            ["rosbag", "record", "--tcpnodelay", "-O", str(bag), "/effort_command"],
        )
        ros.spawn(
            "states",
            [
                "rostopic",
                "pub",
                "-s",
                "-r",
                "200",
                "/joint_states",
                "sensor_msgs/JointState",
                "{header: {stamp: now}, name: [j], position: [0.0]}",
            ],
        )
        ros.spawn(
            "target", ["rostopic", "pub", "-l", "/target", "std_msgs/Int64", f"data: {ERROR}"]
        )
        time.sleep(2.0)  # the recorder and the publishers connected
        node = ros.spawn("node", node_cmd)
        # start-up (the 0.2 s timing check), then the pulses, then a margin of 10 %
        deadline = time.monotonic() + 5.0 + 1.1 * pulses * PULSE_PERIOD
        while time.monotonic() < deadline:
            if node.poll() is not None:
                raise SystemExit(f"the node stopped: {ros.log('node')}")
            time.sleep(0.5)
        ros.stop(node)
        time.sleep(1.0)
        stop_recorder(ros, recorder, bag)
    out = subprocess.run(
        [SYSTEM_PYTHON, "-c", READ_BAG, str(bag)], capture_output=True, text=True, check=True
    )
    return [(float(t), float(v)) for t, v in json.loads(out.stdout)]


def figures(
    rows: list[tuple[float, float]], shape: list[float], period: float, pulses: int
) -> dict:
    """Interval errors and missed deadlines over the first ``pulses`` complete pulses."""
    expect = [*shape, 0.0]
    n = len(expect)
    values = [v for _, v in rows]
    times = np.array([t for t, _ in rows])
    starts = [i for i in range(len(values) - n + 1) if values[i : i + n] == expect]
    complete = []
    for i in starts:  # pulses do not overlap: every start is n messages after the last
        if not complete or i >= complete[-1] + n:
            complete.append(i)
    if len(complete) < pulses:
        raise SystemExit(f"only {len(complete)} complete pulses recorded, {pulses} wanted")
    arrivals = np.array([times[i : i + n] for i in complete[:pulses]])
    interval_error = np.abs(np.diff(arrivals, axis=1) - period).ravel()
    lateness = arrivals - (arrivals[:, :1] + np.arange(n) * period)
    return {
        "pulses": pulses,
        "samples": int(arrivals.size),
        "interval_error_p50": float(np.percentile(interval_error, 50)),
        "interval_error_p99": float(np.percentile(interval_error, 99)),
        "interval_error_max": float(interval_error.max()),
        "missed_deadlines": int((lateness > period / 2).sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pulses", type=int, default=1000)
    args = parser.parse_args()
    t = table()
    shape = [float(v) for v in pulse(t, ERROR)]
    with tempfile.TemporaryDirectory(prefix="bench_ros_timing_") as tmp:
        root = Path(tmp)
        package = root / "pulse_controller"
        export(t, target="ros1", out=package, counts_per_rev=4096)
        devel = catkin_build(package, root / "ws")
        nodes = {
            "cpp": [str(devel / "pulse_controller_cpp_node")],
            "py": [SYSTEM_PYTHON, str(package / "scripts/pulse_controller_node")],
        }
        result = {}
        for name, cmd in nodes.items():
            rows = record(package, cmd, args.pulses, root / name)
            result[name] = figures(rows, shape, t.sample_period, args.pulses)
    print(
        f"sample period {t.sample_period * 1e3:g} ms, {args.pulses} pulses of {len(shape)} "
        f"samples + 0.0 per node, arrivals stamped by rosbag record --tcpnodelay"
    )
    print(f"{'node':6} {'p50 [µs]':>9} {'p99 [µs]':>9} {'max [µs]':>9} {'missed':>7}")
    for name, f in result.items():
        print(
            f"{name:6} {f['interval_error_p50'] * 1e6:9.1f} {f['interval_error_p99'] * 1e6:9.1f} "
            f"{f['interval_error_max'] * 1e6:9.1f} {f['missed_deadlines']:7d}"
        )
    ratio = result["py"]["interval_error_p99"] / result["cpp"]["interval_error_p99"]
    print(f"p99 interval error: rospy {ratio:.1f}x the roscpp node's (baseline: rospy)")
    target = TARGET_P99_FRACTION * t.sample_period
    print(
        json.dumps(
            {
                "benchmark": "ros_timing",
                "sample_period": t.sample_period,
                "cpp": result["cpp"],
                "py": result["py"],
                "p99_ratio_py_to_cpp": ratio,
                "target_cpp_p99": target,
                "cpp_p99_within_target": result["cpp"]["interval_error_p99"] < target,
                "cpp_no_missed_deadline": result["cpp"]["missed_deadlines"] == 0,
            }
        )
    )


if __name__ == "__main__":
    main()
