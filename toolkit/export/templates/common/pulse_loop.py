"""The loop of the pulse controller without ROS: joint states and a target in, effort samples out.

Shipped verbatim by ``toolkit export --target ros1|ros2``; the rospy and rclpy nodes are thin
wrappers around :class:`PulseLoop`. Standard library only.

Behaviour (the paper's sampled-data pulse controller, section 2.2): once per pulse period, the
error ``target - position`` [counts] is computed from the latest joint state measured after the
previous pulse ended; outside the deadzone the controller's pulse for that error is emitted sample
by sample, one sample per sample period, then one zero sample (the amplifier holds its last
command, so every pulse ends with zero torque). Inside the deadzone nothing is emitted. Pulses
start at most once per pulse period and never while one is being emitted. A sample beyond the
table's largest torque (or not finite) is never emitted: the pulse is replaced by its closing zero.

Faults (the roscpp node of the ROS 1 package mirrors these rules and their log lines in C++).
None stops the loop; each is said once per episode through :attr:`PulseLoop.events`, which the
nodes log at the pulse period:

- joint states stop: when a target is set, no pulse is being emitted and the latest accepted
  joint state is older than ``stale_after`` [s] (:meth:`PulseLoop.stale`), no pulse is started
  (not even on a state measured after the last pulse: it is too old to act on) and one warning
  says so; one info line says when an accepted state makes the position current again.
- joint states out of order: a state stamped before the latest accepted one is ignored and
  counted; a position far from the last one, with no pulse in between (a jump), is a
  measurement like any other: the next error is computed from it.
- positions not finite, or beyond int64 counts: ignored and counted. Ignored states of each
  kind are warned about at most once per :data:`THROTTLE` seconds, with the count so far.
- targets far away: ``target - position`` is computed exactly and saturated to int64 (what
  ``~error`` carries); the runtime saturates it to int32 for the pulse, so any error beyond the
  outermost node gives the end node's pulse. When ``|error|`` exceeds the table's ``range``,
  one warning per target says that the guarantee covers errors up to the range only; the pulse
  is still applied.

:func:`timing_verdict` is the start-up rule of both ROS 1 nodes (rospy and roscpp): a sample
period the machine cannot hold is refused before the first pulse.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1
THROTTLE = 10.0
"""Least time between two warnings about ignored joint states of one kind [s]."""
IGNORED = (
    ("out_of_order", "joint state stamped before the latest accepted one"),
    ("not_finite", "joint state with a position not finite"),
    ("beyond_int64", "joint state with a position beyond int64 counts"),
)
"""Kinds of ignored joint states: (key of :attr:`PulseLoop.ignored`, what the warning says)."""


class PulseLoop:
    """State of the pulse controller's loop.

    Parameters
    ----------
    controller : object
        Has ``pulse(error_counts) -> list[float]`` [N·m] and ``deadzone`` [counts] (the
        ``PulseController`` of the standalone runtime).
    counts_per_rev : int
        Encoder counts per revolution of the joint, to convert radians to counts [counts/rev].
    joint_name : str
        The joint to control in the joint states; empty for the first joint.
    stale_after : float
        A joint state older than this is too old to act on [s]; positive. It must exceed the
        silence of the joint-state source while a pulse acts (the simulated rig publishes
        nothing while it integrates a pulse, 0.1-0.3 s).
    range_counts : int, optional
        The table's ``range``, the largest error the convergence guarantee covers [counts];
        None (the default) for no warning beyond it.
    """

    def __init__(
        self,
        controller: Any,
        counts_per_rev: int,
        joint_name: str = "",
        *,
        stale_after: float = 1.0,
        range_counts: int | None = None,
    ) -> None:
        if int(counts_per_rev) != counts_per_rev or counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be a positive integer, got {counts_per_rev!r}")
        if not (math.isfinite(float(stale_after)) and float(stale_after) > 0.0):
            raise ValueError(
                f"stale_after must be a positive number of seconds, got {stale_after!r}"
            )
        self.controller = controller
        self.counts_per_rev = int(counts_per_rev)
        self.joint_name = str(joint_name)
        self.stale_after = float(stale_after)
        """A joint state older than this is not acted on [s]."""
        self.range_counts = None if range_counts is None else int(range_counts)
        """Largest error the convergence guarantee covers [counts], or None."""
        self.position: int | None = None
        """Latest joint position [counts]."""
        self.position_stamp = -math.inf
        """Time of the latest accepted joint state [s]."""
        self.target: int | None = None
        """Desired position [counts]."""
        self.pulse_end = -math.inf
        """Time the last pulse's closing zero sample was emitted [s]."""
        self.pulses = 0
        """Pulses emitted so far."""
        self.last_error: int | None = None
        """Error at the latest pulse period with a fresh joint state, saturated to int64
        [counts]."""
        torques = getattr(controller, "torques", None)
        self.torque_limit = (
            max((abs(float(v)) for q in torques for v in q), default=0.0)
            if torques is not None
            else math.inf
        )
        """The table's largest torque [N·m]: no blend of two nodes exceeds it."""
        self.cut: list[tuple[int, float]] = []
        """(error [counts], sample [N·m]) of each pulse cut for a sample beyond the limit."""
        self.ignored = {key: 0 for key, _ in IGNORED}
        """Joint states ignored so far, by kind (see :data:`IGNORED`)."""
        self.events: list[tuple[str, str]] = []
        """(level ``"info"`` or ``"warning"``, message) to log, one per fault episode (not per
        message); :meth:`take_events` drains it."""
        self._pending: list[float] = []
        self._emitting = False
        self._reported = {key: 0 for key, _ in IGNORED}
        self._warned_at = {key: -math.inf for key, _ in IGNORED}
        self._stale_episode = False
        self._stale_from = -math.inf
        self._range_warned_for: int | None = None

    def counts(self, position_rad: float) -> int:
        """A joint angle in encoder counts (nearest count) [counts].

        Parameters
        ----------
        position_rad : float
            Joint angle [rad].
        """
        return round(float(position_rad) * self.counts_per_rev / (2.0 * math.pi))

    def on_joint_state(
        self, names: Sequence[str], positions: Sequence[float], stamp: float
    ) -> bool:
        """Take a joint state message.

        Parameters
        ----------
        names : sequence of str
            Joint names of the message.
        positions : sequence of float
            Joint angles [rad].
        stamp : float
            When the state was measured [s].

        Returns
        -------
        bool
            True when the message held the controlled joint and its position was accepted.
            Not accepted, and counted in :attr:`ignored`: a position not finite, a position
            beyond int64 counts, a state stamped before the latest accepted one. Any other
            position is accepted, however far from the last one (a jump is a measurement: the
            next error is computed from it).
        """
        if self.joint_name:
            try:
                index = list(names).index(self.joint_name)
            except ValueError:
                return False
        else:
            index = 0
        if index >= len(positions):
            return False
        value = float(positions[index])
        if not math.isfinite(value):
            self.ignored["not_finite"] += 1
            return False
        counts = value * self.counts_per_rev / (2.0 * math.pi)
        if not -(2.0**63) <= counts < 2.0**63:  # also an overflow to inf
            self.ignored["beyond_int64"] += 1
            return False
        stamp = float(stamp)
        if stamp < self.position_stamp:
            self.ignored["out_of_order"] += 1
            return False
        self.position = round(counts)
        self.position_stamp = stamp
        return True

    def on_target(self, counts: int) -> None:
        """Take a new desired position [counts] (any integer: std_msgs/Int64 spans int64)."""
        self.target = int(counts)

    def take_events(self) -> list[tuple[str, str]]:
        """The events to log since the last call, oldest first: (level, message).

        Returns
        -------
        list of (str, str)
            Level ``"info"`` or ``"warning"`` and the message, without the node's name.
        """
        events, self.events = self.events, []
        return events

    @property
    def emitting(self) -> bool:
        """True while a pulse's samples (or its closing zero) remain to be emitted."""
        return self._emitting

    def fresh(self) -> bool:
        """True when the latest joint state was measured after the last pulse ended."""
        return self.position is not None and self.position_stamp >= self.pulse_end

    def stale(self, now: float, limit: float) -> bool:
        """Whether the latest accepted joint state is too old to act on (pure: no state change).

        Parameters
        ----------
        now : float
            Current time, on the clock of the joint-state stamps [s].
        limit : float
            Largest age of a usable joint state [s] (the loop uses :attr:`stale_after`).

        Returns
        -------
        bool
            True when no joint state was accepted yet, or the latest one was measured more
            than ``limit`` before ``now``.
        """
        return self.position is None or now - self.position_stamp > limit

    def _watch(self, now: float) -> None:
        """Append the warnings and info lines of the fault episodes at ``now`` [s]."""
        for key, what in IGNORED:
            n = self.ignored[key]
            if n > self._reported[key] and now - self._warned_at[key] >= THROTTLE:
                self.events.append(("warning", f"{what}: ignored ({n} so far)"))
                self._reported[key] = n
                self._warned_at[key] = now
        stale = self.stale(now, self.stale_after)
        if not self._stale_episode:
            if stale and self.target is not None and not self._emitting:
                self._stale_episode = True
                self._stale_from = self.position_stamp
                if self.position is None:
                    says = f"no joint state yet (stale_after {self.stale_after:g} s): not pulsing"
                else:
                    age = now - self.position_stamp
                    says = (
                        f"no joint state for {age:.1f} s (stale_after {self.stale_after:g} s): "
                        "not pulsing"
                    )
                self.events.append(("warning", says))
        elif not stale:
            self._stale_episode = False
            if math.isfinite(self._stale_from):
                gap = self.position_stamp - self._stale_from
                self.events.append(("info", f"joint states back after {gap:.1f} s without one"))
            else:
                self.events.append(("info", "joint states back: the first one arrived"))

    def on_pulse_period(self, now: float) -> list[float] | None:
        """Called once per pulse period: start the pulse for the current error, if any.

        Parameters
        ----------
        now : float
            Current time [s].

        Returns
        -------
        list of float or None
            The samples of the pulse started [N·m]; an empty list when the error is inside the
            deadzone; None when no pulse can be decided (no target, no joint state measured
            after the last pulse, the latest one older than :attr:`stale_after`, or a pulse
            still being emitted) and when the pulse was cut (a sample beyond
            :attr:`torque_limit`: only its closing zero is emitted, the error and the sample
            are appended to :attr:`cut`). The fault episodes seen at ``now`` are appended to
            :attr:`events` in any case.
        """
        self._watch(now)
        position = self.position
        if (
            self._emitting
            or self.target is None
            or position is None
            or not self.fresh()
            or self.stale(now, self.stale_after)
        ):
            return None
        # exact in Python ints, saturated to int64 as the roscpp node's __builtin_sub_overflow
        error = min(max(self.target - position, INT64_MIN), INT64_MAX)
        self.last_error = error
        r = self.range_counts
        if r is not None and abs(error) > r and self._range_warned_for != self.target:
            self._range_warned_for = self.target
            self.events.append(
                (
                    "warning",
                    f"error {error} counts beyond the table's range {r} counts: the convergence "
                    f"guarantee covers errors up to {r} counts only (the pulse is still applied)",
                )
            )
        samples = [float(s) for s in self.controller.pulse(error)]
        beyond = [s for s in samples if not abs(s) <= self.torque_limit]
        if beyond:  # never emitted: only the closing zero goes out
            self.cut.append((error, beyond[0]))
            self._pending = [0.0]
            self._emitting = True
            return None
        if samples:
            self._pending = [*samples, 0.0]
            self._emitting = True
            self.pulses += 1
        return samples

    def next_sample(self, now: float) -> float | None:
        """The next effort sample of the pulse being emitted, or None when there is none.

        Call once per sample period after :meth:`on_pulse_period` started a pulse; the last
        sample of every pulse is 0.0.

        Parameters
        ----------
        now : float
            Current time [s]; recorded as the pulse's end with the closing zero.
        """
        if not self._pending:
            return None
        sample = self._pending.pop(0)
        if not self._pending:
            self._emitting = False
            self.pulse_end = float(now)
        return sample

    def settled(self) -> bool:
        """True when the latest fresh error lies inside the deadzone."""
        return (
            self.last_error is not None
            and not self._emitting
            and abs(self.last_error) <= self.controller.deadzone
        )


def quantile(values: Sequence[float], q: float) -> float:
    """The q-quantile of values by the lower nearest rank: sorted(values)[floor(q (n - 1))].

    Parameters
    ----------
    values : sequence of float
        At least one value.
    q : float
        Between 0 and 1.
    """
    ordered = sorted(values)
    return ordered[math.floor(q * (len(ordered) - 1))]


def timing_verdict(lateness: Sequence[float], sample_period: float) -> tuple[str, str]:
    """Whether a node holds its sample period, from the lateness of deadlines it slept to.

    The rule of both ROS 1 nodes at start: the node sleeps to deadlines one sample period apart,
    as when it emits a pulse, and measures how late it woke for each. A median lateness above
    half a sample period means most samples of every pulse would land in the next period: every
    pulse would be stretched, its impulse and displacement larger than the table's, and the
    convergence guarantee void. That is refused. A p99 above half a period is reported as a
    warning (a few late samples per hundred).

    Parameters
    ----------
    lateness : sequence of float
        Wake-up time minus deadline of each deadline [s]; at least one.
    sample_period : float
        The table's sample period [s].

    Returns
    -------
    level : str
        ``"fatal"`` when the median lateness exceeds half a sample period, ``"warning"`` when
        the p99 does, ``"info"`` otherwise: the level to log the message at.
    message : str
        What was measured: the p50, p99 and max lateness [s], and the verdict.
    """
    p50, p99 = quantile(lateness, 0.5), quantile(lateness, 0.99)
    says = (
        f"sample period {sample_period:g} s: lateness over {len(lateness)} deadlines "
        f"p50 {p50:.3g} s, p99 {p99:.3g} s, max {max(lateness):.3g} s"
    )
    if p50 > 0.5 * sample_period:
        return "fatal", (
            f"this machine cannot hold the {says} (the median exceeds half a sample period: "
            "every pulse would be stretched)"
        )
    if p99 > 0.5 * sample_period:
        return "warning", f"{says} (1 % of the samples more than half a period late)"
    return "info", says
