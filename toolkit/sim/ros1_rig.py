"""A ROS 1 node wrapping the bundled simulated rig: effort samples in, joint states out.

It lets the exported ROS 1 package run against the toolkit's friction simulator
(:mod:`toolkit.sim`) exactly as against a robot::

    python -m toolkit.sim.ros1_rig --rig paper --start 100000 --joint joint1 --log rig.jsonl

Topics: ``effort_command`` (std_msgs/Float64 [N·m]) in, ``joint_states`` (sensor_msgs/JointState,
position [rad] = encoder reading · 2π / counts_per_rev) out.

The simulator integrates far slower than real time (about 0.1 s of computing per pulse), so the
node is driven by the command stream rather than by the wall clock: it collects a pulse's
samples as they arrive (one message per sample period, zero-order hold) and, when the command
returns to 0.0, integrates the whole pulse and the settling after it (``Plant.run_pulses``), then
publishes the joint at rest. While a pulse is collected or integrated it publishes no joint state,
so every joint state stamped after a pulse's end shows the joint at rest after that pulse; the
exported node only uses such states. Between pulses it republishes the state at ``--rate``.

``--latency`` stamps every joint state that long before it is published [s] (default 0: stamped
when published), as a driver's measurements are. It closes a race of the command-driven rig under
load: a state published after a pulse's first sample was sent but before the rig's callback took
it (the sample late by the load, or by the rospy node's publisher thread) shows the joint before
the pulse; stamped when published, it may claim a time after the pulse's end and be taken as
fresh. Stamped ``latency`` earlier it is not, unless the sample was more than ``latency`` late.

It runs under the toolkit's interpreter (numpy and the simulator) with the system's rospy:
Debian installs rospy for ``/usr/bin/python3`` in ``/usr/lib/python3/dist-packages``; when rospy
is not importable, that folder (or ``$ROS_PYTHON_PATH``) is *appended* to ``sys.path``, so the
toolkit's own packages (numpy, PyYAML) keep precedence and only the ROS modules come from there.
Both interpreters must be the same Python minor version (3.11 on Debian 12).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.sim.plant import Plant, PlantState
from toolkit.sim.rig import Rig, load_rig

__all__ = ["ROS_PYTHON_PATH", "PulseRecord", "RigBridge", "main"]

ROS_PYTHON_PATH = "/usr/lib/python3/dist-packages"
"""Where Debian's rospy lives (override with the environment variable ROS_PYTHON_PATH)."""


def _import_rospy() -> Any:
    """Import rospy, appending the system's ROS Python folder to ``sys.path`` if need be."""
    try:
        import rospy
    except ImportError:
        path = os.environ.get("ROS_PYTHON_PATH", ROS_PYTHON_PATH)
        if path not in sys.path:
            sys.path.append(path)
        import rospy
    return rospy


@dataclass(frozen=True)
class PulseRecord:
    """One pulse the rig applied.

    Parameters
    ----------
    index : int
        Pulses applied before this one [-].
    samples : tuple of float
        The effort samples received, one per sample period [N·m].
    reading_before, reading_after : int
        Encoder reading before and after the pulse, at rest [counts].
    rest_time : float or None
        Time from the pulse start to rest; None if not at rest within the horizon [s].
    """

    index: int
    samples: tuple[float, ...]
    reading_before: int
    reading_after: int
    rest_time: float | None

    def to_json(self) -> str:
        """One JSON line."""
        return json.dumps(
            {
                "pulse": self.index,
                "samples": list(self.samples),
                "reading_before": self.reading_before,
                "reading_after": self.reading_after,
                "rest_time": self.rest_time,
            }
        )


class RigBridge:
    """The simulated joint driven by a stream of effort samples (no ROS here).

    Parameters
    ----------
    rig : Rig
        The rig preset.
    start : int
        Encoder reading at the start, the joint at rest [counts].
    seed : int
        Seed of where within its count the joint starts and of the friction drift.
    """

    def __init__(self, rig: Rig, start: int, seed: int = 0) -> None:
        self.rig = rig
        self.plant = Plant(rig)
        rng = np.random.default_rng([int(seed), 0xB1])
        fraction = rng.uniform(0.0, 1.0, size=1)
        scale = 1.0 + rig.drift * rng.uniform(-1.0, 1.0, size=1)
        self.state = PlantState.at_rest(rig, np.array([int(start)]), fraction, scale)
        self.reading = int(start)
        self.pulses = 0
        self.command = 0.0
        self._buffer: list[float] = []
        self._integrating = False

    @property
    def busy(self) -> bool:
        """True while a pulse is being received or integrated."""
        return bool(self._buffer) or self._integrating

    @property
    def position(self) -> float:
        """The encoder reading as a joint angle [rad]."""
        return self.reading * 2.0 * math.pi / self.rig.counts_per_rev

    def effort(self, value: float) -> PulseRecord | None:
        """Take one effort sample [N·m]; returns the pulse record when a pulse completes.

        A non-zero sample extends the pulse being received; a zero sample after non-zero ones
        ends it, and the pulse is integrated until the joint is at rest.

        Parameters
        ----------
        value : float
            The effort command of one sample period, zero-order held [N·m]; 0.0 ends a pulse.

        Returns
        -------
        PulseRecord or None
            The pulse just integrated, or None while no pulse has ended.
        """
        value = float(value)
        self.command = value
        if value != 0.0 or not math.isfinite(value):
            self._buffer.append(value)
            return None
        if not self._buffer:
            return None
        samples = self._buffer
        before = self.reading
        self._integrating = True
        try:
            run = self.plant.run_pulses(
                self.state,
                np.array([samples], dtype=np.float64),
                np.array([len(samples)]),
                horizon=10.0 * self.rig.record_length,
            )
            # The new state first, then the flags: a joint state published once the bridge is
            # no longer busy always shows the joint after the pulse.
            self.state = run.state
            self.reading = int(run.reading[0])
        finally:
            self._buffer = []
            self._integrating = False
        rest = float(run.rest_time[0])
        record = PulseRecord(
            self.pulses, tuple(samples), before, self.reading, rest if math.isfinite(rest) else None
        )
        self.pulses += 1
        return record


def main(argv: list[str] | None = None) -> None:
    """Run the rig node (see the module docstring).

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (``--rig``, ``--start``, ``--seed``, ``--joint``, ``--rate``,
        ``--log``, ``--name``, ``--latency``); by default ``sys.argv[1:]``. Arguments it does
        not know are ignored here (rospy reads its remappings from ``sys.argv`` itself).
    """
    parser = argparse.ArgumentParser(
        prog="python -m toolkit.sim.ros1_rig", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--rig", default="paper", help="bundled preset or preset file")
    parser.add_argument("--start", type=int, default=0, help="initial reading [counts]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start and the drift")
    parser.add_argument("--joint", default="joint1", help="joint name in JointState")
    parser.add_argument("--rate", type=float, default=100.0, help="joint state rate [Hz]")
    parser.add_argument("--log", default=None, help="append one JSON line per pulse here")
    parser.add_argument("--name", default="rig", help="ROS node name")
    parser.add_argument(
        "--latency", type=float, default=0.0, help="stamp joint states this long ago [s]"
    )
    args, _ros_args = parser.parse_known_args(argv)

    bridge = RigBridge(load_rig(args.rig), args.start, args.seed)
    rospy = _import_rospy()
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    rospy.init_node(args.name)
    publisher = rospy.Publisher("joint_states", JointState, queue_size=10)
    lock = threading.Lock()
    log = open(args.log, "a", encoding="utf-8") if args.log else None

    latency = rospy.Duration.from_sec(max(0.0, args.latency))

    def publish() -> None:
        msg = JointState()
        msg.header.stamp = rospy.Time.now() - latency
        msg.name = [args.joint]
        msg.position = [bridge.position]
        msg.velocity = [0.0]
        msg.effort = [bridge.command]
        publisher.publish(msg)

    def on_effort(msg: Any) -> None:
        record = bridge.effort(msg.data)
        if record is None:
            return
        with lock:
            if log is not None:
                log.write(record.to_json() + "\n")
                log.flush()
            publish()

    if log is not None:
        log.write(json.dumps({"start": bridge.reading, "rig": bridge.rig.name}) + "\n")
        log.flush()
    rospy.Subscriber("effort_command", Float64, on_effort, queue_size=100000)
    rate = rospy.Rate(args.rate)
    try:
        while not rospy.is_shutdown():
            with lock:
                if not bridge.busy:
                    publish()
            rate.sleep()
    except rospy.ROSInterruptException:
        pass
    finally:
        if log is not None:
            log.close()


if __name__ == "__main__":
    main()
