"""The driver's output path: a command's age is bounded where it reaches the device.

Attacked through the pure Bridge on a real pty, against the emulated Arduino made to read
slowly (16 bytes per 5 ms cycle, about one command frame) or not at all (``deaf``), with
commands offered far faster than the device takes them. The unit tests pin the policy
of output.py (newest wins, expiry at the write, the in-flight bound, the stale neutral).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time

import pytest
from pamplate_driver.bridge import Bridge
from pamplate_driver.calibration import ImuCalibration, TouchscreenCalibration
from pamplate_driver.commands import NEUTRAL_MV, CommandConfig
from pamplate_driver.output import MAX_IN_FLIGHT, OutputPath
from pamplate_driver.protocol import Command
from pamplate_sim.emulated_arduino import EmulatedArduino, default_rig
from ros_processes import DEVICE_PRIORITY
from test_emulated_arduino import driver_parameters, link_config, wait_until

MAX_AGE = 0.1  # [s] commands.max_age
MS = 1_000_000


def command(sequence: int, mv: int = 6000) -> Command:
    return Command(mv, mv, sequence)


# Policy ---------------------------------------------------------------------------------

def test_newest_command_wins_and_an_expired_one_is_not_written():
    path = OutputPath(100 * MS)
    path.offer(command(1), 0)
    path.offer(command(2), 1 * MS)
    assert path.take(2 * MS) == (command(2), 1 * MS) and path.counters.superseded == 1
    path.offer(command(3), 3 * MS)
    assert path.take(104 * MS) is None and path.counters.expired == 1


def test_no_more_than_max_in_flight_unechoed_then_one_neutral_behind_them():
    path = OutputPath(100 * MS)
    for k in range(1, MAX_IN_FLIGHT + 1):
        path.offer(command(k), k * MS)
        frame, stamp = path.take(k * MS)
        path.written(frame, stamp, k * MS)
    path.offer(command(99), 10 * MS)
    assert path.take(10 * MS) is None and path.counters.held == 1
    frame, stamp = path.take(101 * MS)  # the oldest unechoed reached max_age: a neutral follows it
    assert (frame.valve_x_mv, frame.valve_y_mv) == (NEUTRAL_MV, NEUTRAL_MV)
    path.written(frame, stamp, 101 * MS)
    assert path.take(102 * MS) is None and path.counters.stale_neutral == 1  # once per stall
    path.echoed(frame.command_sequence, 110 * MS)  # the device reads again: all confirmed
    path.offer(command(100), 111 * MS)
    assert path.take(111 * MS) == (command(100), 111 * MS)


def test_an_echo_received_before_a_frame_was_written_confirms_nothing():
    path = OutputPath(100 * MS)
    for k in range(1, MAX_IN_FLIGHT + 1):
        path.offer(command(k), k * MS)
        path.written(*path.take(k * MS), k * MS)
    frame, stamp = path.take(101 * MS)  # the stale neutral: sequence 0
    path.written(frame, stamp, 101 * MS)
    path.echoed(0, 100 * MS)  # a device that applied nothing yet echoes 0 too
    assert path.counters.last_echo_ns == 0
    path.offer(command(99), 102 * MS)
    assert path.take(102 * MS) is None  # still MAX_IN_FLIGHT unconfirmed
    path.echoed(0, 105 * MS)
    assert path.counters.last_echo_ns == 4 * MS and path.take(105 * MS) == (command(99), 102 * MS)


def test_an_echo_confirms_that_command_and_every_one_before_it():
    path = OutputPath(100 * MS)
    for k in (1, 2, 3):
        path.offer(command(k), 0)
        path.written(*path.take(0), 1 * MS)
    path.echoed(2, 6 * MS)
    assert path.counters.last_echo_ns == 5 * MS
    path.offer(command(4), 7 * MS)
    assert path.take(7 * MS) is not None


# Through a pty --------------------------------------------------------------------------

def make_bridge(board: EmulatedArduino, clock=time.monotonic_ns) -> Bridge:
    parameters = driver_parameters()
    return Bridge(link_config(board.link), CommandConfig(0.05, 0.1, MAX_AGE),
                  TouchscreenCalibration.from_mapping(parameters["touchscreen"]),
                  ImuCalibration.from_mapping(parameters["imu"]), (0.0, 10.0), clock,
                  lambda sample: None, lambda sample: None, lambda level, text: None)


def burst(bridge: Bridge, seconds: float, period: float, stamps: dict[int, int]) -> list[float]:
    """Commands every ``period`` for ``seconds``; the duration of each call [s]."""
    calls = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        sequence = len(stamps) + 1
        stamps[sequence] = time.monotonic_ns()
        began = time.perf_counter()
        bridge.command(6.0 + (sequence % 10) * 0.1, 5.5, sequence, stamps[sequence])
        calls.append(time.perf_counter() - began)
        if period:
            time.sleep(period)
    return calls


def ages(board: EmulatedArduino, stamps: dict[int, int]) -> list[float]:
    """Age [s] of each of our commands when the device read it."""
    return [r.time - stamps[r.sequence] * 1e-9 for r in board.received if r.sequence in stamps]


@pytest.fixture
def board(tmp_path, request):
    yield from connected_board(tmp_path, getattr(request, "param", None))


def connected_board(tmp_path, read_per_cycle=None, clock=time.monotonic_ns):
    rig = default_rig(seed=2)
    rig.place_ball(0.0, 0.0, hold=True)
    with EmulatedArduino(tmp_path / "ttyEMU", rig, read_per_cycle=read_per_cycle,
                         priority=DEVICE_PRIORITY) as emulated:
        bridge = make_bridge(emulated, clock)
        bridge.start()
        try:
            assert wait_until(lambda: bridge.link.hello is not None and bridge.sensor_frames > 20, 10.0)
            yield emulated, bridge
        finally:
            bridge.close()


@pytest.mark.parametrize("board", [16], indirect=True)
def test_a_slow_reader_never_gets_a_command_older_than_max_age(board):
    arduino, bridge = board
    stamps: dict[int, int] = {}
    burst(bridge, 2.0, 0.001, stamps)  # ~1000 commands/s, 15 kB/s into a 3.2 kB/s receive path
    time.sleep(0.3)
    delivered = ages(arduino, stamps)
    assert len(delivered) > 100  # the path still carries what the device can take
    counters = bridge.link.output.counters
    # Never written older than max_age. Judged at the write, not by when the emulated device,
    # a thread of this process, got round to reading it: a clean CI run saw one read 0.163 s
    # after its stamp (median a few ms), the emulator late, not the driver.
    assert counters.max_age_ns <= MAX_AGE * 1e9, f"oldest written {counters.max_age_ns * 1e-9:.3f} s"
    assert sorted(delivered)[len(delivered) // 2] <= MAX_AGE / 2
    assert counters.superseded > 0 and bridge.link.commands_written < 0.8 * len(stamps)  # newest won, none queued
    print(f"\nslow reader: {len(stamps)} offered, {len(delivered)} delivered, oldest {max(delivered) * 1e3:.1f} ms, "
          f"superseded {counters.superseded}, expired {counters.expired}")


def test_a_device_that_stops_reading_gets_a_bounded_few_and_then_neutral(board):
    arduino, bridge = board
    stamps: dict[int, int] = {}
    burst(bridge, 0.3, 0.005, stamps)
    arduino.deaf(1.0)
    deaf_until = time.monotonic() + 1.0
    calls = burst(bridge, 1.5, 0.001, stamps)  # the stall, and 0.5 s after it
    time.sleep(0.3)
    received = [r for r in arduino.received if r.time >= arduino.received[0].time]
    # Stale from the stall: offered before it ended and read more than max_age later. One
    # offered after it and read late is the emulated device's lateness (a thread of this
    # process; beside two CPU hogs one was read 0.20 s after its stamp): the driver's part,
    # never writing a command older than max_age, is judged at the write.
    stale = [r for r in received if r.sequence in stamps and stamps[r.sequence] * 1e-9 < deaf_until
             and r.time - stamps[r.sequence] * 1e-9 > MAX_AGE]
    assert 0 < len(stale) <= MAX_IN_FLIGHT, [r.time - stamps[r.sequence] * 1e-9 for r in stale]
    assert bridge.link.output.counters.max_age_ns <= MAX_AGE * 1e9
    # What was stale came in one read, and that read ended in a neutral: the valves followed it for no cycle.
    reads = {r.read for r in stale}
    assert len(reads) == 1
    last_of_read = [r for r in received if r.read in reads][-1]
    assert (last_of_read.valve_x, last_of_read.valve_y) == (5.0, 5.0)
    assert bridge.link.output.counters.stale_neutral >= 1
    assert max(calls) < 0.02, f"a command call took {max(calls) * 1e3:.1f} ms"  # never waits for the port


def test_diagnostics_report_the_output_ages_and_drops(board):
    arduino, bridge = board
    stamps: dict[int, int] = {}
    burst(bridge, 0.5, 0.001, stamps)
    values = dict(bridge.diagnostics().values)
    assert int(values["commands superseded before write"]) > 0
    last, oldest = (float(v) for v in values["command age at write [ms] (last / max)"].split(" / "))
    assert 0 <= last <= oldest <= MAX_AGE * 1e3
    assert float(values["command echo after write [ms] (last / max)"].split(" / ")[0]) > 0


def test_a_slow_writer_never_sees_an_echo_before_its_write(tmp_path):
    """A writer preempted around its write must not see the echo "before" the write (a CI run
    beside two CPU hogs reported -0.0 ms): here its every clock reading takes 50 ms, so the
    stale neutral (sequence 0) is written while the device still echoes 0 from its start."""

    def slow_for_the_writer() -> int:
        if threading.current_thread().name == "serial-writer":
            time.sleep(0.05)
        return time.monotonic_ns()

    for _, bridge in connected_board(tmp_path, clock=slow_for_the_writer):
        burst(bridge, 0.5, 0.01, {})
        time.sleep(0.2)
        counters = bridge.link.output.counters
        assert bridge.link.commands_written > 3 and counters.last_echo_ns > 0, counters


def test_a_command_call_never_waits_for_a_full_port(board):
    arduino, bridge = board
    arduino.deaf(3.0)
    other = os.open(arduino.slave_name, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY)  # root opens past TIOCEXCL
    try:
        with contextlib.suppress(BlockingIOError):
            for _ in range(1000):
                os.write(other, b"\x01" * 1024)  # the pty's OS buffer full: any write to it would wait
    finally:
        os.close(other)
    calls = sorted(burst(bridge, 1.0, 0.002, {}))
    # Percentiles, not the maximum: on a loaded machine any Python call is preempted now and then.
    median, p90 = calls[len(calls) // 2], calls[int(0.9 * len(calls))]
    assert p90 < 0.005, f"command calls: median {median * 1e3:.2f} ms, p90 {p90 * 1e3:.2f} ms"
