"""Repeated warnings are throttled: a storm of firmware FAULT frames gives one log line
per kind and period (with the count held back), while every fault is still counted."""

from __future__ import annotations

import time

from pamplate_driver.link import LinkState
from pamplate_driver.protocol import FAULT_LOOP_OVERRUN, FAULT_RX_CRC, FLAG_IMU_VALID, Fault, Sensor
from pamplate_driver.throttle import Throttle
from test_driver_restart import make_bridge


def test_throttle_says_once_per_period_and_how_many_it_held_back():
    now = [0]
    throttle = Throttle(1.0, clock_ns=lambda: now[0])
    assert throttle("a", "x") == "x"
    assert throttle("a", "x") is None and throttle("b", "y") == "y"  # per key
    now[0] = 1_000_000_000
    assert throttle("a", "x") == "x (1 more since the last message)"


def test_a_fault_storm_is_logged_once_per_kind_and_counted_in_full(tmp_path):
    logged = []
    bridge = make_bridge(tmp_path / "nothing", [])
    bridge._log = lambda level, text: logged.append(text)
    for k in range(200):  # the link's frame callback, as its reader thread calls it
        bridge._on_frame(k, Fault(FAULT_LOOP_OVERRUN, 6000), 0)
        bridge._on_frame(k, Fault(FAULT_RX_CRC, k), 0)
    assert len(logged) == 2, logged
    assert bridge.faults == {"loop_overrun": 200, "rx_crc": 200}
    assert "loop_overrun: 200" in dict(bridge.diagnostics().values)["firmware faults"]


def test_a_gyro_at_its_register_limit_is_counted_warned_of_and_still_published(tmp_path):
    """The plate turning faster than the MPU6050's +-250 deg/s reads as the register's limit
    (32767 or -32768 LSB): the sample is published (the rate is at least that), counted, logged
    once per period, and the diagnostics warn while it goes on."""
    logged, published = [], []
    bridge = make_bridge(tmp_path / "nothing", [])
    bridge._log = lambda level, text: logged.append((level, text))
    bridge._imu = published.append
    bridge.link.state = LinkState.CONNECTED  # the report's level as on a working link

    def feed(cycles, gyro):
        for k in cycles:
            us = 1_000_000 + 5000 * k
            bridge._on_frame(k, Sensor(us, us + 1000, us + 1000, 500, 500, 0, FLAG_IMU_VALID, *gyro, 0, 0, 16384, 0),
                             time.monotonic_ns())

    feed(range(10), (100, -32767, 0))  # one LSB inside the range: not clipped
    report = bridge.diagnostics()
    assert report.level == 0 and dict(report.values)["gyro readings at full scale"] == "0" and not logged
    feed(range(10, 20), (100, -32768, 0))
    feed(range(20, 25), (32767, 0, 0))
    report = bridge.diagnostics()
    assert report.level == 1 and "full scale on 15 samples" in report.message
    assert dict(report.values)["gyro readings at full scale"] == "15"
    assert [level for level, text in logged if "full scale" in text] == [1]  # throttled: once
    assert len(published) == 25
    feed(range(25, 35), (100, 0, 0))
    assert bridge.diagnostics().level == 0  # nothing clipped since the last report
