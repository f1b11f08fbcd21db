"""The emulated Arduino, through its pty, read with pyserial and the protocol module:
it behaves like the firmware (HELLO on open, 200 Hz, command watchdog, config), its
faults do what they say, and the pure SerialLink reconnects through them."""

import time

import pytest
import serial
import yaml
from pamplate_driver.bridge import Bridge
from pamplate_driver.calibration import ImuCalibration, TouchscreenCalibration
from pamplate_driver.commands import CommandConfig
from pamplate_driver.link import LinkConfig, LinkState, SerialLink
from pamplate_runtime.params_files import node_key
from pamplate_sim.emulated_arduino import EmulatedArduino, default_rig
from ros_processes import CONFIG, DEVICE_PRIORITY

from pamplate_driver import protocol as p


@pytest.fixture
def arduino(tmp_path):
    rig = default_rig(seed=5)
    rig.place_ball(0.09, -0.0725, hold=True)  # a quarter of the plate off centre, held there
    with EmulatedArduino(tmp_path / "ttyEMU", rig, priority=DEVICE_PRIORITY) as board:
        yield board


class Port:
    def __init__(self, path):
        self.serial = serial.Serial(str(path), 250000, timeout=0.02)
        self.decoder = p.StreamDecoder()

    def read_for(self, seconds):
        frames, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            frames += [f for _, f in self.decoder.feed(self.serial.read(4096))]
        return frames

    def send(self, frame, sequence=0):
        self.serial.write(p.encode(frame, sequence))


def sensors(frames):
    return [f for f in frames if isinstance(f, p.Sensor)]


def test_opening_the_port_resets_it_to_hello_then_200_hz_of_consistent_frames(arduino):
    port = Port(arduino.link)
    frames = port.read_for(1.2)
    assert isinstance(frames[0], p.Hello) and frames[0].protocol_version == p.PROTOCOL_VERSION
    stream = sensors(frames)
    span_us = stream[-1].x_time_us - stream[0].x_time_us
    assert 180 < len(stream) / 1.2 <= 205
    assert span_us / (len(stream) - 1) == pytest.approx(5000, rel=0.05)
    assert all(f.y_time_us - f.x_time_us == 1000 for f in stream)
    assert port.decoder.counters.errors == 0 and port.decoder.counters.dropped == 0
    # Ball at (+w/4, -l/4): nominal counts 511.5 +- 1023/4, within the sensor noise.
    touching = [f for f in stream if f.touching]
    assert len(touching) == len(stream)
    assert sum(f.x_raw for f in touching) / len(touching) == pytest.approx(511.5 + 1023 / 4, abs=2)
    assert sum(f.y_raw for f in touching) / len(touching) == pytest.approx(511.5 - 1023 / 4, abs=2)
    # Level plate at rest: the accelerometer reads +1 g up.
    assert sum(f.accel_z for f in stream) / len(stream) == pytest.approx(16384, rel=0.01)


def test_commands_drive_the_valves_and_the_watchdog_returns_them_to_neutral(arduino):
    port = Port(arduino.link)
    port.read_for(0.2)
    port.send(p.Command(7250, 2500, 77))
    echoed = sensors(port.read_for(0.06))
    assert arduino.valves == (7.25, 2.5)
    assert echoed[-1].command_sequence == 77 and not echoed[-1].flags & p.FLAG_COMMAND_TIMEOUT
    frames = port.read_for(0.25)
    assert arduino.valves == (5.0, 5.0)
    assert any(isinstance(f, p.Fault) and f.code == p.FAULT_COMMAND_TIMEOUT for f in frames)
    assert sensors(frames)[-1].flags & p.FLAG_COMMAND_TIMEOUT


def test_config_sets_the_watchdog_and_touch_threshold_and_is_answered(arduino):
    port = Port(arduino.link)
    port.read_for(0.2)
    port.send(p.Config(300, 900))
    status = [f for f in port.read_for(0.1) if isinstance(f, p.Status)]
    assert status and status[0].command_timeout_ms == 300 and status[0].touch_threshold == 900
    assert not any(f.touching for f in sensors(port.read_for(0.1)))  # pressure ~600 < 900
    port.send(p.Config(5, 100))
    port.read_for(0.05)
    assert arduino.command_timeout_ms == 20  # clamped like the firmware does


def test_injected_faults_reach_the_decoder_counters(arduino):
    port = Port(arduino.link)
    port.read_for(0.2)
    arduino.corrupt_crc(3)
    arduino.truncate(2)
    arduino.inject_garbage(b"\x01\x02\x03\xff\xfe\x00")
    port.read_for(0.3)
    counters = port.decoder.counters
    assert counters.crc == 3
    assert counters.framing + counters.crc + counters.length + counters.unknown_type >= 3 + 2
    assert counters.dropped == 5  # the 5 damaged frames are missing from the sequence
    arduino.silence(0.4)
    port.read_for(0.05)  # what was already on its way
    assert sensors(port.read_for(0.25)) == []
    assert sensors(port.read_for(0.3))


def test_reboot_says_hello_again_and_restarts_the_sequence(arduino):
    port = Port(arduino.link)
    port.read_for(0.3)
    arduino.reboot()
    frames = port.read_for(0.3)
    assert any(isinstance(f, p.Hello) for f in frames)
    assert port.decoder.counters.dropped == 0 and port.decoder.counters.resyncs == 0


def test_a_vanished_port_disappears_and_comes_back_at_the_same_path(arduino):
    port = Port(arduino.link)
    port.read_for(0.2)
    arduino.vanish(0.5)
    time.sleep(0.1)
    assert not arduino.link.exists()
    with pytest.raises(serial.SerialException):
        port.read_for(0.1)
    time.sleep(0.6)
    again = Port(arduino.link)
    assert isinstance(again.read_for(0.2)[0], p.Hello)


def driver_parameters():
    return yaml.safe_load((CONFIG / "driver.yaml").read_text())[node_key("driver")]["ros__parameters"]


def link_config(path, **overrides):
    values = {"port": str(path), "baud": 250000, "reconnect_period": 0.1, "hello_timeout": 0.3,
              "silence_timeout": 0.3, **overrides}
    return LinkConfig.from_mapping(values)


def run_link(config):
    frames = []
    link = SerialLink(config, lambda seq, frame, t: frames.append(frame), time.monotonic_ns, lambda text: None)
    link.start()
    return link, frames


def wait_until(condition, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not condition():
        time.sleep(0.01)
    return condition()


def test_serial_link_reconnects_after_the_cable_is_pulled(arduino):
    link, frames = run_link(link_config(arduino.link))
    try:
        assert wait_until(lambda: link.state is LinkState.CONNECTED, 2.0)
        arduino.vanish(0.4)
        assert wait_until(lambda: link.state is LinkState.DISCONNECTED, 1.0)
        assert wait_until(lambda: link.state is LinkState.CONNECTED and link.reconnects == 1, 3.0)
        count = len(frames)
        assert wait_until(lambda: len(frames) > count + 50, 1.0)
    finally:
        link.close()


def test_serial_link_reopens_a_silent_port_and_counts_a_reboot(arduino):
    link, frames = run_link(link_config(arduino.link))
    try:
        assert wait_until(lambda: link.state is LinkState.CONNECTED, 2.0)
        arduino.reboot()
        assert wait_until(lambda: link.device_resets == 1, 1.0)
        arduino.silence(0.6)
        assert wait_until(lambda: link.state is not LinkState.CONNECTED, 1.0)
        assert wait_until(lambda: link.state is LinkState.CONNECTED and link.reconnects == 1, 3.0)
    finally:
        link.close()


def test_serial_link_asks_a_board_that_did_not_reset_for_hello(tmp_path):
    with EmulatedArduino(tmp_path / "ttyEMU", default_rig(seed=1), reset_on_open=False,
                         priority=DEVICE_PRIORITY) as board:
        link, frames = run_link(link_config(board.link))
        try:
            time.sleep(0.2)
            assert link.state is LinkState.WAITING_FOR_HELLO and frames == []
            assert wait_until(lambda: link.state is LinkState.CONNECTED, 2.0)
            assert isinstance(frames[0], p.Hello) and board.hellos_sent == 1
        finally:
            link.close()


def test_bridge_stamps_run_on_across_the_micros_wraparound(tmp_path):
    rig = default_rig(seed=3)
    rig.place_ball(-0.1, 0.05, hold=True)
    touch, imu = [], []
    with EmulatedArduino(tmp_path / "ttyEMU", rig, micros_start=2**32 - 300_000,  # wraps after 0.3 s
                         priority=DEVICE_PRIORITY) as board:
        bridge = Bridge(link_config(board.link), CommandConfig(0.05, 0.1, 0.1),
                        TouchscreenCalibration.from_mapping(driver_parameters()["touchscreen"]),
                        ImuCalibration.from_mapping(driver_parameters()["imu"]), (0.0, 10.0), time.monotonic_ns,
                        touch.append, imu.append, lambda level, text: None)
        bridge.start()
        try:
            assert wait_until(lambda: len(touch) > 200, 5.0)
        finally:
            bridge.close()
    steps = [(b.y_stamp_ns - a.y_stamp_ns) / 1e6 for a, b in zip(touch, touch[1:], strict=False)]
    assert min(steps) > 0 and max(steps) < 40  # no jump back (or ahead by 71 minutes) at the wrap
    assert sum(steps) / len(steps) == pytest.approx(5.0, rel=0.1)
    assert all(s.x == pytest.approx(-0.1, abs=2e-3) and s.y == pytest.approx(0.05, abs=2e-3) for s in touch)
    assert len(imu) == len(touch)
