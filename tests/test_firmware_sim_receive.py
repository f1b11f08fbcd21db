"""The firmware's receive path attacked on simulated time (issue 12 item 8, issue 14):
bad frames ignored with the next valid command accepted, HELLO whole after a reset in
the middle of a frame, a sustained stream of bad frames neither starving the loop nor
tripping the watchdog, request floods bounded, duplicate commands applied once."""

from __future__ import annotations

import firmware_board as fb
import pytest

from pamplate_driver import protocol as p

NEUTRAL_COMPARE = 4000
LINE_BYTES_PER_S = 25000  # 250000 bit/s, 10 bits a byte


def bad_vectors() -> dict[str, bytes]:
    vectors = {}
    for line in (fb.FIRMWARE / "protocol_vectors.txt").read_text().splitlines():
        if line and not line.startswith("#") and " error=" in line:
            name, wire = line.split()[:2]
            vectors[name] = bytes.fromhex(wire)
    return vectors


BAD = bad_vectors()


@pytest.fixture
def board():
    with fb.Board(fb.built()) as b:
        b.run(3000)
        yield b


def command_and_duty(board, frame: p.Command, repeats: int = 3) -> tuple[float, list]:
    frames = []
    for _ in range(repeats):
        board.send_frame(frame)
        frames += board.frames(5000)
    return board.pwm()["ocr1a"], frames


@pytest.mark.parametrize("name", sorted(BAD))
def test_a_bad_frame_is_ignored_and_the_next_valid_command_applied(board, name):
    assert command_and_duty(board, p.Command(6000, 5000, 1))[0] == 4800
    board.send(BAD[name])
    frames = board.frames(len(BAD[name]) * 40 + 5000)
    assert board.pwm()["ocr1a"] == 4800  # nothing of it reached the valves
    compare, more = command_and_duty(board, p.Command(2000, 5000, 2))
    frames += more
    assert compare == 1600
    faults = {f.code for f in fb.of_type(frames, p.Fault)}
    frames += board.frames(100_000)
    status = fb.of_type(frames, p.Status)[-1]
    if name.startswith("bad_crc"):
        assert status.rx_crc_errors == 1 and status.rx_frame_errors == 0 and p.FAULT_RX_CRC in faults
    else:
        assert status.rx_frame_errors == 1 and status.rx_crc_errors == 0 and p.FAULT_RX_FRAME in faults


@pytest.mark.parametrize("into_frame", [1, 5, 17, 30, 41])
def test_a_reset_in_the_middle_of_a_frame_still_delivers_hello(board, into_frame):
    sent = 0  # bytes of the frame on the line so far
    while sent < into_frame:
        out = board.run(40)
        sent = sent + len(out) if 0 not in out else len(out) - out.rindex(0) - 1
        list(board.decoder.feed(out))
    board.reset()  # the DTR pulse of a host (re)opening the port
    frames = board.until(lambda seen: fb.of_type(seen, p.Hello), 5000, 500)
    assert fb.of_type(frames, p.Hello)[0].reset_cause == 2  # EXTRF


def garbage_with_commands(board, seconds: float, garbage: bytes) -> list:
    """Every 5 ms one valid COMMAND, the rest of the line full of ``garbage``."""
    per_cycle = LINE_BYTES_PER_S // 200
    frames, sequence = [], 0
    for _ in range(int(seconds * 20)):  # 50 ms chunks
        chunk = b""
        for _ in range(10):
            command = p.encode(p.Command(7000, 3000, sequence), sequence)
            sequence += 1
            chunk += command + garbage * ((per_cycle - len(command)) // len(garbage))
        board.send(chunk)
        frames += board.frames(50_000)
    return frames


@pytest.mark.parametrize("name", ["runt_packet", "bad_crc", "oversize"])
def test_a_line_full_of_bad_frames_neither_starves_the_loop_nor_trips_the_watchdog(board, name):
    resets = board.resets
    seconds = 2.0
    frames = garbage_with_commands(board, seconds, BAD[name])
    assert board.resets == resets and not fb.of_type(frames, p.Hello)
    samples = fb.of_type(frames, p.Sensor)
    assert len(samples) >= 0.97 * 200 * seconds
    assert not any(s.flags & p.FLAG_COMMAND_TIMEOUT for s in samples[10:])  # commands keep getting through
    status = fb.of_type(frames, p.Status)[-1]
    # The CPU is short of time on a saturated line (the sensor cycle busy-waits on the
    # ADC and I2C for most of its 3.3 ms): some commands are lost with the garbage.
    assert status.rx_frames >= 0.5 * 200 * seconds
    faults = fb.of_type(frames, p.Fault)
    rx_faults = {code: sum(f.code == code for f in faults) for code in (p.FAULT_RX_CRC, p.FAULT_RX_FRAME)}
    assert 1 <= max(rx_faults.values()) and max(rx_faults.values()) <= seconds * 10 + 1  # one per 100 ms a code
    assert status.rx_crc_errors + status.rx_frame_errors > 50 * seconds  # bad frames are counted
    assert status.loop_overruns == 0


def test_a_flood_of_hello_requests_is_answered_once_a_cycle(board):
    request = p.encode(p.HelloRequest(), 0)
    board.send(request * (LINE_BYTES_PER_S // len(request)))  # a second of nothing else
    frames = board.frames(1_000_000)
    samples = fb.of_type(frames, p.Sensor)
    assert len(samples) >= 190 and board.resets == 1
    assert 100 <= len(fb.of_type(frames, p.Hello)) <= 200  # one answer a cycle, STATUS first
    assert len(fb.of_type(frames, p.Status)) >= 8
    assert board.decoder.counters.errors == 0


def test_a_duplicated_command_frame_does_not_hold_the_valves_past_the_watchdog(board):
    stale = p.encode(p.Command(9000, 1000, 41), 1234)
    board.send(stale)
    board.run(5000)
    assert board.pwm()["ocr1a"] == 7200
    for _ in range(15):  # the same frame again every 20 ms, for 300 ms
        board.send(stale)
        board.run(20_000)
        if board.pwm()["ocr1a"] == NEUTRAL_COMPARE:
            break
    assert board.pwm()["ocr1a"] == NEUTRAL_COMPARE
    assert board.time_us < 3000 + 5000 + 6 * 20_000  # neutral ~100 ms after the one applied frame
    board.send(p.encode(p.Command(9000, 1000, 42), 1235))  # the next frame is a new one
    board.run(5000)
    assert board.pwm()["ocr1a"] == 7200
