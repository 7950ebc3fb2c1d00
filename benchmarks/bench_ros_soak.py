"""Benchmark: a soak of the two ROS 1 nodes, roscpp (C runtime) against rospy, on the simulated rig.

Each node of one ``toolkit export --target ros1`` package of the paper table (the design of
tests/test_export_ros1.py, built with ``catkin_make``) drives the simulated joint
(``python -m toolkit.export.ros1_rig``, paper rig, seed 4, start 400000, joint states stamped
0.05 s ago: ``--latency``, see ``RIG_LATENCY`` of the tests) under a real ``roscore``
on loopback through 2,000 targets, one after the other, each drawn with a fixed seed (7) within
±100 counts of the reading the previous one left (``SOAK_DRIVER`` of the tests, a rospy script).
A target counts as reached when the node itself publishes, on ``~error``, an error within the
deadzone for it.

Bounds: each target at most 15 s (then it is listed as not reached, with its error), each node at
most ``--time-limit`` seconds (default 720 s; then the run stops early and says how many targets it
did). The simulated rig computes about 0.1 s per pulse, the pulse period is 0.1 s: a target of one
pulse takes 0.3-0.4 s, 2,000 targets about 12 minutes per node.

Per node: crashes (the node or the rig exited: must be none), targets reached within the table's
max_pulses, targets reached later and targets not reached (listed with their errors), pulses per
target (mean, max), and the node's resident memory (VmRSS of /proc/PID/status) every 100 targets:
its growth from target 100 to the end, bound 2 MB (``SOAK_RSS_BOUND_KB``). Both nodes must apply
the same pulse sequence (the rig's pulse records compared).

The baseline is the rospy node measured in the same run: the roscpp node's mean pulses per target,
VmRSS and VmRSS growth as ratios of the rospy node's (and the mean pulses per target as a ratio
of the table's max_pulses, the guarantee's bound).

Run: ``.venv/bin/python benchmarks/bench_ros_soak.py [--targets N] [--time-limit S]``. The last
line is JSON. Needs Debian's ros-core, catkin and libroscpp-dev.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.test_export_ros1 import (
    SOAK_RSS_BOUND_KB,
    SYSTEM_PYTHON,
    _paper_document,
    catkin_build,
    soak,
)
from toolkit.controller import ControllerTable
from toolkit.export import export
from toolkit.sim import load_rig

PER_TARGET = 15.0
"""Longest time a target is given [s]."""
RSS_EVERY = 100
"""Targets between two VmRSS samples."""


def ratio(a: float | None, b: float | None) -> float | None:
    """a / b, or None when b is zero or either is unknown."""
    if a is None or b is None or b == 0:
        return None
    return a / b


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--targets", type=int, default=2000)
    parser.add_argument("--time-limit", type=float, default=720.0, help="per node [s]")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_ros_soak_") as tmp:
        root = Path(tmp)
        table = ControllerTable(_paper_document(str(root)))
        package = root / "pulse_controller"
        rig = load_rig("paper")
        export(
            table, target="ros1", out=package, counts_per_rev=rig.counts_per_rev, joint_name="j1"
        )
        devel = catkin_build(package, root / "ws")
        nodes = {
            "py": [SYSTEM_PYTHON, str(package / "scripts/pulse_controller_node")],
            "cpp": [str(devel / "pulse_controller_cpp_node")],
        }
        result = {}
        for name, cmd in nodes.items():
            run = soak(
                table,
                package,
                cmd,
                root / name,
                targets=args.targets,
                rss_every=RSS_EVERY,
                per_target=PER_TARGET,
                time_limit=args.time_limit,
            )
            run["callback_errors"] = run["log"].count("Traceback") + run["log"].count("ERROR]")
            run.pop("log")
            result[name] = run
    same = result["py"]["records"] == result["cpp"]["records"]
    n_same = min(len(result["py"]["records"]), len(result["cpp"]["records"]))
    prefix_same = result["py"]["records"][:n_same] == result["cpp"]["records"][:n_same]
    for run in result.values():
        run["pulses_applied"] = len(run.pop("records"))
    print(
        f"paper table (max_pulses {table.max_pulses}, deadzone {table.deadzone} counts), "
        f"{args.targets} targets within ±100 counts per node, at most {PER_TARGET:g} s per "
        f"target and {args.time_limit:g} s per node"
    )
    print(
        f"{'node':5} {'done':>5} {'crash':>5} {'reached':>7} {'late':>4} {'missed':>6} "
        f"{'pulses mean':>11} {'max':>3} {'RSS@100 [kB]':>12} {'RSS end':>8} {'growth':>7} "
        f"{'time [s]':>8}"
    )
    for name, r in result.items():
        at100 = next((kb for k, kb in r["rss_kb"] if k >= RSS_EVERY), None)
        end = r["rss_kb"][-1][1] if r["rss_kb"] else None
        print(
            f"{name:5} {r['targets']:5d} {r['crashed']!s:>5} {r['reached']:7d} "
            f"{len(r['reached_late']):4d} {len(r['not_reached']):6d} {r['pulses_mean']:11.3f} "
            f"{r['pulses_max']:3d} {at100!s:>12} {end!s:>8} {r['rss_growth_kb']!s:>7} "
            f"{r['seconds'] or 0:8.1f}"
        )
        if r["stopped"]:
            print(f"  {name}: stopped early ({r['stopped']}) after {r['targets']} targets")
        for miss in r["not_reached"]:
            print(f"  {name}: not reached: {miss}")
        for late in r["reached_late"]:
            print(f"  {name}: reached after more than max_pulses: {late}")
    cpp, py = result["cpp"], result["py"]
    ratios = {
        "pulses_mean_cpp_to_py": ratio(cpp["pulses_mean"], py["pulses_mean"]),
        "rss_end_cpp_to_py": ratio(
            cpp["rss_kb"][-1][1] if cpp["rss_kb"] else None,
            py["rss_kb"][-1][1] if py["rss_kb"] else None,
        ),
        "rss_growth_cpp_to_py": ratio(cpp["rss_growth_kb"], py["rss_growth_kb"]),
        "pulses_mean_to_max_pulses_cpp": cpp["pulses_mean"] / table.max_pulses,
        "pulses_mean_to_max_pulses_py": py["pulses_mean"] / table.max_pulses,
    }
    fmt = {k: "n/a" if v is None else f"{v:.3g}" for k, v in ratios.items()}
    print(
        f"baseline rospy: roscpp mean pulses per target x{fmt['pulses_mean_cpp_to_py']}, "
        f"VmRSS x{fmt['rss_end_cpp_to_py']}, VmRSS growth x{fmt['rss_growth_cpp_to_py']}"
        f"{' (the rospy node did not grow)' if ratios['rss_growth_cpp_to_py'] is None else ''}; "
        f"mean pulses / max_pulses: roscpp "
        f"{fmt['pulses_mean_to_max_pulses_cpp']}, rospy {fmt['pulses_mean_to_max_pulses_py']}; "
        f"same pulse sequence: {same} (first {n_same} pulses equal: {prefix_same})"
    )
    ok = {
        name: {
            "no_crash": not r["crashed"],
            "all_targets_done": r["targets"] == args.targets,
            "all_reached_within_max_pulses": r["reached"] == r["targets"],
            "rss_growth_within_bound": r["rss_growth_kb"] is not None
            and r["rss_growth_kb"] < SOAK_RSS_BOUND_KB,
        }
        for name, r in result.items()
    }
    print(
        json.dumps(
            {
                "benchmark": "ros_soak",
                "targets": args.targets,
                "per_target_bound_s": PER_TARGET,
                "time_limit_s": args.time_limit,
                "max_pulses": table.max_pulses,
                "rss_bound_kb": SOAK_RSS_BOUND_KB,
                "cpp": cpp,
                "py": py,
                "ratios": ratios,
                "same_pulse_sequence": same,
                "same_pulse_prefix": prefix_same,
                "checks": ok,
            }
        )
    )


if __name__ == "__main__":
    main()
