"""The driver node, started like ``ros2 run``, talking through a real pty to the
emulated Arduino: topics, rates, calibration, commands, watchdog, faults,
reconnection, and Ctrl-C."""

import math
import time

import numpy as np
import pamplate_topics as topics
import pytest
import rclpy
from pamplate_sim.emulated_arduino import EmulatedArduino, default_rig
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_processes import DEVICE_PRIORITY, isolated_env, next_domain, start, stop, wait_for

from pamplate_msgs.msg import ValveCommand

BALL = (0.05, -0.03)  # [m] where the emulated hand holds the ball
PARAMS = ["serial.reconnect_period:=0.1", "serial.hello_timeout:=1.0", "serial.silence_timeout:=0.3"]


class Probe:
    """A node in its own context on ``domain``, recording what the driver publishes."""

    def __init__(self, domain):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(f"driver_test_probe_{domain}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.touch, self.imu, self.diagnostics = [], [], []
        for topic, store in ((topics.TOUCHSCREEN, self.touch), (topics.IMU, self.imu),
                             (topics.DIAGNOSTICS, self.diagnostics)):
            self.node.create_subscription(topic.type, topic.name, lambda m, s=store: s.append((time.monotonic(), m)),
                                          topic.qos)
        self.commands = self.node.create_publisher(topics.VALVE_COMMAND.type, topics.VALVE_COMMAND.name,
                                                   topics.VALVE_COMMAND.qos)
        self.sequence = 0

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def command(self, valve_x, valve_y, age=0.0):
        self.sequence += 1
        msg = ValveCommand(valve_x=valve_x, valve_y=valve_y, sequence=self.sequence)
        msg.header.stamp = (self.node.get_clock().now() - rclpy.duration.Duration(seconds=age)).to_msg()
        self.commands.publish(msg)
        return self.sequence

    def command_for(self, seconds, valve_x, valve_y, period=0.01):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.command(valve_x, valve_y)
            self.spin_for(period)

    def set_parameter(self, name, value):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        client = self.node.create_client(SetParameters, "/driver/set_parameters")
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(request)
        end = time.monotonic() + 10
        while not future.done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
        self.node.destroy_client(client)
        return future.result().results[0]

    def last_diagnostics(self):
        return status_and_values(self.diagnostics[-1][1])

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def status_and_values(message):
    """(the driver's status, its key -> value) of one /diagnostics message."""
    status = message.status[0]
    return status, {kv.key: kv.value for kv in status.values}


def start_driver(link, domain, log, *params):
    args = ["--ros-args", "-p", f"serial.port:={link}"]
    for param in [*PARAMS, *params]:
        args += ["-p", param]
    return start("pamplate_driver", "driver", *args, env=isolated_env(domain), log=log)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """Emulated Arduino + driver + probe, shared by the tests of this module."""
    tmp = tmp_path_factory.mktemp("driver")
    domain = next_domain()
    emulated = default_rig(seed=11)
    emulated.place_ball(*BALL, hold=True)
    arduino = EmulatedArduino(tmp / "ttyEMU", emulated, priority=DEVICE_PRIORITY).start()
    probe = Probe(domain)
    log = tmp / "driver.log"
    driver = start_driver(arduino.link, domain, log)
    try:
        assert wait_for(lambda: len(probe.touch) > 20, timeout=30, spin=probe.spin_for), log.read_text()
        yield arduino, probe, driver, log
    finally:
        code = stop(driver)
        probe.close()
        arduino.stop()
    assert code == 0, log.read_text()


def test_sensor_topics_come_at_200_hz_calibrated_and_stamped(rig):
    arduino, probe, driver, log = rig
    probe.touch.clear()
    probe.imu.clear()
    probe.spin_for(2.0)
    # 200 Hz on the board's clock: the stamps 5 ms apart. (How many came in 2 s of wall time
    # depends on the emulator, a thread of this process: starved of the GIL, it skips a stall's
    # samples, as a real board would not.)
    for messages in (probe.touch, probe.imu):
        assert len(messages) >= 100, log.read_text()
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in messages])
        assert np.median(np.diff(stamps)) == pytest.approx(0.005, abs=1e-4)
    touch = [m for _, m in probe.touch]
    assert all(m.touching and m.header.frame_id == topics.PLATE_FRAME for m in touch)
    assert sum(m.x for m in touch) / len(touch) == pytest.approx(BALL[0], abs=1e-3)
    assert sum(m.y for m in touch) / len(touch) == pytest.approx(BALL[1], abs=1e-3)
    for m in touch:
        x_to_y = (m.y_stamp.sec - m.x_stamp.sec) + (m.y_stamp.nanosec - m.x_stamp.nanosec) * 1e-9
        assert x_to_y == pytest.approx(1e-3, abs=1e-6)
        assert m.header.stamp == m.y_stamp
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in touch]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    imu = [m for _, m in probe.imu]
    assert all(m.header.frame_id == topics.IMU_FRAME and m.orientation_covariance[0] == -1 for m in imu)
    assert sum(m.linear_acceleration.z for m in imu) / len(imu) == pytest.approx(9.81, abs=0.05)
    # The plate is held still: the gyro shows the simulated residual bias, 0.0017 rad/s on x and -y.
    assert sum(m.angular_velocity.x for m in imu) / len(imu) == pytest.approx(0.0017, abs=4e-4)
    assert sum(m.angular_velocity.y for m in imu) / len(imu) == pytest.approx(-0.0017, abs=4e-4)


def test_valve_commands_arrive_scaled_and_clamped_and_bad_ones_are_refused(rig):
    arduino, probe, driver, log = rig
    def last_sent():  # the probe's newest command as the board got it (a neutral may follow it
        # when the test process was held up longer than host_timeout)
        assert wait_for(lambda: any(c.sequence == probe.sequence for c in arduino.received), 5.0,
                        spin=probe.spin_for)
        return next(c for c in reversed(arduino.received) if c.sequence == probe.sequence)

    probe.command_for(0.2, 6.5, 3.25)
    assert (last_sent().valve_x, last_sent().valve_y) == (6.5, 3.25)
    probe.command_for(0.1, 12.0, -1.0)
    assert (last_sent().valve_x, last_sent().valve_y) == (10.0, 0.0)
    count = len(arduino.received)
    refused = [probe.command(math.nan, 5.0), probe.command(5.0, math.inf), probe.command(6.0, 6.0, age=1.0)]
    probe.spin_for(0.2)
    assert not any(c.sequence in refused for c in arduino.received[count:])
    probe.spin_for(1.2)
    _, values = probe.last_diagnostics()
    assert int(values["commands refused (non-finite)"]) == 2
    assert int(values["commands refused (stale)"]) == 1
    assert int(values["commands clamped"]) >= 1


def test_stopping_commands_gives_neutral_before_the_firmware_timeout(rig):
    arduino, probe, driver, log = rig
    probe.command_for(0.3, 7.0, 7.0)
    stop_at = len(arduino.received)
    probe.spin_for(0.3)
    after = arduino.received[stop_at - 1:]
    last_command = after[0]
    neutral = next(c for c in after if (c.valve_x, c.valve_y) == (5.0, 5.0))
    delay = neutral.time - last_command.time
    assert 0.045 <= delay < 0.1  # host_timeout 0.05 s; the firmware's own is 0.1 s
    assert arduino.valves == (5.0, 5.0)


def test_diagnostics_count_the_injected_faults(rig):
    arduino, probe, driver, log = rig
    probe.spin_for(1.1)
    _, before = probe.last_diagnostics()
    arduino.corrupt_crc(5)
    arduino.truncate(3)
    arduino.inject_garbage(b"\x05\x01\x02\x00")
    probe.spin_for(2.2)
    status, values = probe.last_diagnostics()
    assert status.hardware_id == str(arduino.link)
    assert values["firmware"] == "pamplate-emu 1.0.0" and values["protocol version"] == "1"
    assert int(values["crc errors"]) - int(before["crc errors"]) == 5
    assert int(values["framing errors"]) - int(before["framing errors"]) >= 4
    assert int(values["dropped frames"]) - int(before["dropped frames"]) == 8
    # The frames that came, per host second and per second of the board's clock over the same
    # window, agree. Not 200 Hz less the 8 destroyed: beside two CPU-bound processes the
    # emulator (a thread of this process, sharing its GIL) reported loop overruns and skipped a
    # stall's frames, and the driver rightly counted 164 Hz.
    rate, board_rate = float(values["sensor rate [Hz]"]), float(values["sensor rate on the firmware clock [Hz]"])
    assert 100 <= rate <= 210 and rate == pytest.approx(board_rate, rel=0.1), values


def test_parameters_change_at_run_time_and_bad_values_are_refused(rig):
    arduino, probe, driver, log = rig
    result = probe.set_parameter("touchscreen.pressure_threshold", 900)
    assert result.successful, result.reason
    probe.spin_for(0.2)
    assert arduino.touch_threshold == 900  # sent to the firmware
    probe.touch.clear()
    probe.spin_for(0.2)
    assert probe.touch and not any(m.touching for _, m in probe.touch)  # pressure ~600 counts
    assert probe.set_parameter("touchscreen.pressure_threshold", 100).successful
    refused = probe.set_parameter("commands.host_timeout", 0.5)
    assert not refused.successful and "commands.firmware_timeout" in refused.reason
    probe.spin_for(0.2)
    assert arduino.touch_threshold == 100 and arduino.command_timeout_ms == 100


def test_reboot_and_a_pulled_cable_reconnect_without_restarting_the_node(rig):
    arduino, probe, driver, log = rig
    arduino.reboot()
    probe.spin_for(1.2)
    _, values = probe.last_diagnostics()
    assert values["device resets"] == "1"
    arduino.vanish(1.5)
    probe.spin_for(1.3)
    status, values = probe.last_diagnostics()
    assert status.level == bytes([2]) and values["state"] != "connected"
    probe.touch.clear()
    assert wait_for(lambda: len(probe.touch) > 100, timeout=5, spin=probe.spin_for), log.read_text()
    probe.spin_for(1.1)
    status, values = probe.last_diagnostics()
    assert values["state"] == "connected" and values["reconnects"] == "1"
    assert driver.poll() is None


def test_ctrl_c_leaves_the_valves_neutral(tmp_path):
    domain = next_domain()
    with EmulatedArduino(tmp_path / "ttyEMU", default_rig(seed=2), priority=DEVICE_PRIORITY) as arduino:
        probe = Probe(domain)
        log = tmp_path / "driver.log"
        # Watchdogs at their longest: neither can act before 0.9 s without commands.
        driver = start_driver(arduino.link, domain, log, "commands.host_timeout:=0.9",
                              "commands.firmware_timeout:=1.0", "commands.max_age:=1.0")
        try:
            assert wait_for(lambda: len(probe.touch) > 20, timeout=30, spin=probe.spin_for), log.read_text()
            probe.command_for(0.3, 8.0, 2.0)
            assert arduino.valves == (8.0, 2.0)
            interrupted = time.monotonic()
            code = stop(driver)
            probe.spin_for(0.05)
        finally:
            stop(driver)
            probe.close()
        assert code == 0, log.read_text()
        *commanded, last = arduino.received
        assert (commanded[-1].valve_x, commanded[-1].valve_y) == (8.0, 2.0)
        assert (last.valve_x, last.valve_y) == (5.0, 5.0) and last.time > interrupted
        assert last.time - commanded[-1].time < 0.85  # sooner than either watchdog: the shutdown wrote it
        assert arduino.valves == (5.0, 5.0)
        assert "valves set to neutral" in log.read_text()


def test_a_bad_parameter_stops_the_driver_naming_it(tmp_path):
    log = tmp_path / "driver.log"
    driver = start("pamplate_driver", "driver", "--ros-args", "-p", "commands.host_timeout:=0.5",
                   env=isolated_env(next_domain()), log=log)
    try:
        code = driver.wait(timeout=30)
    finally:
        stop(driver)
    assert code != 0
    assert "commands.host_timeout" in log.read_text()
