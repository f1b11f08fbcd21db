"""The controller node: sensor topics in, valve command, state estimate and status out.

Wiring only; the law, the estimator and the fail-safe are in
:class:`pamplate_control.control_loop.ControlLoop`. Parameters: ``plant.*`` (shared,
from plant.yaml) and those of config/controller.yaml; a run-time change is validated
by designing the new controller first, and refused with the reason if that fails.
"""

from __future__ import annotations

import time

import numpy as np
import pamplate_topics as topics
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pamplate_runtime.node_runtime import declare_realtime_parameters, run
from pamplate_runtime.stamps import to_seconds as seconds
from pamplate_sim.plant import STATE_NAMES
from pamplate_sim.plant_parameters import declare_plant_parameters
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from pamplate_control import parameter_ranges
from pamplate_control.config import WEIGHTS, ControllerConfig, build_law, build_loop, describe
from pamplate_control.feedforward import ORDER
from pamplate_control.node_parameters import current, declare, installed_defaults
from pamplate_control.timing import LoopTiming
from pamplate_msgs.msg import ControllerStatus, PlateState, ValveCommand

#: Parameters whose change only needs a new law (gains, MPC); any other restarts the estimator.
GAIN_ONLY = ("bryson.", "lqr.", "rate", "feedforward", "law", "mpc.", "excitation.")
DIAGNOSTICS_PERIOD = 1.0  # [s]
#: Topics a rig has one publisher of (valve_command: this node); a second is a fault.
SINGLE_PUBLISHER = (topics.REFERENCE, topics.TOUCHSCREEN, topics.IMU, topics.VALVE_COMMAND)


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        self.plant = declare_plant_parameters(self, on_change=self._plant_changed)
        defaults = installed_defaults("controller", "controller.yaml")
        declare_realtime_parameters(self, defaults)
        declare(self, defaults, describe, parameter_ranges.CONTROLLER, optional_arrays=tuple(WEIGHTS))
        self._names = tuple(defaults) + tuple(n for n in WEIGHTS if n not in defaults)
        self.config = ControllerConfig.from_parameters(current(self, self._names))
        self.loop = build_loop(self.plant, self.config)
        self._pending: tuple[ControllerConfig, object] | None = None
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)

        self._valve = self.create_publisher(
            topics.VALVE_COMMAND.type, topics.VALVE_COMMAND.name, topics.VALVE_COMMAND.qos
        )
        self._status = self.create_publisher(
            topics.CONTROLLER_STATUS.type, topics.CONTROLLER_STATUS.name, topics.CONTROLLER_STATUS.qos
        )
        self._estimate = self.create_publisher(
            topics.STATE_ESTIMATE.type, topics.STATE_ESTIMATE.name, topics.STATE_ESTIMATE.qos
        )
        self._diagnostics = self.create_publisher(
            topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name, topics.DIAGNOSTICS.qos
        )
        self.create_subscription(
            topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name, self._on_touch, topics.TOUCHSCREEN.qos
        )
        self.create_subscription(topics.IMU.type, topics.IMU.name, self._on_imu, topics.IMU.qos)
        self.create_subscription(topics.REFERENCE.type, topics.REFERENCE.name, self._on_reference, topics.REFERENCE.qos)
        self._sequence = 0
        self._last = None
        self.timing = LoopTiming()
        self._timer = self.create_timer(self.config.period, self._tick)
        self._diagnostics_due = 0.0
        self._fallbacks = 0  # periods in which the MPC gave way to the LQR command
        poles = np.abs(self.loop.design.closed_loop_poles).max()
        self.get_logger().info(
            f"{self.loop.law.name} at {self.config.rate:g} Hz, LQR closed-loop |z| max {poles:.4f}"
        )

    # Parameters ---------------------------------------------------------------------

    def _validate(self, changed) -> SetParametersResult:
        mine = {p.name: p for p in changed if p.name in self._names}
        if not mine:
            return SetParametersResult(successful=True)
        values = current(self, self._names)
        for name, parameter in mine.items():
            value = parameter.value
            values[name] = value.tolist() if hasattr(value, "tolist") else value
        try:
            config = ControllerConfig.from_parameters(values)
            gains_only = all(n.startswith(GAIN_ONLY) for n in mine)
            candidate = build_law(self.plant, config) if gains_only else build_loop(self.plant, config)
        except ValueError as error:
            self.get_logger().error(f"refused {', '.join(mine)}: {error}")
            return SetParametersResult(successful=False, reason=str(error))
        self._pending = (config, candidate)
        return SetParametersResult(successful=True)

    def _apply(self, changed) -> None:
        if self._pending is None:
            return
        config, candidate = self._pending
        self._pending = None
        if isinstance(candidate, type(self.loop)):
            self.loop = candidate
        else:
            self.loop.set_law(candidate)
            self.loop.use_feedforward = config.feedforward
        if config.rate != self.config.rate:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(config.period, self._tick)
            self.timing.restart()
        self.config = config
        poles = np.abs(self.loop.design.closed_loop_poles).max()
        self.get_logger().info(
            f"new controller in use: {self.loop.law.name} at {config.rate:g} Hz, LQR closed-loop |z| max {poles:.4f}"
        )

    def _plant_changed(self, plant) -> None:
        try:
            loop = build_loop(plant, self.config)
        except ValueError as error:
            self.get_logger().error(
                f"plant parameters changed, but no controller for them: {error}; keeping the old one"
            )
            return
        self.plant, self.loop = plant, loop

    # Topics -------------------------------------------------------------------------

    def _on_touch(self, msg) -> None:
        self.loop.touchscreen(seconds(msg.x_stamp), seconds(msg.y_stamp), msg.touching, msg.x, msg.y)

    def _on_imu(self, msg) -> None:
        w, a = msg.angular_velocity, msg.linear_acceleration
        self.loop.imu(seconds(msg.header.stamp), (w.x, w.y, w.z), (a.x, a.y, a.z))

    def _on_reference(self, msg) -> None:
        values = [
            msg.x,
            msg.y,
            msg.x_dot,
            msg.y_dot,
            msg.x_ddot,
            msg.y_ddot,
            msg.x_jerk,
            msg.y_jerk,
            msg.x_snap,
            msg.y_snap,
        ]
        self.loop.reference(seconds(msg.header.stamp), np.reshape(values, (ORDER + 1, 2)))

    def _tick(self) -> None:
        started, cpu_started = time.perf_counter(), time.thread_time()
        stamp = self.get_clock().now()
        command = self.loop.step(stamp.nanoseconds * 1e-9)
        header_stamp = stamp.to_msg()
        self._publish_valves(command.voltage, header_stamp)
        status = ControllerStatus(
            controller=self.loop.law.name, mode=command.mode, faults=command.faults, message=command.message
        )
        status.header.stamp = header_stamp
        status.saturated_x, status.saturated_y = (bool(s) for s in command.saturated)
        if command.law is not None:
            status.solve_time = command.law.solve_time
            status.iterations = command.law.iterations
            status.constraint_active = command.law.constraint_active
            status.fell_back = command.law.fell_back
            self._fallbacks += command.law.fell_back
        self._status.publish(status)
        if command.estimate is not None:
            estimate = PlateState(**{name: float(v) for name, v in zip(STATE_NAMES, command.estimate, strict=True)})
            estimate.header.stamp, estimate.header.frame_id = header_stamp, topics.PLATE_FRAME
            self._estimate.publish(estimate)
        self._last = command
        self.timing.record(started, time.perf_counter(), time.thread_time() - cpu_started)
        # In the slack after this period's command: a timer of its own, due at the same
        # instant as a tick, ran first in some runs and started that tick 0.8-1 ms late.
        if started >= self._diagnostics_due:
            self._diagnostics_due = started + DIAGNOSTICS_PERIOD
            self._count_publishers()
            self._publish_diagnostics()

    def _count_publishers(self) -> None:
        """A second rig on the domain shows as a second publisher (four graph queries: ~20 us)."""
        counts = {topic.name: self.count_publishers(self.resolve_topic_name(topic.name)) for topic in SINGLE_PUBLISHER}
        self.loop.set_publisher_counts(counts)

    def _publish_valves(self, voltage, stamp) -> None:
        msg = ValveCommand(valve_x=float(voltage[0]), valve_y=float(voltage[1]), sequence=self._sequence)
        msg.header.stamp = stamp
        self._valve.publish(msg)
        self._sequence = (self._sequence + 1) % 2**32

    def publish_neutral(self) -> None:
        """Valves to neutral (on the way out), unless rclpy is down already."""
        if not self.context.ok():
            return
        neutral = self.plant.valve_neutral_voltage
        self._publish_valves((neutral, neutral), self.get_clock().now().to_msg())

    def _publish_diagnostics(self) -> None:
        summary = self.timing.summary()
        status = DiagnosticStatus(name="controller: control loop", hardware_id="pamplate")
        last = self._last
        healthy = last is not None and last.mode == ControllerStatus.MODE_ACTIVE
        status.level = DiagnosticStatus.OK if healthy else DiagnosticStatus.WARN
        status.message = "active" if healthy else (last.message if last is not None else "not started")
        status.values = [KeyValue(key=f"{k} [ms]", value=f"{v * 1e3:.4f}") for k, v in summary.items()]
        bias = self.loop.estimator.gyro_bias
        status.values += [
            KeyValue(key="rate [Hz]", value=f"{self.config.rate:g}"),
            KeyValue(key="commands sent", value=str(self._sequence)),
            KeyValue(key="control law", value=self.loop.law.name),
            KeyValue(key="MPC fallbacks to LQR", value=str(self._fallbacks)),
            KeyValue(key="gyro bias estimate x [rad/s]", value=f"{bias[0]:.5f}"),
            KeyValue(key="gyro bias estimate y [rad/s]", value=f"{bias[1]:.5f}"),
        ]
        for source, refusals in self.loop.refusals.items():
            status.values += [
                KeyValue(key=f"{source} refused ({kind})", value=str(n)) for kind, n in sorted(refusals.counts.items())
            ]
            if refusals.last is not None:
                status.values.append(KeyValue(key=f"{source} last refused", value=refusals.last.reason))
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)


def main(args=None):
    run("controller", ControllerNode, args, before_destroy=ControllerNode.publish_neutral)
