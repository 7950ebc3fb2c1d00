"""Experiments from ROS bags: pulses applied from rest, cut out of joint states and effort commands.

A rig that runs ROS logs what the toolkit needs in two topics: the joint states
(``sensor_msgs/JointState``, position [rad]) and the effort command (``std_msgs/Float64``
[N·m], one message per sample period). Both the experiment runner of the ROS 1 export and the
exported controller node at work publish every pulse the same way: its torque samples one per
sample period, then one 0.0. This module reads such a recording with ``rosbags`` (pure Python:
ROS 1 ``.bag``, ROS 2 bag folders in ``.db3`` or ``.mcap``) and cuts it into experiments of the
experiments schema.

The segmentation rule, on the bag's log times (the recorder's clock, the same for both topics):

1. A **pulse** starts at an effort message of nonzero value that follows a 0.0 (or the start of
   the recording) and ends with the next 0.0 (a 0.0 followed within 1.5 sample periods by a
   nonzero sample is inside the pulse). Its torque samples are its values without that closing
   0.0. The log times are the recorder's receive times, which carry the transport's delay as
   well as the publisher's lateness; a pulse is left out, and reported with its time stamp, when
   an interval between its messages exceeds the sample period by more than ``jitter`` [s] (an
   irregular period: the publisher may have stretched it), or when the recording ends before its
   closing 0.0. When the joint states within such a pause show the joint at rest (one count for
   ``settle``) and a nonzero sample follows it, the samples before the pause are an interrupted
   pulse (left out) and a new pulse starts after it (a runner killed and restarted). Joint
   states whose header stamps go back (a clock jump of the rig) refuse the whole recording.
2. **Rest before**: the joint states within ``settle`` [s] before the pulse's first sample are at
   least two and all the same count; the last of them is ``initial_position``.
3. **Rest after**: the first run of joint states at one count lasting ``settle`` [s] that starts
   after the closing 0.0; its count is ``final_position``. The pulse is left out (and reported)
   when the next pulse starts first ("did not come to rest before the next pulse") or when the
   recording ends first ("cut off by the end of the recording").
4. The **position record** is the joint state at each sample instant from the pulse's first
   sample to the rest (the latest state at or before each instant: a zero-order hold), in counts.

Positions are converted as the ROS exports do: ``round(position · counts_per_rev / 2π)``
(ties to even). The sample period is given, or taken as the median interval between the
messages of the pulses.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from toolkit.errors import DataError, UsageError
from toolkit.io import input_error

__all__ = [
    "BAG_SUFFIXES",
    "DEFAULT_EFFORT",
    "DEFAULT_JITTER",
    "DEFAULT_JOINT_STATES",
    "DEFAULT_SETTLE",
    "BagLog",
    "BagOptions",
    "is_bag",
    "read_bag",
]

DEFAULT_JOINT_STATES = "/joint_states"
DEFAULT_EFFORT = "/effort_command"
DEFAULT_SETTLE = 0.05
"""Rest: the joint states of this span [s] at one count, before and after a pulse."""
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
"""ROS 1 bags, and the storage files of ROS 2 bag folders."""

DEFAULT_JITTER = 0.02
"""Largest delay of a message beyond the sample period still read as transport delay [s]."""
_INNER = 1.5  # a 0.0 followed by a sample this many sample periods later is inside the pulse


@dataclass(frozen=True)
class BagOptions:
    """Where the experiments are in a bag.

    Parameters
    ----------
    counts_per_rev : int
        Encoder counts per revolution, to convert JointState positions [counts/rev].
    joint_states : str
        The ``sensor_msgs/JointState`` topic.
    joint : str, optional
        The joint's name in the joint states; default the only joint (refused if several).
    effort : str
        The ``std_msgs/Float64`` effort command topic [N·m].
    sample_period : float, optional
        The effort's sample period [s]; default the median interval within the pulses.
    settle : float
        Span of joint states at one count that counts as rest [s].
    jitter : float
        Largest excess of an interval between a pulse's messages over the sample period still
        read as transport delay [s]; beyond it the pulse is left out (an irregular period).
    """

    counts_per_rev: int
    joint_states: str = DEFAULT_JOINT_STATES
    joint: str | None = None
    effort: str = DEFAULT_EFFORT
    sample_period: float | None = None
    settle: float = DEFAULT_SETTLE
    jitter: float = DEFAULT_JITTER

    def __post_init__(self) -> None:
        cpr = self.counts_per_rev
        if isinstance(cpr, bool) or not isinstance(cpr, int) or cpr <= 0:
            raise UsageError(f"--counts-per-rev must be a positive integer, got {cpr!r}")
        if self.sample_period is not None and not self.sample_period > 0:
            raise UsageError(f"--sample-period must be positive, got {self.sample_period!r}")
        if not self.settle > 0:
            raise UsageError(f"the settle span must be positive, got {self.settle!r}")
        if not self.jitter >= 0:
            raise UsageError(f"the jitter must not be negative, got {self.jitter!r}")


@dataclass
class BagLog:
    """The experiments of one bag.

    Attributes
    ----------
    path : str
        The bag (a file, or a ROS 2 bag folder).
    table : pyarrow.Table
        One row per complete experiment, in the experiments schema's columns.
    sample_period : float
        The sample period used [s].
    left_out : list of str
        Each pulse left out, with its time stamp and why.
    """

    path: str
    table: pa.Table
    sample_period: float
    left_out: list[str] = field(default_factory=list)


def is_bag(path: str | os.PathLike[str]) -> bool:
    """True for a ROS 1 bag file, a ROS 2 bag folder, or a storage file inside one.

    Parameters
    ----------
    path : path-like
        A file or folder given to ``toolkit ingest``.
    """
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix.lower() in BAG_SUFFIXES


def _stamp(ns: int) -> str:
    return f"t={ns / 1e9:.6f} s"


def _open(path: Path) -> tuple[Any, Path]:
    """A reader of the bag, and the bag itself (a ROS 2 storage file's folder)."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise UsageError(
            "reading ROS bags needs rosbags: pip install 'pulse-toolkit[bags]'"
        ) from None
    if path.suffix.lower() in (".db3", ".mcap") and path.is_file():
        if not (path.parent / "metadata.yaml").is_file():
            raise DataError(
                "a ROS 2 bag is a folder with metadata.yaml beside its storage files; give the "
                "folder",
                file=str(path),
            )
        path = path.parent
    store = get_typestore(Stores.ROS2_HUMBLE if path.is_dir() else Stores.ROS1_NOETIC)
    return AnyReader([path], default_typestore=store), path


def _series(
    reader: Any, bag: str, topic: str, msgtype: str, extract: Callable[[Any], Any]
) -> tuple[list[Any], np.ndarray]:
    """What ``extract`` takes from each message of a topic, and their log times [ns] (rosbags
    yields them in log time). The messages themselves are not kept."""
    connections = [c for c in reader.connections if c.topic == topic]
    if not connections:
        have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections}))
        raise DataError(
            f"no topic {topic} in the bag (it has: {have or 'no topics'})",
            file=bag,
            column=topic,
        )
    wrong = [c.msgtype for c in connections if c.msgtype != msgtype]
    if wrong:
        raise DataError(f"topic {topic} is {wrong[0]}, not {msgtype}", file=bag, column=topic)
    values, stamps = [], []
    deserialize = reader.deserialize
    for connection, stamp, raw in reader.messages(connections=connections):
        values.append(extract(deserialize(raw, connection.msgtype)))
        stamps.append(stamp)
    return values, np.asarray(stamps, dtype=np.int64)


def _state_reader(joint: str | None) -> Callable[[Any], tuple[int, tuple[str, ...], float]]:
    """Message -> (header stamp [ns], joint names, position of the joint [rad] or NaN)."""
    names_seen: dict[tuple[str, ...], tuple[str, ...]] = {}

    def extract(msg: Any) -> tuple[int, tuple[str, ...], float]:
        names = tuple(msg.name)
        names = names_seen.setdefault(names, names)
        index = 0 if joint is None else (names.index(joint) if joint in names else -1)
        value = float(msg.position[index]) if 0 <= index < len(msg.position) else math.nan
        stamp = msg.header.stamp
        return stamp.sec * 1_000_000_000 + stamp.nanosec, names, value

    return extract


def _positions(
    states: list[tuple[int, tuple[str, ...], float]],
    times: np.ndarray,
    options: BagOptions,
    bag: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Log times [ns] and positions [counts] of the controlled joint's finite states."""
    topic = options.joint_states
    if not states:
        raise DataError(f"topic {topic} holds no joint states", file=bag, column=topic)
    joint = options.joint
    if joint is None:
        joints = sorted({n for _, names, _ in states for n in names})
        if len(joints) > 1:
            raise DataError(
                f"the joint states name {len(joints)} joints ({', '.join(joints)}): choose one "
                "with --joint",
                file=bag,
                column=topic,
            )
    header = np.fromiter((h for h, _, _ in states), dtype=np.int64, count=len(states))
    stamped = np.flatnonzero(header != 0)
    back = np.flatnonzero(np.diff(header[stamped]) < 0)
    if back.size:  # the rig's clock went back while the recorder's went on
        a, b = stamped[back[0]], stamped[back[0] + 1]
        raise DataError(
            f"clock jump: the joint state stamped {_stamp(int(header[b]))} (logged at "
            f"{_stamp(int(times[b]))}) is older than the one before it, stamped "
            f"{_stamp(int(header[a]))}",
            file=bag,
            column=topic,
        )
    value = np.fromiter((v for _, _, v in states), dtype=np.float64, count=len(states))
    finite = np.isfinite(value)
    if not finite.any():
        raise DataError(
            f"no joint state of joint {joint!r} with a finite position"
            if joint is not None
            else "no joint state with a finite position",
            file=bag,
            column=topic,
        )
    # round(position * counts_per_rev / 2 pi) in the exports' order of operations, ties to even
    counts = np.rint(value[finite] * options.counts_per_rev / (2.0 * math.pi))
    return times[finite], counts.astype(np.int64)


def _pulses(
    values: np.ndarray, times: np.ndarray, period: float | None
) -> list[tuple[int, int, str | None]]:
    """(first, last, why not complete) message indices of each pulse (rule 1): ``last`` is the
    closing 0.0, or the last message of a recording that ends inside the pulse (then why)."""
    inner = None if period is None else _INNER * period * 1e9
    nonzero = values != 0.0
    out: list[tuple[int, int, str | None]] = []
    k, n = 0, len(values)
    while k < n:
        if not nonzero[k] or (k > 0 and nonzero[k - 1]):
            k += 1  # a pulse starts after a 0.0 (or at the start of the recording)
            continue
        j = k + 1
        while j < n and (
            nonzero[j] or (j + 1 < n and nonzero[j + 1] and _near(times, j, j + 1, inner))
        ):
            j += 1
        if j >= n:
            out.append((k, n - 1, "cut off by the end of the recording"))
        else:
            out.append((k, j, None))
        k = j + 1
    return out


def _near(times: np.ndarray, a: int, b: int, gap: float | None) -> bool:
    return gap is None or times[b] - times[a] <= gap


def read_bag(path: str | os.PathLike[str], options: BagOptions) -> BagLog:
    """Cut a recording into experiments (the module's segmentation rule).

    Parameters
    ----------
    path : path-like
        A ROS 1 ``.bag``, a ROS 2 bag folder, or a ``.db3``/``.mcap`` file inside one.
    options : BagOptions
        Topics, joint, encoder resolution [counts/rev] and the rest rule.

    Returns
    -------
    BagLog
        The complete experiments as a table of the experiments schema, and the pulses left out.

    Raises
    ------
    DataError
        Naming the bag, the topic (as the column) and the time stamp: a topic or joint that is
        missing, a clock that goes back, a non-finite effort, no pulse at all. Pulses that are
        incomplete or at an irregular period are left out and listed in ``left_out``.
    """
    p = Path(path)
    if not p.exists():
        raise input_error(p, "bag")
    reader, p = _open(p)
    bag = str(p)
    try:
        with reader:
            states, state_times = _series(
                reader,
                bag,
                options.joint_states,
                "sensor_msgs/msg/JointState",
                _state_reader(options.joint),
            )
            efforts, effort_times = _series(
                reader, bag, options.effort, "std_msgs/msg/Float64", lambda m: m.data
            )
    except DataError:
        raise
    except Exception as err:  # rosbags' own errors: a file it cannot read
        raise DataError(f"not a readable bag ({type(err).__name__}: {err})", file=bag) from None
    t_state, pos = _positions(states, state_times, options, bag)
    values = np.asarray(efforts, dtype=np.float64)
    topic = options.effort
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        k = int(bad[0])
        raise DataError(
            f"effort {values[k]} N·m is not finite at {_stamp(int(effort_times[k]))}",
            file=bag,
            column=topic,
        )
    period = options.sample_period
    if period is None:
        first = _pulses(values, effort_times, None)
        inner = [np.diff(effort_times[a : b + 1]) for a, b, _ in first]
        inner_all = np.concatenate([d for d in inner if d.size] or [np.zeros(0, np.int64)])
        if inner_all.size == 0:
            raise DataError(
                "no pulse of two or more effort messages to take the sample period from: give "
                "--sample-period",
                file=bag,
                column=topic,
            )
        period = float(np.median(inner_all)) / 1e9
    pulses = _pulses(values, effort_times, period)
    if not pulses:
        raise DataError("no pulse: every effort sample is 0.0", file=bag, column=topic)
    rows: dict[str, list[Any]] = {
        "experiment_id": [],
        "torque": [],
        "sample_period": [],
        "initial_position": [],
        "final_position": [],
        "position": [],
    }
    left_out: list[str] = []
    settle_ns = round(options.settle * 1e9)
    period_ns = period * 1e9
    stem = p.name

    def resting(at: int) -> np.ndarray | None:
        """The states of the settle span before ``at`` [ns] when they show rest, else None."""
        lo, hi = np.searchsorted(t_state, [at - settle_ns, at], side="left")
        window = pos[lo:hi]
        return window if window.size >= 2 and window.min() == window.max() else None

    index = 0
    while index < len(pulses):
        first, last, incomplete = pulses[index]
        index += 1
        start = int(effort_times[first])
        if incomplete is not None:
            left_out.append(f"pulse at {_stamp(start)}: {incomplete}")
            continue
        intervals = np.diff(effort_times[first : last + 1])
        off = np.flatnonzero(intervals > period_ns + options.jitter * 1e9)
        if off.size:
            k = first + int(off[0]) + 1
            if values[k] != 0.0 and _rested_between(
                t_state, pos, int(effort_times[k - 1]), int(effort_times[k]), settle_ns
            ):
                # the joint rested in the pause: a publisher stopped mid-pulse and a new pulse
                # began from rest (a runner killed and restarted)
                left_out.append(
                    f"pulse at {_stamp(start)}: interrupted, no closing 0.0 (no effort sample "
                    f"for {intervals[off[0]] / 1e6:.3f} ms after {_stamp(int(effort_times[k - 1]))}"
                    ")"
                )
                pulses.insert(index, (k, last, None))
                continue
            left_out.append(
                f"pulse at {_stamp(start)}: effort samples at an irregular period, "
                f"{intervals[off[0]] / 1e6:.3f} ms between the samples at "
                f"{_stamp(int(effort_times[k - 1]))} and {_stamp(int(effort_times[k]))} "
                f"(the sample period is {period * 1e3:g} ms, the jitter allowed "
                f"{options.jitter * 1e3:g} ms)"
            )
            continue
        end = int(effort_times[last])
        before = resting(start)  # the states of the settle span before the first sample
        if before is None:
            left_out.append(f"pulse at {_stamp(start)}: the joint was not at rest before it")
            continue
        initial = int(before[-1])
        next_start = int(effort_times[pulses[index][0]]) if index < len(pulses) else None
        rest = _rest_after(t_state, pos, end, settle_ns)
        if rest is None:
            left_out.append(
                f"pulse at {_stamp(start)}: cut off by the end of the recording (no rest after it)"
            )
            continue
        rest_t, final = rest
        if next_start is not None and rest_t + settle_ns > next_start:
            left_out.append(f"pulse at {_stamp(start)}: did not come to rest before the next pulse")
            continue
        # the instants in integer ns: log times since the epoch (~1.7e18 ns) are not exact in
        # float64 (a spacing of 256 ns), so only the offsets from the first sample are rounded
        offsets = np.round(np.arange(0, rest_t + settle_ns - start + 1, period_ns))
        held = np.searchsorted(t_state, start + offsets.astype(np.int64), side="right") - 1
        record = [initial] + [int(pos[h]) if h >= 0 else initial for h in held[1:]]
        rows["experiment_id"].append(f"{stem}@{start}")
        rows["torque"].append(values[first:last].tolist())
        rows["sample_period"].append(period)
        rows["initial_position"].append(initial)
        rows["final_position"].append(final)
        rows["position"].append(record)
    table = pa.table(
        {
            "experiment_id": pa.array(rows["experiment_id"], pa.string()),
            "amplitude": pa.nulls(len(rows["experiment_id"]), pa.float64()),
            "duration": pa.nulls(len(rows["experiment_id"]), pa.float64()),
            "torque": pa.array(rows["torque"], pa.list_(pa.float64())),
            "sample_period": pa.array(rows["sample_period"], pa.float64()),
            "initial_position": pa.array(rows["initial_position"], pa.int64()),
            "final_position": pa.array(rows["final_position"], pa.int64()),
            "position": pa.array(rows["position"], pa.list_(pa.int64())),
        }
    )
    return BagLog(bag, table, period, left_out)


def _rest_after(
    t_state: np.ndarray, pos: np.ndarray, end: int, settle_ns: int
) -> tuple[int, int] | None:
    """(start [ns], count) of the first run of joint states at one count lasting ``settle_ns``
    that starts after ``end``; None when the recording ends first."""
    k = int(np.searchsorted(t_state, end, side="right"))
    n = len(t_state)
    while k < n:
        j = k
        while j + 1 < n and pos[j + 1] == pos[k]:
            j += 1
            if t_state[j] - t_state[k] >= settle_ns:
                return int(t_state[k]), int(pos[k])
        k = j + 1
    return None


def _rested_between(
    t_state: np.ndarray, pos: np.ndarray, after: int, before: int, settle_ns: int
) -> bool:
    """True when the joint states strictly between two times [ns] show one count for
    ``settle_ns`` or longer."""
    lo = int(np.searchsorted(t_state, after, side="right"))
    hi = int(np.searchsorted(t_state, before, side="left"))
    window, times = pos[lo:hi], t_state[lo:hi]
    return bool(
        window.size >= 2 and window.min() == window.max() and times[-1] - times[0] >= settle_ns
    )
