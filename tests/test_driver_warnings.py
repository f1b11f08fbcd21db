"""Repeated warnings are throttled: a storm of firmware FAULT frames gives one log line
per kind and period (with the count held back), while every fault is still counted."""

from __future__ import annotations

from pamplate_driver.protocol import FAULT_LOOP_OVERRUN, FAULT_RX_CRC, Fault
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
