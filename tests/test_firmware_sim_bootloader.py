"""The firmware behind the Mega's stock bootloader (arduino-core-avr's stk500v2), in
simavr on simulated time: boot time, and a reset cause that survives the bootloader
clearing MCUSR (docs/protocol.md, HELLO; docs/firmware.md)."""

from __future__ import annotations

import firmware_board as fb
import pytest
from pamplate_driver.parameter_ranges import DRIVER

from pamplate_driver import protocol as p

FROM_MARKER, PORF, WDRF = 0x80, 0x01, 0x08
BOOT_US = 835_000  # the bootloader's wait for an upload, then the firmware's HELLO


@pytest.fixture
def board():
    with fb.Board(fb.built(), bootloader=True) as b:
        yield b


def hello_after(board, limit_us: float = 3_000_000) -> tuple[float, p.Hello]:
    start = board.time_us
    frames = board.until(lambda seen: fb.of_type(seen, p.Hello), limit_us, 1000)
    return board.time_us - start, fb.of_type(frames, p.Hello)[0]


def test_power_on_hello_after_the_bootloader_with_the_cause_inferred(board):
    elapsed, hello = hello_after(board)
    assert BOOT_US - 5000 < elapsed < BOOT_US + 5000
    assert hello.reset_cause == FROM_MARKER | PORF  # RAM noise: a power-on


def test_a_port_open_reset_restarts_through_the_bootloader_as_a_warm_reset(board):
    hello_after(board)
    board.run(50_000)
    board.reset()
    elapsed, hello = hello_after(board)
    assert BOOT_US - 5000 < elapsed < BOOT_US + 5000
    assert hello.reset_cause == FROM_MARKER  # RAM kept, no watchdog marker: external (or unknown)


def test_the_driver_cannot_be_set_to_ask_for_hello_within_the_bootloader_s_wait(board):
    # A HELLO_REQUEST written while the bootloader waits holds the board in it
    # (below): the driver's shortest hello_timeout must outlast the wait after a port open.
    hello_after(board)
    board.run(50_000)
    board.reset()
    elapsed, _ = hello_after(board)
    assert DRIVER["serial.hello_timeout"].low > elapsed * 1e-6 + 0.1  # [s] 0.1 s to spare for the USB and the host


@pytest.mark.parametrize("interrupts, cause", [(True, FROM_MARKER | WDRF), (False, FROM_MARKER)])
def test_a_watchdog_reset_comes_back_through_the_bootloader_with_its_cause(board, interrupts, cause):
    hello_after(board)
    board.send_frame(p.Command(9000, 1000, 1))
    board.run(20_000)
    board.hang(interrupts)
    elapsed, hello = hello_after(board)
    # the reset at the second time-out (256 ms), the bootloader's jump to the
    # firmware misses (EIND) and restarts it from erased flash, then its full wait
    assert 256_000 + BOOT_US < elapsed < 256_000 + BOOT_US + 10_000
    assert hello.reset_cause == cause
    resets = board.resets
    frames = board.frames(1_000_000)
    assert board.resets == resets and len(fb.of_type(frames, p.Sensor)) >= 199  # no reset loop
    pwm = board.pwm()
    assert pwm["ocr1a"] == pwm["ocr1b"] == 4000


def test_host_bytes_during_the_bootloader_s_wait_hold_the_firmware_off(board):
    # Any byte in the wait makes stk500v2 expect an upload: a host that keeps writing
    # (commands at 200 Hz after a reset it missed) keeps the board in the bootloader,
    # valve pins floating. The driver writes nothing before HELLO and reopens the port
    # (a fresh reset) after serial.silence_timeout (docs/driver.md).
    hello_after(board)
    board.hang(True)
    frames = []
    for sequence in range(600):  # 3 s of commands at 200 Hz
        board.send_frame(p.Command(6000, 5000, sequence))
        frames += board.frames(5000)
    assert not fb.of_type(frames, p.Hello) and int(board.pwm()["ddrb"]) & 0x60 == 0  # PB5, PB6: inputs
    board.reset()  # the driver's reopen, then silence until HELLO
    elapsed, hello = hello_after(board)
    assert elapsed < BOOT_US + 5000
