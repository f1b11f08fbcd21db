"""The serial port to the Arduino: open, wait for HELLO, read frames, reconnect.

No ROS here. One thread owns the reading: it opens the port (retrying every
``reconnect_period`` while it is missing), waits for a HELLO (the Mega resets when
the port opens and says hello after its bootloader; a board that did not reset is
asked with HELLO_REQUEST after ``hello_timeout``), then hands every frame to
``on_frame``. A read or write error (cable pulled) closes the port and starts over;
so does a connected device that stays silent for ``silence_timeout``.
"""

from __future__ import annotations

import enum
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import serial

from pamplate_driver.protocol import PROTOCOL_VERSION, Frame, Hello, HelloRequest, StreamDecoder, encode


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
    ) -> None:
        """``on_frame(sequence, frame, receive_time_ns)`` runs on the reader thread."""
        self.config = config
        self.decoder = StreamDecoder()
        self.reconnects = 0  # connected again after the port was lost or went silent
        self.device_resets = 0  # HELLOs while connected: the board restarted under us
        self._ever_connected = False
        self.state = LinkState.DISCONNECTED
        self.hello: Hello | None = None
        self._on_frame, self._clock_ns, self._log = on_frame, clock_ns, log
        self._port: serial.Serial | None = None
        self._write_lock = threading.Lock()
        self._tx_sequence = 0
        self._stop = threading.Event()
        self._reopen = threading.Event()
        self._thread = threading.Thread(target=self._run, name="serial-link", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Stop reading; the port stays open (for send_final)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()
        self._close()

    def reconfigure(self, config: LinkConfig) -> None:
        """Use ``config`` from now on: the port is closed and opened again."""
        self.config = config
        self._reopen.set()

    def send(self, frame: Frame, require_hello: bool = True) -> bool:
        """Write one frame now; False when the port is not open (or not connected)."""
        with self._write_lock:
            port = self._port
            if port is None or (require_hello and self.state is not LinkState.CONNECTED):
                return False
            try:
                port.write(encode(frame, self._tx_sequence))
            except (serial.SerialException, OSError) as error:
                self._log(f"write to {self.config.port} failed: {error}")
                return False
            self._tx_sequence = (self._tx_sequence + 1) & 0xFFFF
            return True

    def send_final(self, frame: Frame) -> bool:
        """After stop(): write ``frame`` (the shutdown neutral) and close the port.

        A port that was not open is opened for it; on the Mega that resets the board,
        which also leaves the valves neutral."""
        if self._port is None:
            try:
                self._port = serial.Serial(self.config.port, self.config.baud, write_timeout=0.5)
            except (serial.SerialException, OSError, ValueError):
                return False
        sent = self.send(frame, require_hello=False)
        try:
            self._port.flush()
        except (serial.SerialException, OSError):
            sent = False
        self._close()
        return sent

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
            port = serial.Serial(self.config.port, self.config.baud, timeout=0.02, write_timeout=0.1, exclusive=True)
        except (serial.SerialException, OSError, ValueError):
            return False
        port.reset_input_buffer()  # bytes from before the open are from a previous session
        self.decoder.reset()
        with self._write_lock:
            self._port = port
            self.state = LinkState.WAITING_FOR_HELLO
        return True

    def _close(self) -> None:
        with self._write_lock:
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
