"""The driver node, started like ``ros2 run``, against the firmware's binary in simavr
on a pty (real time): it connects, publishes touchscreen, imu and /diagnostics,
its commands reach the PWM pins, and a board reset and a pulled cable are recovered."""

from __future__ import annotations

import time

import firmware_board as fb
import pytest
from pamplate_runtime.stamps import to_seconds
from ros_processes import next_domain, stop, wait_for
from test_driver_pty import Probe, start_driver, status_and_values


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("firmware_driver")
    with open(tmp / "board.log", "w") as board_log:
        board = fb.PtyBoard(fb.built(), tmp / "ttyMEGA", stderr=board_log)
    board.touch(0.75, 0.25, 400)
    board.mpu((0, 0, 16384), (0, 0, 0))
    domain = next_domain()
    probe = Probe(domain)
    log = tmp / "driver.log"
    driver = start_driver(board.link, domain, log)
    try:
        assert wait_for(lambda: len(probe.touch) > 20, timeout=60, spin=probe.spin_for), log.read_text()
        yield board, probe, log
    finally:
        code = stop(driver)
        probe.close()
        board.close()
    assert code == 0, log.read_text()


def diagnostics_after(probe, seconds=1.2):
    """(status, values) of the first /diagnostics the driver stamped ``seconds`` or more from
    now: what it says once it had that long, however late a busy machine delivers it (a
    probe spinning 1.2 s of wall time got none at all beside two CPU hogs)."""
    since = time.time() + seconds

    def fresh():
        return next((m for _, m in probe.diagnostics if to_seconds(m.header.stamp) >= since), None)

    assert wait_for(lambda: fresh() is not None, timeout=60, spin=probe.spin_for), "no /diagnostics"
    return status_and_values(fresh())


def test_the_driver_connects_and_publishes_the_firmware_s_samples(rig):
    board, probe, log = rig
    probe.touch.clear()
    probe.imu.clear()
    probe.spin_for(2.0)
    # The board runs in real time on a machine shared with other real-time processes
    # (10 Hz of wall-clock rate seen at a load average of 26 on 2 cores): the stream's
    # wall-clock rate depends on the load; its rate on the firmware's own clock does not.
    assert 10 <= len(probe.touch) <= 2.0 * 210 and 10 <= len(probe.imu) <= 2.0 * 210, log.read_text()
    touch = [m for _, m in probe.touch]
    assert all(m.touching for m in touch)
    assert touch[-1].x > 0.05 and touch[-1].y < -0.03  # xf 0.75, yf 0.25: +x, -y on the plate
    assert sum(m.linear_acceleration.z for _, m in probe.imu) / len(probe.imu) == pytest.approx(9.80665, abs=0.01)
    _, before = diagnostics_after(probe)
    _, values = diagnostics_after(probe, 2.2)
    assert values["firmware"] == "pamplate-mega 1.0.0" and values["protocol version"] == "1"
    assert values["expected rate [Hz]"] == "200.0"  # the period the firmware's HELLO announced
    # SENSOR frames received per second of their firmware stamps: 200 Hz kept, none lost
    assert float(values["sensor rate on the firmware clock [Hz]"]) == pytest.approx(200.0, abs=0.5)
    for counter in ("crc errors", "framing errors", "dropped frames"):  # the port open may cut a frame; later none
        assert values[counter] == before[counter]
    board.touch(0.25, 0.75, 400)
    probe.touch.clear()
    probe.spin_for(0.2)
    assert probe.touch[-1][1].x < -0.05 and probe.touch[-1][1].y > 0.03


def pwm_while_commanding(board, probe, valve_x: float, valve_y: float, expected: tuple[int, int]) -> set:
    """The (OCR1A, OCR1B) pairs seen while commanding, until ``expected`` is among them: the
    registers are compared while the commands flow (a loaded host's 50 ms watchdog may cut in
    between), for up to 2 s (a loaded link may take that long)."""
    seen = set()
    for _ in range(20):
        probe.command_for(0.1, valve_x, valve_y)
        pwm = board.pwm()
        seen.add((pwm["ocr1a"], pwm["ocr1b"]))
        if expected in seen:
            break
    return seen


def test_commands_reach_the_valve_pwm(rig):
    board, probe, log = rig
    seen = pwm_while_commanding(board, probe, 7.0, 2.5, (5600, 2000))
    assert (5600, 2000) in seen, seen  # 7 V and 2.5 V of 10 V on 8000 steps (duty: test_firmware_sim.py)
    probe.spin_for(0.3)  # no commands: host neutral after 50 ms, the firmware's own after 100 ms
    assert board.pwm()["ocr1a"] == 4000


def test_a_board_reset_and_a_pulled_cable_are_recovered(rig):
    board, probe, log = rig
    _, before = diagnostics_after(probe)
    board.reset()
    probe.spin_for(0.5)
    probe.touch.clear()
    assert wait_for(lambda: len(probe.touch) > 20, timeout=10, spin=probe.spin_for), log.read_text()
    _, values = diagnostics_after(probe)
    assert int(values["device resets"]) == int(before["device resets"]) + 1
    unplugged = time.time()
    board.unplug_usb(1.0)
    # Judged by the driver's stamps, not by when a busy probe gets them: silent while unplugged,
    # then samples again.
    probe.touch.clear()

    def resumed() -> bool:
        return sum(to_seconds(m.header.stamp) > unplugged + 1.0 for _, m in probe.touch) > 20

    assert wait_for(resumed, timeout=15, spin=probe.spin_for), log.read_text()
    assert not [m for _, m in probe.touch if unplugged + 0.3 <= to_seconds(m.header.stamp) <= unplugged + 0.8]
    _, values = diagnostics_after(probe)
    assert int(values["reconnects"]) > int(before["reconnects"])
    assert (4800, 4800) in pwm_while_commanding(board, probe, 6.0, 6.0, (4800, 4800))

