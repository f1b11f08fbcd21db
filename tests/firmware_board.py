"""The firmware's real binary on the simulated rig (firmware/simavr, docs/firmware.md).

``build(out)`` compiles the firmware and the simavr harness; ``Board`` runs the ELF in
lock-step: simulated time advances only in ``run(us)``, which returns what the firmware
sent on UART0 meanwhile, so the tests do not depend on the machine's load. The
resistive touchscreen, the MPU6050 and the valve PWM pins are parts of the harness.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from pamplate_driver import protocol as p

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
BOOTLOADER = Path("/usr/share/arduino/hardware/arduino/avr/bootloaders/stk500v2/stk500boot_v2_mega2560.hex")
VCC_MV = 5000.0
PWM_STEPS = 8000  # Timer1 TOP + 1


@dataclass(frozen=True)
class Build:
    elf: Path
    harness: Path


def build(out: Path) -> Build:
    """The firmware ELF and the harness executable, made into ``out`` (incremental)."""
    for directory in (FIRMWARE, FIRMWARE / "simavr"):
        result = subprocess.run(["make", "-C", str(directory), f"BUILD={out}", "-j2"],
                                capture_output=True, text=True, timeout=600)
        if result.returncode != 0:
            raise RuntimeError(result.stdout[-3000:] + result.stderr[-3000:])
    return Build(out / "pamplate_firmware.elf", out / "pamplate_board")


@functools.cache
def built() -> Build:
    """One build per test process, removed at exit."""
    out = Path(tempfile.mkdtemp(prefix="pamplate-firmware-"))
    atexit.register(shutil.rmtree, out, True)
    return build(out)


@dataclass(frozen=True)
class Conversion:
    """One ADC conversion the firmware started, as the harness answered it."""

    time_us: float
    channel: int  # ADC0..3 = X+, X-, Y+, Y-
    config: int  # DDRF bits 0-3 | PORTF bits 0-3 << 4 at that moment
    settled_us: float  # since the plate drive last changed
    mv: int


class Board:
    """One simulated board in lock-step; ``frames()`` decodes what it sent."""

    MODE = ("--lockstep",)

    def __init__(self, built: Build, bootloader: bool = False, imu: bool = True, mode: tuple[str, ...] = MODE,
                 stderr=None) -> None:
        args = [str(built.harness), str(built.elf), *mode]
        if bootloader:
            args += ["--bootloader", str(BOOTLOADER)]
        if not imu:
            args.append("--no-imu")
        self._process = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr,
                                         text=True, bufsize=1)
        self.time_us = 0.0
        self.resets = 0
        self.decoder = p.StreamDecoder()
        self._sequence = 0

    def __enter__(self) -> Board:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._process.poll() is None:
            self._process.stdin.close()
            self._process.wait(timeout=10)

    @property
    def pid(self) -> int:
        return self._process.pid

    def _ask(self, line: str) -> dict[str, str]:
        return self.ask_many([line])[0]

    def ask_many(self, lines: list[str]) -> list[dict[str, str]]:
        """Commands written at once (one round trip to the harness); their answers in order."""
        self._process.stdin.write("".join(line + "\n" for line in lines))
        answers = []
        for line in lines:
            reply = self._process.stdout.readline().split()
            if not reply or reply[0] != "ok":
                raise RuntimeError(f"harness: {line!r} -> {' '.join(reply) or 'no answer (exited?)'}")
            answers.append(dict(word.split("=", 1) for word in reply[1:] if "=" in word) | {"_": " ".join(reply[1:])})
        return answers

    def run(self, us: float) -> bytes:
        """Advance simulated time by ``us``; the bytes the firmware sent meanwhile."""
        return self.ran(self._ask(f"run {us}"))

    def ran(self, reply: dict[str, str]) -> bytes:
        """The answer to a ``run`` command: time and resets noted, the bytes sent meanwhile."""
        self.time_us = float(reply["t_us"])
        self.resets = int(reply["resets"])
        self.first_byte_us = float(reply["first_us"])
        return b"" if reply["out"] == "-" else bytes.fromhex(reply["out"])

    def frames(self, us: float) -> list[tuple[int, p.Frame]]:
        """Run ``us`` and decode what came out (the decoder keeps partial frames)."""
        return list(self.decoder.feed(self.run(us)))

    def send(self, data: bytes) -> None:
        """Bytes onto the host-to-board line, one byte time (40 us) apart."""
        self._ask(f"send {data.hex()}")

    def until(self, condition, limit_us: float, step_us: float = 1000.0) -> list[tuple[int, p.Frame]]:
        """Run in steps until ``condition(frames so far)`` holds; the frames, or AssertionError."""
        seen: list[tuple[int, p.Frame]] = []
        end = self.time_us + limit_us
        while self.time_us < end:
            seen += self.frames(step_us)
            if condition(seen):
                return seen
        raise AssertionError(f"not within {limit_us / 1000:.0f} ms: {condition.__doc__ or condition}")

    def send_frame(self, frame: p.Frame, sequence: int | None = None) -> None:
        if sequence is None:
            sequence, self._sequence = self._sequence, self._sequence + 1
        self.send(p.encode(frame, sequence))

    def touch(self, xf: float, yf: float, contact_ohm: float = 500.0) -> None:
        """Ball at fractions (xf from X- to X+, yf from Y- to Y+); contact_ohm <= 0 lifts it."""
        self._ask(f"touch {xf} {yf} {contact_ohm}")

    def lift(self) -> None:
        self.touch(0.5, 0.5, -1)

    def mpu(self, accel: tuple[int, int, int], gyro: tuple[int, int, int]) -> None:
        """Raw register values the MPU6050 returns once the firmware has woken it."""
        self._ask(f"mpu {' '.join(str(v) for v in (*accel, *gyro))}")

    def imu(self) -> dict[str, int]:
        return {k: int(v) for k, v in self._ask("imu").items() if k != "_"}

    def plug_imu(self, present: bool) -> None:
        self._ask("plug" if present else "unplug")

    def pwm(self) -> dict[str, float]:
        """Compare registers now, and each pin's measured duty since the last call."""
        return {k: float(v) for k, v in self._ask("pwm").items() if k != "_"}

    def conversions(self) -> list[Conversion]:
        log = self._ask("adc")["log"]
        if log == "-":
            return []
        return [Conversion(float(t), int(c), int(g), float(s), int(mv))
                for t, c, g, s, mv in (entry.split(":") for entry in log.split(","))]

    def peek(self, address: int) -> int:
        return int(self._ask(f"peek {address}")["_"])

    def reset(self) -> None:
        """External reset: the DTR pulse of a port open."""
        self._ask("reset")

    def power_cycle(self) -> None:
        self._ask("power")

    def hang(self, interrupts: bool = False) -> None:
        """Stick the CPU in a loop (a firmware hang), interrupts off or left on."""
        self._ask(f"hang {int(interrupts)}")


def expected_counts(mv: float) -> int:
    """The ATmega2560's 10-bit conversion of ``mv`` against AVCC = 5 V."""
    return min(1023, int(mv * 1024 / VCC_MV))


def of_type(frames: list[tuple[int, p.Frame]], kind: type) -> list:
    return [frame for _, frame in frames if isinstance(frame, kind)]


class PtyBoard(Board):
    """The board in real time with UART0 on a pty at ``link`` (opening it resets the
    board, as DTR does); the same commands as ``Board`` but ``run``/``frames``."""

    def __init__(self, built: Build, link: Path, priority: int = 40, **kwargs) -> None:
        super().__init__(built, mode=("--pty", str(link)), **kwargs)
        self.link = link
        # A board has its own CPU: below the driver's SCHED_FIFO 50, above everything
        # else, so a loaded machine slows the host, not the simulated board (when the
        # user may: root or an rtprio limit, as for the driver, docs/control.md).
        with contextlib.suppress(PermissionError):
            os.sched_setscheduler(self.pid, os.SCHED_FIFO, os.sched_param(priority))
        deadline = time.monotonic() + 10
        while not link.exists():
            if time.monotonic() > deadline or self._process.poll() is not None:
                raise RuntimeError(f"harness: no pty at {link}")
            time.sleep(0.01)

    def unplug_usb(self, seconds: float) -> None:
        """The cable pulled: the port disappears and the board loses power for ``seconds``."""
        self._ask(f"unplug-usb {seconds}")
