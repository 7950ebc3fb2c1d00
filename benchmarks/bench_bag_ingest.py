"""Benchmark: ``toolkit ingest`` of a ROS bag of 100,000 pulses, against rosbags reading it alone.

The bag is written here with ``rosbags`` (ROS 1 format): a session of 100,000 pulses from rest,
as the experiment runner of the ROS 1 export produces one: 5 effort samples at 1 ms and a closing
0.0 per pulse (``std_msgs/Float64``), joint states (``sensor_msgs/JointState``, one joint) every
10 ms, 60 ms of rest before each pulse and 30 ms after it. The displacements are drawn from a
fixed seed (writing the bag is not timed).

Ours: :func:`toolkit.ingest.read_bag` (read, deserialise, cut into experiments, the position
records) and then the whole ingest of those experiments (validation, shapes, bounds).
Baseline: the same messages read and deserialised with ``rosbags.highlevel.AnyReader`` alone,
each message's fields touched (the floor any reader of the bag pays). Both are timed in the same
run, best of two. Peak memory: ``tracemalloc`` peak of ``read_bag`` relative to the bag's size
on disk. Targets: ``read_bag`` within 2x the baseline, the whole ingest within 3x.

Run: ``.venv/bin/python benchmarks/bench_bag_ingest.py [--pulses N]``. The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from toolkit.ingest import BagOptions, ingest, read_bag

CPR = 1_024_000
MS = 1_000_000
READ_TARGET, INGEST_TARGET = 2.0, 3.0


def write_session(path: Path, pulses: int, seed: int = 1) -> None:
    """A ROS 1 bag of ``pulses`` pulses from rest (see the module docstring)."""
    store = get_typestore(Stores.ROS1_NOETIC)
    js = store.types["sensor_msgs/msg/JointState"]
    header = store.types["std_msgs/msg/Header"]
    stamp_t = store.types["builtin_interfaces/msg/Time"]
    f64 = store.types["std_msgs/msg/Float64"]
    rng = np.random.default_rng(seed)
    amplitudes = rng.choice([-14.0, -10.0, 10.0, 14.0], size=pulses)
    moves = rng.integers(1, 120, size=pulses) * np.sign(amplitudes).astype(np.int64)
    raw_effort = {v: store.serialize_ros1(f64(data=float(v)), "std_msgs/msg/Float64") for v in
                  (-14.0, -10.0, 10.0, 14.0, 0.0)}  # fmt: skip
    position = 0
    t = 10**9
    with Writer(path) as w:
        c_state = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=store)
        c_eff = w.add_connection("/effort_command", "std_msgs/msg/Float64", typestore=store)

        def state(at: int) -> None:
            msg = js(
                header=header(seq=0, stamp=stamp_t(sec=at // 10**9, nanosec=at % 10**9),
                              frame_id=""),
                name=["j1"],
                position=np.array([position * 2 * math.pi / CPR]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )  # fmt: skip
            w.write(c_state, at, store.serialize_ros1(msg, "sensor_msgs/msg/JointState"))

        for k in range(pulses):
            for i in range(6):  # 60 ms at rest
                state(t + i * 10 * MS)
            t += 60 * MS
            for i, v in enumerate([amplitudes[k]] * 5 + [0.0]):
                w.write(c_eff, t + i * MS, raw_effort[float(v)])
            position += int(moves[k])
            t += 10 * MS
            for i in range(3):  # 30 ms at rest after it
                state(t + i * 10 * MS)
            t += 30 * MS
        for i in range(6):  # and the rest after the last one
            state(t + i * 10 * MS)


def baseline(path: Path) -> int:
    """Read and deserialise every message with rosbags alone; the messages touched."""
    n = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/joint_states":
                _ = (msg.header.stamp.sec, msg.name, msg.position)
            else:
                _ = msg.data
            n += 1
    return n


def best(fn, repeats: int = 2) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pulses", type=int, default=100_000)
    args = parser.parse_args()
    options = BagOptions(counts_per_rev=CPR, sample_period=0.001)
    with tempfile.TemporaryDirectory(prefix="bench_bag_") as tmp:
        bag = Path(tmp) / "session.bag"
        t0 = time.perf_counter()
        write_session(bag, args.pulses)
        written = time.perf_counter() - t0
        size = bag.stat().st_size
        t_base, messages = best(lambda: baseline(bag))
        t_read, log = best(lambda: read_bag(bag, options))
        assert log.table.num_rows == args.pulses, (log.table.num_rows, log.left_out[:3])
        t_ingest, _ = best(lambda: ingest(bag, bag=options, fit=False), repeats=1)
        tracemalloc.start()
        read_bag(bag, options)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    read_ratio, ingest_ratio = t_read / t_base, t_ingest / t_base
    print(f"bag: {args.pulses} pulses, {messages} messages, {size / 1e6:.1f} MB (written in "
          f"{written:.1f} s)")  # fmt: skip
    print(f"baseline (rosbags alone, deserialise every message): {t_base:.2f} s")
    print(f"read_bag (cut into experiments):                     {t_read:.2f} s  "
          f"({read_ratio:.2f}x the baseline)")  # fmt: skip
    print(f"ingest (read_bag + validation + statistics):         {t_ingest:.2f} s  "
          f"({ingest_ratio:.2f}x the baseline)")  # fmt: skip
    print(f"read_bag peak memory: {peak / 1e6:.0f} MB ({peak / size:.2f}x the bag)")
    print(
        json.dumps(
            {
                "benchmark": "bag_ingest",
                "pulses": args.pulses,
                "messages": messages,
                "bag_mb": round(size / 1e6, 2),
                "baseline_seconds": round(t_base, 3),
                "read_bag_seconds": round(t_read, 3),
                "ingest_seconds": round(t_ingest, 3),
                "read_ratio": round(read_ratio, 3),
                "ingest_ratio": round(ingest_ratio, 3),
                "peak_memory_x_bag": round(peak / size, 3),
                "read_target": READ_TARGET,
                "ingest_target": INGEST_TARGET,
                "read_within_target": read_ratio <= READ_TARGET,
                "ingest_within_target": ingest_ratio <= INGEST_TARGET,
            }
        )
    )


if __name__ == "__main__":
    main()
