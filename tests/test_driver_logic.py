"""The driver's ROS-free logic: command checks and the host watchdog, the firmware clock."""

import math

import pytest
from pamplate_driver.clock import FirmwareClock
from pamplate_driver.commands import CommandConfig, CommandGate, CommandRefused
from pamplate_driver.link import LinkConfig
from pamplate_driver.protocol import Command

MS = 1_000_000  # ns
CONFIG = CommandConfig(host_timeout=0.05, firmware_timeout=0.1, max_age=0.1)


def test_commands_are_scaled_to_millivolts_and_clamped():
    gate = CommandGate(CONFIG, 0.0, 10.0)
    assert gate.accept(5.0, 7.25, 3, 1000 * MS, 1000 * MS) == Command(5000, 7250, 3)
    assert gate.accept(-1.0, 12.0, 4, 1000 * MS, 1001 * MS) == Command(0, 10000, 4)
    assert gate.counters.clamped == 1 and gate.counters.accepted == 2


@pytest.mark.parametrize("x, y", [(math.nan, 5.0), (5.0, math.inf), (-math.inf, 5.0)])
def test_non_finite_commands_are_refused(x, y):
    gate = CommandGate(CONFIG, 0.0, 10.0)
    with pytest.raises(CommandRefused, match="not finite"):
        gate.accept(x, y, 1, 0, 0)
    assert gate.counters.non_finite == 1 and gate.counters.accepted == 0


def test_stale_and_future_commands_are_refused():
    gate = CommandGate(CONFIG, 0.0, 10.0)
    with pytest.raises(CommandRefused, match="commands.max_age"):
        gate.accept(6.0, 6.0, 1, 0, 150 * MS)
    with pytest.raises(CommandRefused, match="ahead of this node's clock"):
        gate.accept(6.0, 6.0, 2, 300 * MS, 150 * MS)
    assert gate.accept(6.0, 6.0, 3, 100 * MS, 150 * MS) == Command(6000, 6000, 3)
    assert gate.accept(6.0, 6.0, 4, 155 * MS, 150 * MS) == Command(6000, 6000, 4)  # within the skew allowance
    assert gate.counters.stale == 1 and gate.counters.future == 1


def test_watchdog_sends_neutral_once_after_the_host_timeout():
    gate = CommandGate(CONFIG, 0.0, 10.0)
    assert gate.watchdog(10_000 * MS) is None  # no command yet: nothing to time out
    gate.accept(7.0, 3.0, 1, 0, 0)
    assert gate.watchdog(49 * MS) is None
    assert gate.watchdog(50 * MS) == Command(5000, 5000, 0)
    assert gate.watchdog(60 * MS) is None
    gate.accept(7.0, 3.0, 2, 100 * MS, 100 * MS)
    assert gate.watchdog(151 * MS) == Command(5000, 5000, 0)
    assert gate.counters.watchdog_neutral == 2


@pytest.mark.parametrize("values, message", [
    ({"host_timeout": 0.1, "firmware_timeout": 0.1}, "shorter than commands.firmware_timeout"),
    ({"firmware_timeout": 2.0}, "commands.firmware_timeout"),
    ({"max_age": -1.0}, "commands.max_age"),
    ({"host_timeout": float("nan")}, "commands.host_timeout"),
])
def test_bad_command_parameters_are_refused_by_name(values, message):
    with pytest.raises(ValueError, match=message):
        CommandConfig.from_mapping({"host_timeout": 0.05, "firmware_timeout": 0.1, "max_age": 0.1, **values})


@pytest.mark.parametrize("values, message", [
    ({"baud": 0}, "serial.baud"), ({"port": ""}, "serial.port"), ({"hello_timeout": 0}, "serial.hello_timeout"),
])
def test_bad_serial_parameters_are_refused_by_name(values, message):
    good = {"port": "/dev/ttyACM0", "baud": 250000, "reconnect_period": 0.5, "hello_timeout": 2.5,
            "silence_timeout": 0.5}
    with pytest.raises(ValueError, match=message):
        LinkConfig.from_mapping({**good, **values})


def test_clock_maps_firmware_time_with_the_least_delayed_frame():
    clock = FirmwareClock()
    delays_us = [900, 300, 2500, 310, 1200] * 4
    for k, delay in enumerate(delays_us):
        fw = 1_000_000 + 5000 * k
        clock.observe(fw, (fw + 7_000_000 + delay) * 1000)
    # host = fw + 7 s + the smallest delay seen (300 us)
    assert clock.to_host_ns(1_100_000) == (1_100_000 + 7_000_000 + 300) * 1000


def test_clock_stamps_never_run_backwards_when_a_better_frame_arrives():
    clock = FirmwareClock()
    stamps = []
    for k in range(100):  # the first 20 frames 30 ms late (a start-up burst), then 0.3 ms
        fw = 5000 * k
        clock.observe(fw, (fw + (30_000 if k < 20 else 300)) * 1000)
        stamps.append(clock.to_host_ns(fw))
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert stamps[-1] == (5000 * 99 + 300) * 1000  # converged to the least delay


def test_clock_unwraps_micros_overflow():
    clock = FirmwareClock()
    start = 2**32 - 3000
    clock.observe(start, 10_000 * MS)
    clock.observe(2000, 10_005 * MS)  # 5 ms later, after the wrap
    assert clock.to_host_ns(2000) - clock.to_host_ns(start) == 5 * MS
    assert clock.to_host_ns(start + 1000) == clock.to_host_ns(start) + 1 * MS


def test_clock_follows_drift_within_its_window():
    clock = FirmwareClock(window_ns=1000 * MS)
    for k in range(400):  # 2 s at 200 Hz, firmware running 100 ppm slow
        host_ns = k * 5 * MS
        clock.observe(round(k * 5000 * (1 - 1e-4)), host_ns + 200_000)
    estimate = clock.to_host_ns(round(399 * 5000 * (1 - 1e-4)))
    assert abs(estimate - (399 * 5 * MS + 200_000)) < 150_000  # < 0.15 ms after 2 s
