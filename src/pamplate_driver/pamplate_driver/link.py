"""The serial port to the Arduino: open, wait for HELLO, read frames, reconnect.

No ROS here. One thread owns the reading: it opens the port (retrying every
``reconnect_period`` while it is missing), waits for a HELLO (the Mega resets when
the port opens and says hello after its bootloader; a board that did not reset is
asked with HELLO_REQUEST after ``hello_timeout``), then hands every frame to
``on_frame``. A read or write error (cable pulled) closes the port and starts over;
so does a connected device that stays silent for ``silence_timeout``. A second thread
writes: what and when is output.py's (bounded, newest wins); callers never wait for
the port.
"""

from __future__ import annotations

import enum
import os
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import serial

from pamplate_driver.output import OutputPath
from pamplate_driver.protocol import (
    DELIMITER,
    PROTOCOL_VERSION,
    Command,
    Frame,
    Hello,
    HelloRequest,
    StreamDecoder,
    encode,
)
from pamplate_driver.throttle import Throttle

#: [s] a missing port is reported at most this often (it is retried every reconnect_period).
OPEN_WARNING_PERIOD = 10.0
#: [s] the writer's retry while the OS buffer is full or has bytes not yet sent.
WRITE_RETRY = 0.001


def _meta(description: str, unit: str) -> dict[str, str]:
    return {"description": description, "unit": unit}


@dataclass(frozen=True)
class LinkConfig:
    """Parameters ``serial.*``."""

    port: str = field(metadata=_meta("serial device of the Arduino (a udev symlink is best)", "path"))
    baud: int = field(metadata=_meta("serial speed; the firmware uses 250000", "bit/s"))
    reconnect_period: float = field(metadata=_meta("time between attempts to open a missing port", "s"))
    hello_timeout: float = field(metadata=_meta("wait this long for the boot HELLO before asking for one", "s"))
    silence_timeout: float = field(metadata=_meta("reconnect when a connected device sends nothing this long", "s"))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> LinkConfig:
        if not isinstance(values["port"], str) or not values["port"]:
            raise ValueError(f"serial.port must be a device path, got {values['port']!r}")
        baud = values["baud"]
        if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
            raise ValueError(f"serial.baud must be a positive integer, got {baud!r}")
        times = {}
        for name in ("reconnect_period", "hello_timeout", "silence_timeout"):
            value = values[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 60:
                raise ValueError(f"serial.{name} must be within 0-60 s, got {value!r}")
            times[name] = float(value)
        return cls(port=values["port"], baud=baud, **times)


class LinkState(enum.Enum):
    DISCONNECTED = "port not open"
    WAITING_FOR_HELLO = "port open, waiting for HELLO"
    CONNECTED = "connected"


class SerialLink:
    def __init__(
        self,
        config: LinkConfig,
        on_frame: Callable[[int, Frame, int], None],
        clock_ns: Callable[[], int],
        log: Callable[[str], None],
        max_age: float = 0.1,
    ) -> None:
        """``on_frame(sequence, frame, receive_time_ns)`` runs on the reader thread; ``max_age`` [s]
        is the oldest a command may be when written (commands.max_age)."""
        self.config = config
        self.decoder = StreamDecoder()
        self.output = OutputPath(round(max_age * 1e9))
        self.reconnects = 0  # connected again after the port was lost or went silent
        self.device_resets = 0  # HELLOs while connected: the board restarted under us
        self.commands_written = 0
        self._ever_connected = False
        self.state = LinkState.DISCONNECTED
        self.hello: Hello | None = None
        self._on_frame, self._clock_ns, self._log = on_frame, clock_ns, log
        self._throttle = Throttle(OPEN_WARNING_PERIOD)
        self._port: serial.Serial | None = None
        self._output_lock = threading.Condition()  # the port, the output path and the tx sequence
        self._tx_sequence = 0
        self._frame_cut = False  # the OS took part of a frame: the next write starts with a delimiter
        self._stop = threading.Event()
        self._reopen = threading.Event()
        self._thread = threading.Thread(target=self._run, name="serial-link", daemon=True)
        self._writer = threading.Thread(target=self._write_loop, name="serial-writer", daemon=True)

    def start(self) -> None:
        self._thread.start()
        self._writer.start()

    def stop(self) -> None:
        """Stop reading and writing; the port stays open (for send_final)."""
        self._stop.set()
        with self._output_lock:
            self._output_lock.notify()
        for thread in (self._thread, self._writer):
            if thread.is_alive():
                thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()
        self._close()

    def reconfigure(self, config: LinkConfig) -> None:
        """Use ``config`` from now on: the port is closed and opened again."""
        self.config = config
        self._reopen.set()

    def set_max_age(self, max_age: float) -> None:
        with self._output_lock:
            self.output.max_age_ns = round(max_age * 1e9)

    def send(self, frame: Frame, require_hello: bool = True) -> bool:
        """Queue a control frame (CONFIG, HELLO_REQUEST); False when the port is not open (or not connected)."""
        with self._output_lock:
            if self._port is None or (require_hello and self.state is not LinkState.CONNECTED):
                return False
            self.output.control(frame)
            self._output_lock.notify()
            return True

    def send_command(self, frame: Command, stamp_ns: int) -> bool:
        """Put ``frame`` (stamped ``stamp_ns``) in the command slot; False when not connected. Never waits."""
        with self._output_lock:
            if self._port is None or self.state is not LinkState.CONNECTED:
                return False
            self.output.offer(frame, stamp_ns)
            self._output_lock.notify()
            return True

    def echoed(self, command_sequence: int, received_ns: int) -> None:
        """The device reports ``command_sequence`` applied (a SENSOR frame)."""
        with self._output_lock:
            if self.output.echoed(command_sequence, received_ns):
                self._output_lock.notify()  # only then: no wake-up of the writer per sensor frame

    def device_restarted(self) -> None:
        """The firmware started again: what was in flight to it is gone."""
        with self._output_lock:
            self.output.reset()

    def send_final(self, frame: Frame) -> bool:
        """After stop(): write ``frame`` (the shutdown neutral) and close the port.

        A port that was not open is opened for it; on the Mega that resets the board,
        which also leaves the valves neutral."""
        if self._port is None:
            try:
                self._port = serial.Serial(self.config.port, self.config.baud, write_timeout=0.5)
            except (serial.SerialException, OSError, ValueError):
                return False
        sent = True
        try:
            self._port.reset_output_buffer()  # what the OS still holds is older than this neutral
            self._port.write(DELIMITER + encode(frame, self._tx_sequence))
            self._port.flush()
        except (serial.SerialException, OSError):
            sent = False
        self._close()
        return sent

    # Writer thread ------------------------------------------------------------------

    def _write_loop(self) -> None:
        with self._output_lock:
            while not self._stop.is_set():
                if self._port is None:
                    self._output_lock.wait(timeout=0.1)
                    continue
                now = self._clock_ns()
                item = self.output.take(now)
                if item is None:
                    wait = self.output.wake_after_ns(now)
                    self._output_lock.wait(timeout=0.1 if wait is None else min(wait * 1e-9 + 1e-4, 0.1))
                elif not self._write(*item, now):
                    self._output_lock.wait(timeout=WRITE_RETRY)

    def _write(self, frame: Frame, stamp_ns: int | None, now_ns: int) -> bool:
        """One frame to the OS without waiting (the output lock held); False: try again later.

        ``now_ns``, taken before the write, is its time: a writer preempted after the write
        (a busy machine) would otherwise see the echo "before" it."""
        port = self._port
        try:
            if isinstance(frame, Command) and port.out_waiting:
                return False  # a real UART still sending: newest wins in the slot, not in the OS
            data = encode(frame, self._tx_sequence)
            if self._frame_cut:
                data = DELIMITER + data
            written = os.write(port.fd, data)
        except BlockingIOError:
            return False
        except (serial.SerialException, OSError) as error:
            self._log(f"write to {self.config.port} failed: {error}")
            self._output_lock.wait(timeout=self.config.reconnect_period)  # the reader reopens the port
            return True
        self._frame_cut = written < len(data)
        if self._frame_cut:
            self.output.counters.short_writes += 1
            return False
        self._tx_sequence = (self._tx_sequence + 1) & 0xFFFF
        self.output.written(frame, stamp_ns, now_ns)
        self.commands_written += stamp_ns is not None
        return True

    # Reader thread ------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._open():
                self._stop.wait(self.config.reconnect_period)
                continue
            try:
                self._read_until_lost()
            except (serial.SerialException, OSError) as error:
                self._log(f"{self.config.port}: {error}; reconnecting")
            if not self._stop.is_set():
                self._close()
        # An open port stays open for send_final's neutral.

    def _open(self) -> bool:
        try:
            port = serial.Serial(self.config.port, self.config.baud, timeout=0.02, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as error:
            text = self._throttle("open", f"port {self.config.port} not open: {error} "
                                          f"(retrying every {self.config.reconnect_period} s)")
            if text:
                self._log(text)
            return False
        port.reset_input_buffer()  # bytes from before the open are from a previous session
        self.decoder.reset()
        with self._output_lock:
            self._port = port
            self.state = LinkState.WAITING_FOR_HELLO
            self.output.reset()
            self._frame_cut = False
        return True

    def _close(self) -> None:
        with self._output_lock:
            port, self._port = self._port, None
            self.state = LinkState.DISCONNECTED
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    def _read_until_lost(self) -> None:
        opened = last_heard = last_request = time.monotonic()
        self._reopen.clear()
        while not self._stop.is_set() and not self._reopen.is_set():
            port = self._port
            data = port.read(max(1, port.in_waiting))
            now = time.monotonic()
            if data:
                last_heard = now
                received_ns = self._clock_ns()
                for sequence, frame in self.decoder.feed(data):
                    self._handle(sequence, frame, received_ns)
            if self.state is LinkState.CONNECTED and now - last_heard > self.config.silence_timeout:
                self._log(f"{self.config.port}: silent for {self.config.silence_timeout} s; reopening")
                return
            if (self.state is LinkState.WAITING_FOR_HELLO and now - opened > self.config.hello_timeout
                    and now - last_request > self.config.hello_timeout):
                self.send(HelloRequest(), require_hello=False)
                last_request = now

    def _handle(self, sequence: int, frame: Frame, received_ns: int) -> None:
        if isinstance(frame, Hello):
            if frame.protocol_version != PROTOCOL_VERSION:
                self._log(f"{frame.firmware} speaks protocol {frame.protocol_version}, this driver "
                          f"{PROTOCOL_VERSION}: flash the firmware from this release")
                self.state = LinkState.WAITING_FOR_HELLO
                return
            if self.state is LinkState.CONNECTED:
                self.device_resets += 1
                self.device_restarted()
            elif self._ever_connected:
                self.reconnects += 1
            self._ever_connected = True
            self.hello = frame
            self.state = LinkState.CONNECTED
        elif self.state is not LinkState.CONNECTED:
            return  # a board that was already running: its frames count once it said hello
        try:
            self._on_frame(sequence, frame, received_ns)
        except Exception as error:  # noqa: BLE001 (a bug downstream must not stop the reading)
            self._log(f"handling {type(frame).__name__} failed: {error!r}\n{traceback.format_exc()}")
