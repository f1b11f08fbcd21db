"""One set of behaviour vectors, two targets: the firmware's binary in simavr and the
Python emulator (pamplate_sim.emulated_arduino) must answer each the same way, so
the emulator the driver is tested against cannot drift from the firmware.

A vector is host traffic (frames, or raw bytes) sent at the start and, optionally,
again every 20 ms throughout, and what the board says about it in the next 300 ms: the fault
codes it reports, HELLOs, its last STATUS settings and valves, and its last SENSOR's
command echo and watchdog flag."""

from __future__ import annotations

import os
import select
import time
import tty
from dataclasses import dataclass

import firmware_board as fb
import pytest
from pamplate_sim.emulated_arduino import EmulatedArduino, default_rig

from pamplate_driver import protocol as p

WINDOW_S, REPEAT_S = 0.3, 0.02
BAD_CRC = bytes.fromhex("031003067016a00f0901010368d900")
UNKNOWN_TYPE = bytes.fromhex("037f01050102b40c00")
STATE_FAULTS = (p.FAULT_RX_CRC, p.FAULT_RX_FRAME, p.FAULT_COMMAND_TIMEOUT)


@dataclass(frozen=True)
class Vector:
    once: tuple = ()
    repeat: tuple = ()  # frames get a new sequence number each time; bytes go as they are
    answer: dict | None = None


VECTORS = {
    "config": Vector((p.Config(50, 200),), answer={"status": (50, 200, 5000, 5000), "faults": ()}),
    "config_clamped": Vector((p.Config(5, 5000),), answer={"status": (20, 1023, 5000, 5000), "faults": ()}),
    "command_clamped": Vector(repeat=(p.Command(12000, 3000, 9),),
                              answer={"status": (100, 100, 10000, 3000), "echo": 9, "timed_out": False}),
    "hello_request": Vector((p.HelloRequest(),), answer={"hellos": 1, "faults": ()}),
    "bad_crc": Vector((BAD_CRC,), answer={"faults": (p.FAULT_RX_CRC,), "hellos": 0}),
    "unknown_type": Vector((UNKNOWN_TYPE,), answer={"faults": (p.FAULT_RX_FRAME,)}),
    "command_then_silence": Vector((p.Command(8000, 2000, 5),),
                                   answer={"faults": (p.FAULT_COMMAND_TIMEOUT,), "status": (100, 100, 5000, 5000),
                                           "echo": 5, "timed_out": True}),
    "duplicated_command": Vector(repeat=(p.encode(p.Command(8000, 2000, 6), 77),),
                                 answer={"faults": (p.FAULT_COMMAND_TIMEOUT,), "echo": 6, "timed_out": True}),
}


def answer(frames: list, keys) -> dict:
    statuses, sensors = fb.of_type(frames, p.Status), fb.of_type(frames, p.Sensor)
    seen = {
        "faults": tuple(sorted({f.code for f in fb.of_type(frames, p.Fault) if f.code in STATE_FAULTS})),
        "hellos": len(fb.of_type(frames, p.Hello)),
        "status": statuses and (statuses[-1].command_timeout_ms, statuses[-1].touch_threshold,
                                statuses[-1].valve_x_mv, statuses[-1].valve_y_mv),
        "echo": sensors and sensors[-1].command_sequence,
        "timed_out": sensors and bool(sensors[-1].flags & p.FLAG_COMMAND_TIMEOUT),
    }
    return {k: seen[k] for k in keys}


def wire(item, sequence: int) -> bytes:
    return item if isinstance(item, bytes) else p.encode(item, sequence)


def run_firmware(vector: Vector) -> list:
    with fb.Board(fb.built()) as board:
        board.until(lambda seen: fb.of_type(seen, p.Sensor), 20_000)
        board.decoder.reset()
        frames, sequence = [], 0
        for item in vector.once:
            board.send(wire(item, sequence))
            sequence += 1
        for _ in range(round(WINDOW_S / REPEAT_S)):
            for item in vector.repeat:
                board.send(wire(item, sequence))
                sequence += 1
            frames += board.frames(REPEAT_S * 1e6)
        return frames


def run_emulator(vector: Vector, link) -> list:
    with EmulatedArduino(link, default_rig(seed=3)) as emulator:
        fd = os.open(emulator.link, os.O_RDWR | os.O_NOCTTY)
        try:
            tty.setraw(fd)
            decoder, frames = p.StreamDecoder(), []

            def read_for(seconds: float) -> None:
                end = time.monotonic() + seconds
                while (left := end - time.monotonic()) > 0:
                    if select.select([fd], [], [], left)[0]:
                        frames.extend(decoder.feed(os.read(fd, 4096)))

            read_for(0.3)  # the boot HELLO and the first cycles
            frames.clear()
            sequence = 0
            for item in vector.once:
                os.write(fd, wire(item, sequence))
                sequence += 1
            for _ in range(round(WINDOW_S / REPEAT_S)):
                for item in vector.repeat:
                    os.write(fd, wire(item, sequence))
                    sequence += 1
                read_for(REPEAT_S)
            return frames
        finally:
            os.close(fd)


@pytest.mark.parametrize("target", ["firmware", "emulator"])
@pytest.mark.parametrize("name", sorted(VECTORS))
def test_both_boards_answer_the_vector_the_same_way(name, target, tmp_path):
    vector = VECTORS[name]
    frames = run_firmware(vector) if target == "firmware" else run_emulator(vector, tmp_path / "tty")
    assert answer(frames, vector.answer) == vector.answer
