"""The reference node: publishes the ball set-point and its derivatives at a fixed rate.

Wiring only; trajectories and their feasibility check are in
:mod:`pamplate_control.trajectories`. A change of ``trajectory`` (or of its shape) at
run time blends smoothly from the old one over ``transition_time``; a trajectory that
leaves the plate or needs more than the valves can give is refused with the reason.
"""

from __future__ import annotations

import pamplate_topics as topics
from pamplate_runtime.node_runtime import run
from pamplate_sim.plant import linear_model
from pamplate_sim.plant_parameters import declare_plant_parameters
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from pamplate_control import parameter_ranges, reference_config
from pamplate_control.feedforward import feedforward_from_model
from pamplate_control.node_parameters import current, declare, installed_defaults
from pamplate_control.trajectories import Transition
from pamplate_msgs.msg import Reference


class ReferenceNode(Node):
    def __init__(self, **kwargs):
        super().__init__("reference", **kwargs)
        self.plant = declare_plant_parameters(self)
        defaults = installed_defaults("reference", "reference.yaml")
        declare(self, defaults, reference_config.describe, parameter_ranges.REFERENCE)
        self._names = tuple(defaults)
        values = current(self, self._names)
        self.feedforward = feedforward_from_model(*linear_model(self.plant))
        self.trajectory = reference_config.checked(
            reference_config.trajectory(values), self.feedforward, values, self.plant
        )
        self.rate = reference_config.rate(values)
        self._pending = None
        self._started = self._now()
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self._publisher = self.create_publisher(topics.REFERENCE.type, topics.REFERENCE.name, topics.REFERENCE.qos)
        self._timer = self.create_timer(1.0 / self.rate, self._tick)
        self.get_logger().info(f"publishing '{self.trajectory.name}' at {self.rate:g} Hz")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _validate(self, changed) -> SetParametersResult:
        mine = {p.name: p.value for p in changed if p.name in self._names}
        if not mine:
            return SetParametersResult(successful=True)
        values = {**current(self, self._names), **mine}
        try:
            rate = reference_config.rate(values)
            target = reference_config.trajectory(values)
            now = self._now()
            blend = Transition(self.trajectory, now - self._started, target, reference_config.transition_time(values))
            reference_config.checked(blend, self.feedforward, values, self.plant)
        except ValueError as error:
            self.get_logger().error(f"refused {', '.join(mine)}: {error}")
            return SetParametersResult(successful=False, reason=str(error))
        self._pending = (rate, blend, now)
        return SetParametersResult(successful=True)

    def _apply(self, changed) -> None:
        if self._pending is None:
            return
        rate, self.trajectory, self._started = self._pending
        self._pending = None
        if rate != self.rate:
            self.rate = rate
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / rate, self._tick)
        self.get_logger().info(f"now publishing '{self.trajectory.name}'")

    def _tick(self) -> None:
        stamp = self.get_clock().now()
        d = self.trajectory.sample(stamp.nanoseconds * 1e-9 - self._started)
        msg = Reference(trajectory=self.trajectory.name)
        msg.header.stamp, msg.header.frame_id = stamp.to_msg(), topics.PLATE_FRAME
        msg.x, msg.y = float(d[0, 0]), float(d[0, 1])
        msg.x_dot, msg.y_dot = float(d[1, 0]), float(d[1, 1])
        msg.x_ddot, msg.y_ddot = float(d[2, 0]), float(d[2, 1])
        msg.x_jerk, msg.y_jerk = float(d[3, 0]), float(d[3, 1])
        msg.x_snap, msg.y_snap = float(d[4, 0]), float(d[4, 1])
        self._publisher.publish(msg)


def main(args=None):
    run("reference", ReferenceNode, args)
