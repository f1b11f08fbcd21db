"""The ``driver`` node: the rig's Arduino Mega in place of the simulator.

Publishes exactly the simulator's sensor topics (pamplate_topics TOUCHSCREEN, IMU,
DIAGNOSTICS) and takes VALVE_COMMAND; everything else is in bridge.py. Parameters
``serial.*``, ``commands.*``, ``touchscreen.*``, ``imu.*`` (config/driver.yaml,
documented in docs/driver.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pamplate_topics as topics
import rclpy
from ament_index_python.packages import get_package_share_directory
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pamplate_runtime.node_runtime import declare_realtime_parameters, run
from pamplate_runtime.parameters import declare_dataclass_parameters, ros_parameters
from pamplate_runtime.params_files import node_key
from pamplate_runtime.stamps import to_ns
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Imu

from pamplate_driver.bridge import Bridge, ImuSample, TouchSample
from pamplate_driver.calibration import ImuCalibration, TouchscreenCalibration
from pamplate_driver.commands import CommandConfig, CommandRefused
from pamplate_driver.link import LinkConfig
from pamplate_driver.parameter_ranges import DRIVER
from pamplate_msgs.msg import Touchscreen, ValveCommand

WATCHDOG_PERIOD = 0.01  # [s] host watchdog check
DIAGNOSTICS_PERIOD = 1.0  # [s]
DIAGNOSTICS_NAME = "pamplate_driver: arduino link"


def installed_driver_yaml() -> Path:
    return Path(get_package_share_directory("pamplate_driver")) / "config" / "driver.yaml"


class DriverNode(Node):
    def __init__(self) -> None:
        super().__init__("driver")
        defaults = ros_parameters(installed_driver_yaml(), node_key("driver"))
        declare_realtime_parameters(self, defaults)
        link = declare_dataclass_parameters(self, "serial", LinkConfig, defaults["serial"],
                                            lambda c: self.bridge.link.reconfigure(c), DRIVER)
        commands = declare_dataclass_parameters(self, "commands", CommandConfig, defaults["commands"],
                                                lambda c: self.bridge.set_commands(c), DRIVER)
        touchscreen = declare_dataclass_parameters(self, "touchscreen", TouchscreenCalibration,
                                                   defaults["touchscreen"],
                                                   lambda c: self.bridge.set_calibration(touchscreen=c), DRIVER)
        imu = declare_dataclass_parameters(self, "imu", ImuCalibration, defaults["imu"],
                                           lambda c: self.bridge.set_calibration(imu=c), DRIVER)
        self.touch_pub = self.create_publisher(topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name, topics.TOUCHSCREEN.qos)
        self.imu_pub = self.create_publisher(topics.IMU.type, topics.IMU.name, topics.IMU.qos)
        self.diag_pub = self.create_publisher(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name, topics.DIAGNOSTICS.qos)
        self.bridge = Bridge(link, commands, touchscreen, imu, (ValveCommand.MIN_VOLTAGE, ValveCommand.MAX_VOLTAGE),
                             lambda: self.get_clock().now().nanoseconds, self.publish_touch, self.publish_imu,
                             self.log)
        self.create_subscription(topics.VALVE_COMMAND.type, topics.VALVE_COMMAND.name, self.on_command,
                                 topics.VALVE_COMMAND.qos)
        self.create_timer(WATCHDOG_PERIOD, self.bridge.tick)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics)
        self.get_logger().info(f"opening {link.port} at {link.baud} bit/s")
        self.bridge.start()

    def log(self, level: int, text: str) -> None:
        # One call site per severity: rclpy refuses a site whose severity changes.
        if level == 0:
            self.get_logger().info(text)
        elif level == 1:
            self.get_logger().warning(text)
        else:
            self.get_logger().error(text)

    def on_command(self, msg: ValveCommand) -> None:
        try:
            self.bridge.command(msg.valve_x, msg.valve_y, msg.sequence, to_ns(msg.header.stamp))
        except CommandRefused as refused:
            self.get_logger().warning(str(refused), throttle_duration_sec=1.0)

    def publish_touch(self, sample: TouchSample) -> None:
        if not self.context.ok():  # Ctrl-C: rclpy is down, the link not stopped yet
            return
        msg = Touchscreen()
        msg.header.stamp = Time(nanoseconds=sample.y_stamp_ns).to_msg()
        msg.header.frame_id = topics.PLATE_FRAME
        msg.x_stamp = Time(nanoseconds=sample.x_stamp_ns).to_msg()
        msg.y_stamp = msg.header.stamp
        msg.touching = sample.touching
        msg.x, msg.y = sample.x, sample.y
        msg.x_raw, msg.y_raw, msg.pressure_raw = sample.x_raw, sample.y_raw, sample.pressure_raw
        self.touch_pub.publish(msg)

    def publish_imu(self, sample: ImuSample) -> None:
        if not self.context.ok():
            return
        msg = Imu()
        msg.header.stamp = Time(nanoseconds=sample.stamp_ns).to_msg()
        msg.header.frame_id = topics.IMU_FRAME
        msg.orientation_covariance[0] = -1.0  # no orientation estimate
        av, la = msg.angular_velocity, msg.linear_acceleration
        av.x, av.y, av.z = sample.angular_velocity
        la.x, la.y, la.z = sample.linear_acceleration
        self.imu_pub.publish(msg)

    def publish_diagnostics(self) -> None:
        report = self.bridge.diagnostics()
        status = DiagnosticStatus(level=bytes([report.level]), name=DIAGNOSTICS_NAME,
                                  message=report.message, hardware_id=self.bridge.link.config.port,
                                  values=[KeyValue(key=k, value=v) for k, v in report.values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def close(self) -> None:
        """Neutral to the port, whatever state the link is in."""
        logger = rclpy.logging.get_logger("pamplate_driver")  # not the node's: its rosout is gone after Ctrl-C
        if self.bridge.close():
            logger.info("valves set to neutral")
        else:
            logger.warning("could not write neutral: the port is gone (the firmware watchdog will)")


USAGE = """The pamplate hardware driver: the rig's Arduino Mega in place of the simulator.

Publishes touchscreen, imu and /diagnostics, takes valve_command (docs/driver.md).
Parameters (serial.*, commands.*, touchscreen.*, imu.*) come after --ros-args:

  driver --ros-args --params-file config/driver.yaml -p serial.port:=/dev/ttyUSB0
"""


def parse_help(argv: list[str]) -> None:
    """Answer ``--help`` before rclpy starts; everything from ``--ros-args`` on is rclpy's."""
    ours = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    argparse.ArgumentParser(prog="driver", description=USAGE,
                            formatter_class=argparse.RawDescriptionHelpFormatter).parse_args(ours)


def main(args=None) -> None:
    parse_help(sys.argv if args is None else args)
    run("driver", DriverNode, args, before_destroy=DriverNode.close)
