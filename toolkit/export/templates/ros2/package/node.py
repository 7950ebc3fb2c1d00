"""ROS 2 node of the pulse controller (toolkit export --target ros2); shipped verbatim.

Parameters (``config/params.yaml``, under the node's name and ``ros__parameters``): the table as
flat arrays with their shape (``displacements``, ``torque_lengths``, ``torques``), ``deadzone``,
``sample_period``, ``pulse_period``, ``counts_per_rev`` and ``joint_name``; every one read-only.

Topics: ``joint_states`` (sensor_msgs/JointState, position [rad]) and ``target`` (std_msgs/Int64,
desired position [counts]) in; ``effort_command`` (std_msgs/Float64 [N·m]) and ``~/error``
(std_msgs/Int64 [counts]) out. Once per pulse period, with a joint state measured after the
previous pulse ended, the error target - position selects the controller's pulse; outside the
deadzone it is published sample by sample at the sample period, then a zero sample. A joint state
older than ``stale_after`` [s] is not acted on. The same behaviour as the ROS 1 node, faults
included (joint states that stop, come out of order or hold no usable position; targets beyond
the table's range), each logged once per episode: both wrap :class:`pulse_loop.PulseLoop`.
"""

from __future__ import annotations

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Int64

from .pulse_controller import (
    DEADZONE,
    DISPLACEMENTS,
    PULSE_PERIOD,
    SAMPLE_PERIOD,
    TORQUES,
    PulseController,
)
from .pulse_loop import PulseLoop

NODE = __package__ or "pulse_controller"


def unflatten(flat: list[float], lengths: list[int]) -> list[list[float]]:
    """Node pulses from the flat array and its shape (samples per node)."""
    if any(n < 0 for n in lengths) or sum(lengths) != len(flat):
        raise ValueError(
            f"torques has {len(flat)} values but torque_lengths {list(lengths)} sum to "
            f"{sum(lengths)}"
        )
    out = []
    start = 0
    for n in lengths:
        out.append([float(v) for v in flat[start : start + n]])
        start += n
    return out


class PulseControllerNode(Node):
    """The rclpy node: parameters -> PulseController, topics -> PulseLoop."""

    def __init__(self) -> None:
        super().__init__(NODE)
        flat = [v for q in TORQUES for v in q]
        lengths = [len(q) for q in TORQUES]

        def declare(name: str, default, description: str):
            descriptor = ParameterDescriptor(description=description, read_only=True)
            return self.declare_parameter(name, default, descriptor).value

        counts_per_rev = declare("counts_per_rev", 0, "encoder counts per revolution [counts/rev]")
        joint_name = declare("joint_name", "", "joint to control; empty for the first joint")
        sample_period = declare("sample_period", SAMPLE_PERIOD, "one effort sample per period [s]")
        pulse_period = declare("pulse_period", PULSE_PERIOD, "at most one pulse per period [s]")
        deadzone = declare("deadzone", DEADZONE, "no pulse for |error| <= deadzone [counts]")
        displacements = declare(
            "displacements", list(DISPLACEMENTS), "node displacements, increasing [counts]"
        )
        torque_lengths = declare("torque_lengths", lengths, "samples of each node pulse")
        torques = declare("torques", flat, "node pulses concatenated [N·m]")
        declare("n_nodes", len(DISPLACEMENTS), "number of nodes")
        table_range = declare(
            "range", 0, "largest error the guarantee covers [counts]; beyond it a warning"
        )
        stale_after = declare(
            "stale_after", 1.0, "a joint state older than this is not acted on [s]"
        )
        declare("alpha", 0.0, "convergence rate of condition (10) (informational)")
        declare("max_pulses", 0, "pulses of Corollary 2.1 (informational)")
        sha = declare("table_sha256", "", "sha256 of the controller table (informational)")

        controller = PulseController(
            list(displacements),
            unflatten(list(torques), list(torque_lengths)),
            int(deadzone),
            float(sample_period),
            float(pulse_period),
        )
        if controller.capacity * controller.sample_period >= controller.pulse_period:
            raise ValueError("the longest pulse does not fit the pulse period")
        self.controller = controller
        self.loop = PulseLoop(
            controller,
            int(counts_per_rev),
            str(joint_name),
            stale_after=float(stale_after),
            range_counts=int(table_range) if int(table_range) > 0 else None,
        )
        self.effort = self.create_publisher(Float64, "effort_command", 1000)
        self.error_out = self.create_publisher(Int64, "~/error", 10)
        self.create_subscription(JointState, "joint_states", self.on_joint_state, 10)
        self.create_subscription(Int64, "target", self.on_target, 10)
        self.tick = self.create_timer(controller.pulse_period, self.on_pulse_period)
        self.sample_timer = None
        self.was_settled = False
        self.get_logger().info(
            f"table sha256 {sha}, {len(controller.displacements)} nodes, deadzone "
            f"{controller.deadzone} counts, pulse period {controller.pulse_period} s"
        )

    def now(self) -> float:
        """ROS time [s] (wall or simulated)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def on_joint_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.loop.on_joint_state(msg.name, msg.position, stamp or self.now())

    def on_target(self, msg: Int64) -> None:
        self.loop.on_target(msg.data)

    def publish(self, value: float) -> None:
        msg = Float64()
        msg.data = float(value)
        self.effort.publish(msg)

    def on_pulse_period(self) -> None:
        samples = self.loop.on_pulse_period(self.now())
        for level, says in self.loop.take_events():  # fault episodes: once each
            (self.get_logger().warning if level == "warning" else self.get_logger().info)(says)
        if self.loop.cut:  # a sample beyond the table's largest torque: only the closing zero
            cut_error, cut_sample = self.loop.cut.pop()
            self.get_logger().error(
                f"a sample of the pulse for error {cut_error} is {cut_sample:g} N*m, beyond the "
                f"table's {self.loop.torque_limit:g} N*m: pulse cut"
            )
            self.on_sample()
            return
        if samples is None:
            return
        error = Int64()
        error.data = int(self.loop.last_error)
        self.error_out.publish(error)
        settled = not samples
        if settled and not self.was_settled:
            self.get_logger().info(f"error {error.data} counts within the deadzone")
        self.was_settled = settled
        if samples:
            self.on_sample()  # the first sample now, the others at the sample period
            self.sample_timer = self.create_timer(self.controller.sample_period, self.on_sample)

    def on_sample(self) -> None:
        sample = self.loop.next_sample(self.now())
        if sample is not None:
            self.publish(sample)
        if not self.loop.emitting and self.sample_timer is not None:
            self.destroy_timer(self.sample_timer)
            self.sample_timer = None


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = PulseControllerNode()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
