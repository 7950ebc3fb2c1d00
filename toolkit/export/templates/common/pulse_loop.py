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

:func:`timing_verdict` is the start-up rule of both ROS 1 nodes (rospy and roscpp): a sample
period the machine cannot hold is refused before the first pulse.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any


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
    """

    def __init__(self, controller: Any, counts_per_rev: int, joint_name: str = "") -> None:
        if int(counts_per_rev) != counts_per_rev or counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be a positive integer, got {counts_per_rev!r}")
        self.controller = controller
        self.counts_per_rev = int(counts_per_rev)
        self.joint_name = str(joint_name)
        self.position: int | None = None
        """Latest joint position [counts]."""
        self.position_stamp = -math.inf
        """Time of the latest joint state [s]."""
        self.target: int | None = None
        """Desired position [counts]."""
        self.pulse_end = -math.inf
        """Time the last pulse's closing zero sample was emitted [s]."""
        self.pulses = 0
        """Pulses emitted so far."""
        self.last_error: int | None = None
        """Error at the latest pulse period with a fresh joint state [counts]."""
        torques = getattr(controller, "torques", None)
        self.torque_limit = (
            max((abs(float(v)) for q in torques for v in q), default=0.0)
            if torques is not None
            else math.inf
        )
        """The table's largest torque [N·m]: no blend of two nodes exceeds it."""
        self.cut: list[tuple[int, float]] = []
        """(error [counts], sample [N·m]) of each pulse cut for a sample beyond the limit."""
        self._pending: list[float] = []
        self._emitting = False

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
            True when the message held the controlled joint.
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
            return False
        self.position = self.counts(value)
        self.position_stamp = float(stamp)
        return True

    def on_target(self, counts: int) -> None:
        """Take a new desired position [counts]."""
        self.target = int(counts)

    @property
    def emitting(self) -> bool:
        """True while a pulse's samples (or its closing zero) remain to be emitted."""
        return self._emitting

    def fresh(self) -> bool:
        """True when the latest joint state was measured after the last pulse ended."""
        return self.position is not None and self.position_stamp >= self.pulse_end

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
            after the last pulse, or a pulse still being emitted) and when the pulse was cut
            (a sample beyond :attr:`torque_limit`: only its closing zero is emitted, the error
            and the sample are appended to :attr:`cut`).
        """
        if self._emitting or self.target is None or not self.fresh():
            return None
        error = self.target - int(self.position)  # type: ignore[arg-type]
        self.last_error = error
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
