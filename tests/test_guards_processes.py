"""Input guards attacked where a user would: rogue publishers (rclpy, in the test) against
the real driver, simulator and controller processes, started like ``ros2 run``."""

import time

import pamplate_topics as topics
import pytest
from builtin_interfaces.msg import Time
from pamplate_sim.emulated_arduino import EmulatedArduino, default_rig
from ros_processes import DEVICE_PRIORITY, call_service, isolated_env, start, stop, wait_for
from sensor_msgs.msg import Imu
from test_driver_pty import Probe as DriverProbe
from test_driver_pty import start_driver

from pamplate_msgs.msg import ControllerStatus, Reference, Touchscreen, ValveCommand
from pamplate_msgs.srv import PlaceBall, PushBall


def stamp_from(node, offset: float) -> Time:
    ns = node.get_clock().now().nanoseconds + round(offset * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def values_of(diagnostics, name_part):
    """Key-value pairs of the newest status whose name contains ``name_part``."""
    for msg in reversed(diagnostics):
        for status in msg.status:
            if name_part in status.name:
                return status, {kv.key: kv.value for kv in status.values}
    return None, {}


# The driver ----------------------------------------------------------------------------


def test_the_driver_refuses_negative_zero_and_future_stamps_and_keeps_running(tmp_path, ros_domain):
    """12: one ValveCommand with a negative header.stamp.sec made the driver exit 1 (Time.from_msg)."""
    emulated = default_rig(seed=3)
    emulated.place_ball(0.0, 0.0, hold=True)
    arduino = EmulatedArduino(tmp_path / "ttyEMU", emulated, priority=DEVICE_PRIORITY).start()
    probe = DriverProbe(ros_domain)
    log = tmp_path / "driver.log"
    driver = start_driver(arduino.link, ros_domain, log)
    try:
        assert wait_for(lambda: len(probe.touch) > 20, timeout=60, spin=probe.spin_for), log.read_text()
        count = len(arduino.received)
        for sequence, stamp in ((901, Time(sec=-5)), (902, Time(sec=0)), (903, stamp_from(probe.node, 0.5))):
            msg = ValveCommand(valve_x=7.0, valve_y=7.0, sequence=sequence)
            msg.header.stamp = stamp
            probe.commands.publish(msg)
        probe.spin_for(1.5)
        assert driver.poll() is None, log.read_text()
        assert not [c for c in arduino.received[count:] if c.sequence in (901, 902, 903)]
        probe.diagnostics.clear()
        assert wait_for(lambda: probe.diagnostics, timeout=10, spin=probe.spin_for)
        _, values = probe.last_diagnostics()
        assert int(values["commands refused (stale)"]) == 2 and int(values["commands refused (future)"]) == 1
        assert "before this node's clock" in log.read_text()  # the first refusal's warning (throttled: 1 s)
    finally:
        code = stop(driver)
        probe.close()
        arduino.stop()
    assert code == 0, log.read_text()


# The simulator -------------------------------------------------------------------------------


class Watcher:
    """A node in the test's context: publishers a rogue would use, and what the graph says."""

    def __init__(self, node):
        self.node = node
        self.status, self.diagnostics, self.states = [], [], []
        node.create_subscription(topics.CONTROLLER_STATUS.type, topics.CONTROLLER_STATUS.name, self.status.append,
                                 topics.CONTROLLER_STATUS.qos)
        node.create_subscription(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name, self.diagnostics.append,
                                 topics.DIAGNOSTICS.qos)
        node.create_subscription(topics.STATE_TRUE.type, topics.STATE_TRUE.name, self.states.append,
                                 topics.STATE_TRUE.qos)

    def publisher(self, topic):
        return self.node.create_publisher(topic.type, topic.name, topic.qos)

    def call(self, service_type, name, request, timeout=30.0):
        return call_service(self.node, service_type, name, request, timeout)


@pytest.fixture
def watcher(ros_node):
    return Watcher(ros_node)


def test_the_simulator_refuses_old_commands_and_absurd_services(watcher, ros_node, tmp_path):
    log = tmp_path / "simulator.log"
    sim = start("pamplate_sim", "simulator", "--ros-args", "-p", "seed:=4", env=isolated_env(ros_node.domain_id),
                log=log)
    try:
        commands = watcher.publisher(topics.VALVE_COMMAND)
        assert wait_for(lambda: watcher.states, 60, spin=ros_node.spin_for), log.read_text()
        pushed = watcher.call(PushBall, topics.SIM_PUSH[0], PushBall.Request(dvx=1e300))
        assert not pushed.success and "m/s" in pushed.message
        placed = watcher.call(PlaceBall, topics.SIM_PLACE_BALL[0], PlaceBall.Request(vy=-3.0))
        assert not placed.success and "m/s" in placed.message
        end = time.monotonic() + 1.0
        sequence = 0
        while time.monotonic() < end:  # 7 V, stamped 1 s ago: would tilt the plate hard
            sequence += 1
            msg = ValveCommand(valve_x=7.0, valve_y=7.0, sequence=sequence)
            msg.header.stamp = stamp_from(ros_node, -1.0)
            commands.publish(msg)
            ros_node.spin_for(0.01)
        state = watcher.states[-1]
        assert abs(state.dp_x) < 1.0 and abs(state.dp_y) < 1.0, state
        watcher.diagnostics.clear()
        assert wait_for(lambda: values_of(watcher.diagnostics, "simulated rig")[1], 10, spin=ros_node.spin_for)
        status, values = values_of(watcher.diagnostics, "simulated rig")
        assert int(values["commands_rejected_old"]) >= 10 and int(values["commands_accepted"]) == 0
        assert "last refused" in status.message and "command_max_age" in status.message
    finally:
        code = stop(sim)
    assert code == 0, log.read_text()


# The controller ------------------------------------------------------------------------------


def start_controller(ros_node, tmp_path, *args):
    log = tmp_path / "controller.log"
    process = start("pamplate_control", "controller", *args, env=isolated_env(ros_node.domain_id), log=log)
    return process, log


def touch_message(node, offset):
    msg = Touchscreen(touching=True, x=0.01, y=0.0)
    msg.header.stamp = msg.x_stamp = msg.y_stamp = stamp_from(node, offset)
    return msg


def imu_message(node, offset):
    msg = Imu()
    msg.header.stamp = stamp_from(node, offset)
    msg.linear_acceleration.z = 9.81
    return msg


def test_future_stamped_samples_and_set_points_are_refused_by_the_controller(watcher, ros_node, tmp_path):
    """12: two samples stamped in the future kept the controller ACTIVE with no sensor data."""
    controller, log = start_controller(ros_node, tmp_path)
    try:
        touch, imu, reference = (watcher.publisher(t) for t in (topics.TOUCHSCREEN, topics.IMU, topics.REFERENCE))
        assert wait_for(lambda: watcher.status, 90, spin=ros_node.spin_for), log.read_text()
        assert wait_for(lambda: touch.get_subscription_count() and reference.get_subscription_count(), 30,
                        spin=ros_node.spin_for)
        for _ in range(2):
            touch.publish(touch_message(ros_node, 30.0))
            imu.publish(imu_message(ros_node, 30.0))
            ros_node.spin_for(0.02)
        future = Reference(x=0.05, x_dot=1.0)
        future.header.stamp = stamp_from(ros_node, 10.0)
        reference.publish(future)
        watcher.status.clear()
        ros_node.spin_for(1.0)
        assert watcher.status and all(s.mode != ControllerStatus.MODE_ACTIVE for s in watcher.status)
        assert "ahead of this node's clock" in watcher.status[-1].message, watcher.status[-1].message
        watcher.diagnostics.clear()
        assert wait_for(lambda: values_of(watcher.diagnostics, "controller")[1], 10, spin=ros_node.spin_for)
        _, values = values_of(watcher.diagnostics, "controller")
        assert values["touchscreen refused (future)"] == "2" and values["imu refused (future)"] == "2"
        assert values["reference refused (future)"] == "1"
    finally:
        code = stop(controller)
    assert code == 0, log.read_text()


def test_a_second_publisher_on_a_sensor_topic_is_a_fault_with_the_reason(watcher, ros_node, tmp_path):
    controller, log = start_controller(ros_node, tmp_path)
    try:
        watcher.publisher(topics.TOUCHSCREEN)
        assert wait_for(lambda: watcher.status, 90, spin=ros_node.spin_for), log.read_text()
        ros_node.spin_for(1.5)
        assert not watcher.status[-1].faults & ControllerStatus.FAULT_CONFLICTING_PUBLISHERS
        watcher.publisher(topics.TOUCHSCREEN)  # a second rig's sensor
        watcher.publisher(topics.VALVE_COMMAND)  # and its controller

        def conflict():
            last = watcher.status[-1]
            return last.faults & ControllerStatus.FAULT_CONFLICTING_PUBLISHERS

        assert wait_for(conflict, 10, spin=ros_node.spin_for), watcher.status[-1]
        message = watcher.status[-1].message
        assert "2 on touchscreen" in message and "2 on valve_command" in message and "second rig" in message
    finally:
        code = stop(controller)
    assert code == 0, log.read_text()


def test_a_controller_on_wall_time_against_a_simulator_on_sim_time_names_use_sim_time(watcher, ros_node, tmp_path):
    """13.10: it said "touchscreen data 1797333809 s old" and nothing else."""
    sim_log = tmp_path / "simulator.log"
    sim = start("pamplate_sim", "simulator", "--ros-args", "-p", "real_time_factor:=0.5",
                env=isolated_env(ros_node.domain_id), log=sim_log)
    controller, log = start_controller(ros_node, tmp_path)
    try:
        def hinted():
            return watcher.status and "use_sim_time is probably wrong" in watcher.status[-1].message

        assert wait_for(hinted, 120, spin=ros_node.spin_for), watcher.status[-1] if watcher.status else log.read_text()
        assert watcher.status[-1].mode != ControllerStatus.MODE_ACTIVE
    finally:
        codes = stop(controller), stop(sim)
    assert codes == (0, 0), log.read_text() + sim_log.read_text()
