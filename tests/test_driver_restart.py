"""A firmware restart whose HELLO never reaches the driver is found all the same.

Through a real pty: the emulated Arduino writes garbage without a delimiter and then
restarts, so its HELLO is swallowed with the garbage. The driver must notice from the
stream itself (firmware time going back, the sequence restarting, STATUS uptime), map
the firmware clock afresh, send its settings again, count it, and publish no sample
stamped with the old mapping. Unit tests pin each of the signs on its own.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import pytest
from pamplate_driver.bridge import Bridge
from pamplate_driver.calibration import ImuCalibration, TouchscreenCalibration
from pamplate_driver.clock import AHEAD_TOLERANCE_NS, FirmwareClock
from pamplate_driver.commands import CommandConfig
from pamplate_driver.protocol import Sensor, Status, encode
from pamplate_sim.emulated_arduino import EmulatedArduino, default_rig
from ros_processes import DEVICE_PRIORITY
from test_emulated_arduino import driver_parameters, link_config, wait_until

STATUS = Status(5000, 0, 100, 100, 5000, 5000, 0, 0, 0, 0, 0, 0)
FIRMWARE_TIMEOUT = 0.2  # [s] not the firmware's default (0.1 s): shows that the settings were sent again


def make_bridge(link_path, touch: list) -> Bridge:
    parameters = driver_parameters()
    return Bridge(link_config(link_path), CommandConfig(0.05, FIRMWARE_TIMEOUT, 0.1),
                  TouchscreenCalibration.from_mapping(parameters["touchscreen"]),
                  ImuCalibration.from_mapping(parameters["imu"]), (0.0, 10.0), time.monotonic_ns,
                  lambda sample: touch.append((time.monotonic_ns(), sample)), lambda sample: None,
                  lambda level, text: None)


def test_clock_tells_time_going_back_and_a_jump_ahead_of_arrival():
    clock = FirmwareClock()
    clock.observe(5_000_000, 10_000_000_000)
    assert clock.discontinuity(5_005_000, 10_005_500_000) is None
    assert "went back" in clock.discontinuity(40_000, 10_010_000_000)
    # After more than 2^31 us of uptime a restart looks like a forward wrap: mapped far after its arrival.
    late = FirmwareClock()
    late.observe(3_000_000_000, 10_000_000_000)
    assert "ahead" in late.discontinuity(60_000, 10_100_000_000)
    assert late.discontinuity(3_000_005_000 + AHEAD_TOLERANCE_NS // 2000, 10_000_005_000) is None


def test_status_uptime_going_back_is_a_restart(tmp_path):
    bridge = make_bridge(tmp_path / "nothing", [])
    for sequence, uptime_ms in enumerate((5000, 5100, 120)):
        # the link's frame callback, called as its reader thread would
        bridge._on_frame(sequence, replace(STATUS, uptime_ms=uptime_ms), 0)
    assert bridge.restarts_detected == 1


def test_a_sequence_that_jumps_back_is_a_restart(tmp_path):
    bridge = make_bridge(tmp_path / "nothing", [])
    frames = b"".join(encode(replace(STATUS, uptime_ms=100 * k), sequence) for k, sequence in
                      enumerate((20000, 20001, 3)))  # uptime moving on: only the sequence says so
    for sequence, frame in bridge.link.decoder.feed(frames):
        bridge._on_frame(sequence, frame, 0)
    assert bridge.link.decoder.counters.resyncs == 1 and bridge.restarts_detected == 1


def test_a_restart_whose_hello_is_lost_is_detected_and_remapped(tmp_path):
    rig = default_rig(seed=4)
    rig.place_ball(0.02, 0.01, hold=True)
    touch: list = []
    with EmulatedArduino(tmp_path / "ttyEMU", rig, priority=DEVICE_PRIORITY) as board:
        bridge = make_bridge(board.link, touch)
        bridge.start()
        try:
            assert wait_until(lambda: board.command_timeout_ms == round(FIRMWARE_TIMEOUT * 1000), 10.0)
            time.sleep(1.5)  # firmware time well past what it restarts from
            hellos = board.hellos_sent
            board.inject_garbage(b"\x5a" * 12)  # no delimiter: the HELLO after it is part of this block
            board.reboot()
            restarted = time.monotonic_ns()
            assert wait_until(lambda: board.hellos_sent > hellos, 2.0)
            assert wait_until(lambda: bridge.restarts_detected >= 1, 3.0)
            assert wait_until(lambda: board.command_timeout_ms == round(FIRMWARE_TIMEOUT * 1000), 3.0)
            time.sleep(0.5)
            report = dict(bridge.diagnostics().values)
        finally:
            bridge.close()
    assert bridge.link.device_resets == 0, "the HELLO got through: this test no longer loses it"
    assert bridge.restarts_detected == 1
    assert report["device restarts without HELLO"] == "1"
    after = [(received, sample) for received, sample in touch if received > restarted]
    assert len(after) > 50
    lags = [(received - sample.y_stamp_ns) * 1e-9 for received, sample in after]
    # Every sample after the restart is stamped from the new mapping: about at its arrival (the
    # mapping slews, so a fraction of a millisecond after it is possible), not 1.5 s earlier.
    assert min(lags) > -0.005 and max(lags) < 0.25, (min(lags), max(lags))


def test_the_rate_on_the_firmware_clock_counts_frames_per_second_of_their_stamps(tmp_path):
    # Frames that arrive late (a loaded host) leave it at the firmware's 200 Hz; a lost frame
    # lowers it; a restart (firmware time going back) gives no rate for that window.
    bridge = make_bridge(tmp_path / "ttyNONE", [])

    def feed(cycles):
        for k in cycles:
            us = 1_000_000 + 5000 * k
            bridge._on_frame(k, Sensor(us, us + 1000, us + 1000, 500, 500, 600, 1, 0, 0, 0, 0, 0, 16384, 0),
                             time.monotonic_ns())

    rate = lambda: float(dict(bridge.diagnostics().values)["sensor rate on the firmware clock [Hz]"])  # noqa: E731
    feed(range(11))
    rate()
    feed(range(11, 41))
    assert rate() == pytest.approx(200.0, abs=0.05)
    feed(k for k in range(41, 71) if k != 60)
    assert rate() == pytest.approx(29 / 0.150, abs=0.05)
    bridge.clock.reset()  # as a HELLO does
    feed(range(5))
    assert math.isnan(rate())
