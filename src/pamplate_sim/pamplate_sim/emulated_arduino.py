"""An emulated Arduino on a pseudo-terminal: the firmware's protocol, fed by the plant model.

``EmulatedArduino(link)`` creates a pty pair and points the symlink ``link`` at its
slave side; the driver opens ``link`` as if it were /dev/ttyACM0. Like the Mega, the
emulated board restarts (and says HELLO) when the port is opened, then streams a
sensor frame every 5 ms taken from ``pamplate_sim`` (BatchPlant + the touchscreen and
IMU models of config/simulator.yaml), drives the plant's valves with the commands it
receives, and falls back to neutral after its command timeout. Faults can be injected:
garbage bytes, corrupt CRCs, truncated frames, silence, a reboot, a receive path that
stops reading (``deaf``) or reads slowly (``read_per_cycle``), and a vanished port
(the pty is closed and the symlink removed, then recreated at the same path).

Also the ``emulated_arduino`` command (``--help``): it runs in the background without a
terminal, takes faults from its terminal (when in the foreground) or ``--faults FIFO``,
and removes its symlink on SIGTERM, SIGINT and SIGHUP.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import sys
import threading
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from cobs import cobs
from pamplate_driver.commands import NEUTRAL_MV

from pamplate_driver import protocol as p
from pamplate_sim.batch import BatchPlant
from pamplate_sim.plant import STATE_SIZE, PlantParams, load_plant_params
from pamplate_sim.sensors import ImuConfig, ImuModel, TouchscreenConfig, TouchscreenModel, load_sensor_configs

FIRMWARE_NAME = b"pamplate-emu"
FIRMWARE_VERSION = (1, 0, 0)
SENSOR_PERIOD_US = 5000
STATUS_PERIOD_US = 100_000
X_TO_Y_US = 1000  # the IMU is read at the Y sample's time too (one integration step less per cycle)
RESET_EXTERNAL = 2


@dataclass(frozen=True)
class ReceivedCommand:
    time: float  # time.monotonic() at reception
    valve_x: float  # [V at the valve]
    valve_y: float
    sequence: int
    read: int  # which read from the port brought it: commands of one read are applied together


class Rig:
    """The plant and its sensors, one sensor cycle at a time (raw firmware units out)."""

    def __init__(self, params: PlantParams, touch: TouchscreenConfig, imu: ImuConfig, seed: int | None) -> None:
        self.params = params
        rng = np.random.default_rng(seed)
        self.plant = BatchPlant(params, np.zeros((1, STATE_SIZE)))
        self.touch = TouchscreenModel(touch, params, rng)
        self.imu = ImuModel(imu, params, rng)
        self._gyro_lsb = imu.gyro_lsb_per_dps * 180.0 / math.pi
        self._accel_lsb = imu.accel_lsb_per_g / 9.80665
        self.held: np.ndarray | None = None

    def place_ball(self, x: float, y: float, hold: bool = False) -> None:
        """Ball at rest at (x, y) [m] on the level plate, muscles balanced.

        ``hold``: a hand keeps ball and plate there (as when calibrating) until the next
        place_ball; otherwise the plant takes over (an off-centre ball tips the plate)."""
        state = np.zeros((1, STATE_SIZE))
        state[0, 0], state[0, 2] = x, y
        self.plant.set_state(state)
        self.held = state if hold else None
        self.imu.reset()

    def cycle(self, valves: np.ndarray, period: float) -> tuple[int, int, int, list[int], list[int]]:
        """Read X, 1 ms later Y, the pressure and the IMU; the plant runs for ``period``."""
        reading = self.read(valves, period)
        if self.held is None:
            self.plant.advance(valves, period - X_TO_Y_US * 1e-6)
        return reading

    def read(self, valves: np.ndarray, period: float) -> tuple[int, int, int, list[int], list[int]]:
        """The first 1 ms of :meth:`cycle`: X, Y 1 ms later (the plant runs to it), the pressure and
        the IMU (its filter stepped by ``period``); the caller advances the plant for the rest."""
        if self.held is not None:  # nothing moves
            reading = self.touch.sample(self.held, self.held)
            imu = self.imu.sample(self.held, np.zeros_like(self.held), period)
        else:
            at_x = self.plant.state.copy()
            self.plant.advance(valves, X_TO_Y_US * 1e-6)
            reading = self.touch.sample(at_x, self.plant.state)
            imu = self.imu.sample(self.plant.state, self.plant.state_derivative(valves), period)
        gyro = [int(v) for v in np.clip(np.rint(imu.gyro[0] * self._gyro_lsb), -32768, 32767)]
        accel = [int(v) for v in np.clip(np.rint(imu.accel[0] * self._accel_lsb), -32768, 32767)]
        return int(reading.x_raw[0]), int(reading.y_raw[0]), int(reading.pressure_raw[0]), gyro, accel


class EmulatedArduino:
    def __init__(self, link: str | Path, rig: Rig, boot_delay: float = 0.05, micros_start: int = 0,
                 default_touch_threshold: int = 100, reset_on_open: bool = True,
                 read_per_cycle: int | None = None, priority: int = 0) -> None:
        """``reset_on_open=False`` is a board whose auto-reset is disabled: already running, no HELLO
        when the port opens (the driver has to ask for one). ``read_per_cycle``: read at most this
        many bytes per sensor cycle (a slow receive path), None: all there is. ``priority`` > 0:
        the emulator's thread runs SCHED_FIFO at it, as a board has a CPU of its own (a starved
        emulator falls silent, and the driver rightly reconnects); 0: normal scheduling."""
        self.link = Path(link)
        self.reset_on_open = reset_on_open
        self.rig = rig
        self.boot_delay = boot_delay
        self.micros_start = micros_start
        self.default_touch_threshold = default_touch_threshold
        self.received: list[ReceivedCommand] = []
        self.read_per_cycle = read_per_cycle
        self.priority = priority
        self._read_budget = read_per_cycle
        self._reads = 0
        self._deaf_until = 0.0
        self.decoder = p.StreamDecoder()
        self.hellos_sent = 0
        self._lock = threading.Lock()
        self._faults: dict[str, float] = {"corrupt": 0, "truncate": 0, "silent_until": 0.0}
        self._garbage = b""
        self._vanish_for = 0.0
        self._reboot = False
        self._stop = threading.Event()
        self._master: int | None = None
        self._open_pty()
        self._power_on()
        self._hello_due = reset_on_open
        self._thread = threading.Thread(target=self._run, name="emulated-arduino", daemon=True)

    # Control (any thread) -------------------------------------------------------------

    def start(self) -> EmulatedArduino:
        self._thread.start()
        if self.priority:  # the emulator's thread only; PermissionError without the right to it
            os.sched_setscheduler(self._thread.native_id, os.SCHED_FIFO, os.sched_param(self.priority))
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._close_pty()

    def __enter__(self) -> EmulatedArduino:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def valves(self) -> tuple[float, float]:
        """Voltages at the valves now [V] (after the firmware's command watchdog)."""
        with self._lock:
            return self._valve_mv[0] / 1000, self._valve_mv[1] / 1000

    @property
    def command_timeout_ms(self) -> int:
        return self._command_timeout_ms

    @property
    def touch_threshold(self) -> int:
        return self._touch_threshold

    def place_ball(self, x: float, y: float, hold: bool = False) -> None:
        with self._lock:
            self.rig.place_ball(x, y, hold)

    def inject_garbage(self, data: bytes) -> None:
        with self._lock:
            self._garbage += data

    def corrupt_crc(self, frames: int) -> None:
        with self._lock:
            self._faults["corrupt"] += frames

    def truncate(self, frames: int) -> None:
        with self._lock:
            self._faults["truncate"] += frames

    def silence(self, seconds: float) -> None:
        with self._lock:
            self._faults["silent_until"] = time.monotonic() + seconds

    def reboot(self) -> None:
        with self._lock:
            self._reboot = True

    def deaf(self, seconds: float) -> None:
        """Read nothing from the port for ``seconds`` (the sensor stream goes on): a stuck receive path."""
        with self._lock:
            self._deaf_until = time.monotonic() + seconds

    def vanish(self, seconds: float) -> None:
        """Pull the cable: the port disappears for ``seconds``, then comes back (unpowered board restarts)."""
        with self._lock:
            self._vanish_for = seconds

    # The emulated firmware (emulator thread) ------------------------------------------

    def _power_on(self) -> None:
        self._boot_time = time.monotonic()
        self._sequence = 0
        self._hello_due = True
        self._command_timeout_ms = 100
        self._touch_threshold = self.default_touch_threshold
        self._valve_mv = [NEUTRAL_MV, NEUTRAL_MV]
        self._last_command_us = 0
        self._timed_out = True  # neutral from power-on, no command yet
        self._command_sequence = 0
        self._last_command_frame: int | None = None  # header sequence of the last COMMAND applied
        self._counters = dict(rx_frames=0, command_timeouts=0, loop_overruns=0)
        self._fault_flags = 0
        self._next_status_us = 0
        self.decoder = p.StreamDecoder()

    def _micros(self, at: float | None = None) -> int:
        """The firmware's micros() now (or at time.monotonic() ``at``)."""
        at = time.monotonic() if at is None else at
        return (self.micros_start + int((at - self._boot_time) * 1e6)) & 0xFFFFFFFF

    def _send(self, frame: p.Frame) -> None:
        wire = p.encode(frame, self._sequence)
        self._sequence = (self._sequence + 1) & 0xFFFF
        if self._faults["corrupt"] > 0 and isinstance(frame, p.Sensor):
            self._faults["corrupt"] -= 1
            body = bytearray(cobs.decode(wire[:-1]))
            body[-1] ^= 0x5A
            wire = cobs.encode(bytes(body)) + p.DELIMITER
        elif self._faults["truncate"] > 0 and isinstance(frame, p.Sensor):
            self._faults["truncate"] -= 1
            wire = wire[: len(wire) // 2] + p.DELIMITER
        if time.monotonic() < self._faults["silent_until"]:
            return
        self._write(wire)

    def _hello(self) -> p.Hello:
        self.hellos_sent += 1
        return p.Hello(p.PROTOCOL_VERSION, *FIRMWARE_VERSION, RESET_EXTERNAL, SENSOR_PERIOD_US,
                       self._command_timeout_ms, self._touch_threshold, FIRMWARE_NAME)

    def _status(self, now_us: int) -> p.Status:
        rx = self.decoder.counters
        return p.Status(now_us // 1000 & 0xFFFFFFFF, self._fault_flags, self._command_timeout_ms,
                        self._touch_threshold, *self._valve_mv, self._counters["rx_frames"] & 0xFFFF,
                        rx.crc & 0xFFFF, (rx.errors - rx.crc) & 0xFFFF, 0,
                        self._counters["command_timeouts"] & 0xFFFF, self._counters["loop_overruns"] & 0xFFFF)

    def _receive(self, data: bytes) -> None:
        errors_before = (self.decoder.counters.crc, self.decoder.counters.errors)
        for sequence, frame in self.decoder.feed(data):
            self._counters["rx_frames"] += 1
            if isinstance(frame, p.Command):
                if sequence == self._last_command_frame:
                    continue  # as the firmware: a replayed frame must not feed the command watchdog
                self._last_command_frame = sequence
                self._valve_mv = [min(frame.valve_x_mv, 10000), min(frame.valve_y_mv, 10000)]
                self._command_sequence = frame.command_sequence
                self._last_command_us = self._micros()
                self._timed_out = False
                self._fault_flags &= ~(1 << (p.FAULT_COMMAND_TIMEOUT - 1))
                self.received.append(ReceivedCommand(time.monotonic(), *(v / 1000 for v in self._valve_mv),
                                                     frame.command_sequence, self._reads))
            elif isinstance(frame, p.Config):
                self._last_command_frame = None  # a (re)connected host counts from 0 again
                self._command_timeout_ms = min(max(frame.command_timeout_ms, 20), 1000)
                self._touch_threshold = min(max(frame.touch_threshold, 1), 1023)
                self._send(self._status(self._micros()))
            elif isinstance(frame, p.HelloRequest):
                self._send(self._hello())
        crc, errors = self.decoder.counters.crc, self.decoder.counters.errors
        if crc > errors_before[0]:
            self._send(p.Fault(p.FAULT_RX_CRC, crc & 0xFFFF))
        elif errors > errors_before[1]:
            self._send(p.Fault(p.FAULT_RX_FRAME, (errors - crc) & 0xFFFF))

    def _sensor_cycle(self, scheduled: float, late_us: int) -> None:
        """The firmware cycle due at ``scheduled`` (time.monotonic()), run ``late_us`` late."""
        if late_us > SENSOR_PERIOD_US:
            self._counters["loop_overruns"] += 1
            self._send(p.Fault(p.FAULT_LOOP_OVERRUN, min(late_us, 0xFFFF)))
        since_command_us = (self._micros() - self._last_command_us) & 0xFFFFFFFF  # the watchdog runs on real time
        if not self._timed_out and since_command_us > self._command_timeout_ms * 1000:
            self._timed_out = True
            self._valve_mv = [NEUTRAL_MV, NEUTRAL_MV]
            self._counters["command_timeouts"] += 1
            self._fault_flags |= 1 << (p.FAULT_COMMAND_TIMEOUT - 1)
            self._send(p.Fault(p.FAULT_COMMAND_TIMEOUT, min(since_command_us // 1000, 0xFFFF)))
        self._read_budget = self.read_per_cycle
        now_us = self._micros(scheduled)
        valves = np.array([self._valve_mv], dtype=float) / 1000
        x_raw, y_raw, pressure, gyro, accel = self.rig.cycle(valves, SENSOR_PERIOD_US * 1e-6)
        flags = p.FLAG_IMU_VALID | (p.FLAG_COMMAND_TIMEOUT if self._timed_out else 0)
        if pressure >= self._touch_threshold:
            flags |= p.FLAG_TOUCHING
        y_us = (now_us + X_TO_Y_US) & 0xFFFFFFFF
        self._send(p.Sensor(now_us, y_us, y_us, x_raw, y_raw, pressure, flags,
                            *gyro, *accel, self._command_sequence))
        if (now_us - self._next_status_us) & 0xFFFFFFFF < 0x80000000:
            self._next_status_us = (now_us + STATUS_PERIOD_US) & 0xFFFFFFFF
            self._send(self._status(now_us))

    # Pty and thread ---------------------------------------------------------------

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        slave_name = os.ttyname(slave)
        os.close(slave)  # the driver opens it; POLLHUP on the master tells whether it has
        os.set_blocking(master, False)
        self._master = master
        self._poll = select.poll()
        self._poll.register(master, select.POLLIN)
        self._port_open = False
        self.slave_name = slave_name
        tmp = self.link.with_name(self.link.name + ".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(slave_name)
        tmp.replace(self.link)

    def _close_pty(self) -> None:
        self.link.unlink(missing_ok=True)
        if self._master is not None:
            os.close(self._master)
            self._master = None

    def _write(self, data: bytes) -> None:
        if not self._port_open:
            return  # nobody listening: a UART sends into the void
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            pass  # the reader is not keeping up: bytes lost, as on a real line

    def _run(self) -> None:
        period = SENSOR_PERIOD_US * 1e-6
        next_cycle = time.monotonic()
        while not self._stop.is_set():
            self._poll_port(max(0.0, next_cycle - time.monotonic()))
            now = time.monotonic()
            if now < next_cycle:
                continue
            with self._lock:
                unplugged_for, self._vanish_for = self._vanish_for, 0.0
            if unplugged_for:
                self._unplug(unplugged_for)
                next_cycle = time.monotonic()
                continue
            with self._lock:
                if self._garbage:
                    self._write(self._garbage)
                    self._garbage = b""
                if self._reboot:
                    self._reboot = False
                    self._power_on()
                if self._port_open and now - self._boot_time >= self.boot_delay:
                    if self._hello_due:
                        self._hello_due = False
                        self._send(self._hello())
                    self._sensor_cycle(next_cycle, int((now - next_cycle) * 1e6))
            # Unlike the firmware, a late emulator catches up: every cycle moves the plant by one
            # period and is stamped with its scheduled time, so samples stay true to the plant and
            # only their delivery is late (as with USB latency). After a long stall it starts afresh.
            next_cycle += period
            if now - next_cycle > 0.1:
                next_cycle = now

    def _poll_port(self, timeout: float) -> None:
        events = dict(self._poll.poll(timeout * 1000)).get(self._master, 0)
        port_open = not events & select.POLLHUP
        if port_open and not self._port_open and self.reset_on_open:
            with self._lock:  # the port was opened: DTR resets the Mega
                self._power_on()
        data = b""
        listening = time.monotonic() >= self._deaf_until and self._read_budget != 0
        if events & select.POLLIN and listening:  # also after a hang-up: what the host wrote before closing
            try:
                data = os.read(self._master, 4096 if self._read_budget is None else self._read_budget)
            except OSError:
                pass
            with self._lock:
                self._reads += 1
                if self._read_budget is not None:
                    self._read_budget -= len(data)
                self._receive(data)
        if (not port_open or not listening) and not data:
            time.sleep(min(timeout, 0.005))  # POLLHUP stays set while nobody listens: do not spin
        self._port_open = port_open

    def _unplug(self, seconds: float) -> None:
        self._close_pty()
        self._stop.wait(seconds)
        with self._lock:
            self._open_pty()
            self._power_on()


def default_rig(seed: int | None = None, plant_yaml: str | None = None, simulator_yaml: str | None = None) -> Rig:
    """The rig of the installed config/plant.yaml and config/simulator.yaml."""
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory("pamplate_sim")) / "config"
    params = load_plant_params(plant_yaml or share / "plant.yaml")
    touch, imu = load_sensor_configs(simulator_yaml)
    return Rig(params, touch, imu, seed)


FAULT_HELP = """faults (one per line, typed on the terminal or written to --faults):
  garbage N     write N random bytes      corrupt N   corrupt the CRC of N sensor frames
  truncate N    cut N sensor frames       silence S   send nothing for S seconds
  reboot        restart (HELLO again)     vanish S    remove the port for S seconds
  deaf S        read nothing for S s      quit
  place X Y     put the ball at (X, Y) m  hold X Y    ... and hold ball and plate there"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="emulated_arduino", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="An emulated pamplate Arduino on a pseudo-terminal, fed by the plant model. "
                    "Point the driver's serial.port at LINK. Runs until SIGINT/SIGTERM (or 'quit').",
        epilog=FAULT_HELP)
    parser.add_argument("--link", default="/tmp/pamplate-arduino", help="symlink to create for the port")
    parser.add_argument("--seed", type=int, default=None, help="sensor noise seed")
    parser.add_argument("--ball", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                        help="initial ball position [m]")
    parser.add_argument("--simulator-yaml", default=None, help="sensor parameters (default: installed simulator.yaml)")
    parser.add_argument("--faults", default=None, metavar="PATH",
                        help="read faults from PATH (a FIFO; '-' for stdin) instead of the terminal; "
                             "default: the terminal while in its foreground, else nothing")
    args = parser.parse_args(argv)
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(number, lambda *_: stop.set())
    rig = default_rig(args.seed, simulator_yaml=args.simulator_yaml)
    rig.place_ball(*args.ball)
    arduino = EmulatedArduino(args.link, rig).start()
    try:
        print(f"emulated Arduino on {args.link} -> {arduino.slave_name}", flush=True)
        lines = _fault_lines(args.faults, stop)
        if lines is not None:
            print(FAULT_HELP, flush=True)
            threading.Thread(target=_read_faults, args=(arduino, lines, stop), name="faults", daemon=True).start()
        while not stop.wait(0.2):
            pass
    finally:
        arduino.stop()
    return 0


def _fault_lines(path: str | None, stop: threading.Event) -> Iterator[str] | None:
    """Where faults come from: ``path`` ('-': stdin), else stdin if it is a terminal, else nowhere."""
    if path == "-":
        return iter(sys.stdin.readline, "") if sys.stdin else None
    if path is not None:
        return _fifo_lines(path, stop)
    if sys.stdin is None or not sys.stdin.isatty():
        return None  # started with stdin closed or redirected: nothing to read, nothing needed
    # A background job reading its terminal is stopped by SIGTTIN ("Stopped (tty input)");
    # ignored, the read fails with EIO instead, and the reader waits for the foreground.
    signal.signal(signal.SIGTTIN, signal.SIG_IGN)
    return _terminal_lines(stop)


def _terminal_lines(stop: threading.Event) -> Iterator[str]:
    fd = sys.stdin.fileno()
    while not stop.is_set():
        try:
            if os.tcgetpgrp(fd) != os.getpgrp():
                stop.wait(0.5)  # in the background: the terminal is not ours to read
                continue
            line = sys.stdin.readline()
        except OSError:
            stop.wait(0.5)
            continue
        if not line:
            return
        yield line


def _fifo_lines(path: str, stop: threading.Event) -> Iterator[str]:
    # O_RDWR: the open does not wait for a writer, and the last writer closing is no end of file.
    with open(os.open(path, os.O_RDWR), encoding="utf-8", errors="replace") as fifo:
        while not stop.is_set():
            line = fifo.readline()
            if not line:
                return
            yield line


def _read_faults(arduino: EmulatedArduino, lines: Iterator[str], stop: threading.Event) -> None:
    for line in lines:
        words = line.split()
        if not words:
            continue
        if words[0] == "quit":
            stop.set()
            return
        try:
            _fault(arduino, words)
        except (ValueError, IndexError, KeyError):
            print(f"? {line.strip()}", flush=True)


def _fault(arduino: EmulatedArduino, words: list[str]) -> None:
    actions = {
        "garbage": lambda: arduino.inject_garbage(os.urandom(int(words[1]))),
        "corrupt": lambda: arduino.corrupt_crc(int(words[1])),
        "truncate": lambda: arduino.truncate(int(words[1])),
        "silence": lambda: arduino.silence(float(words[1])),
        "reboot": arduino.reboot,
        "deaf": lambda: arduino.deaf(float(words[1])),
        "vanish": lambda: arduino.vanish(float(words[1])),
        "place": lambda: arduino.place_ball(float(words[1]), float(words[2])),
        "hold": lambda: arduino.place_ball(float(words[1]), float(words[2]), hold=True),
    }
    actions[words[0]]()
