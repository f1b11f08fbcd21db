"""The serial protocol between the host and the Arduino Mega (docs/protocol.md).

No ROS here, no I/O: byte strings in, frames out (the nmea_navsat_driver pattern).
A packet is ``type u8 | sequence u16 | payload | CRC-16 u16`` (little-endian, CRC
over everything before it), COBS-encoded and terminated by a zero byte, so a
receiver resynchronises at the next zero after any garbage.
firmware/pamplate_firmware/pamplate_protocol.c is the C twin of this module; both
are checked against firmware/protocol_vectors.txt.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field, fields

from cobs import cobs

PROTOCOL_VERSION = 1
#: Longest packet (header + payload + CRC) either side accepts, before COBS.
MAX_PACKET = 64
DELIMITER = b"\x00"
HEADER = struct.Struct("<BH")
CRC = struct.Struct("<H")
#: CRC-16/IBM-3740 (a.k.a. CCITT-FALSE): poly 0x1021, init 0xFFFF, check 0x29B1. The standard
#: library's crc_hqx is this CRC with the initial value given: 0.13 us for a 40-byte packet,
#: against 111 us with the ``crc`` package (measured on the shared 2-core VM, load 20).
CRC_INIT = 0xFFFF

# Sensor frame flags.
FLAG_TOUCHING = 0x01  # pressure at or above the touch threshold
FLAG_IMU_VALID = 0x02  # the MPU6050 read of this cycle succeeded
FLAG_COMMAND_TIMEOUT = 0x04  # the firmware's command watchdog holds the valves neutral

# Fault codes (FAULT frames; bit ``1 << (code - 1)`` in STATUS.fault_flags).
FAULT_IMU_BUS = 1  # I2C timeout or NACK talking to the MPU6050 (detail: Wire error)
FAULT_IMU_MISSING = 2  # WHO_AM_I did not answer 0x68 (detail: what it answered)
FAULT_COMMAND_TIMEOUT = 3  # no valid command for command_timeout_ms (detail: ms since last)
FAULT_RX_CRC = 4  # a host frame failed its CRC
FAULT_RX_FRAME = 5  # a host frame was malformed (COBS, length, type)
FAULT_LOOP_OVERRUN = 6  # a 5 ms sensor cycle started late (detail: us late)
FAULT_NAMES = {
    FAULT_IMU_BUS: "imu_bus",
    FAULT_IMU_MISSING: "imu_missing",
    FAULT_COMMAND_TIMEOUT: "command_timeout",
    FAULT_RX_CRC: "rx_crc",
    FAULT_RX_FRAME: "rx_frame",
    FAULT_LOOP_OVERRUN: "loop_overrun",
}


class ProtocolError(ValueError):
    """A packet that must be dropped; ``kind`` names the counter it goes to."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Hello:
    """Device -> host, at boot and on request: who is talking."""

    TYPE = 0x01
    FORMAT = "<BBBBBHHH16s"
    protocol_version: int
    firmware_major: int
    firmware_minor: int
    firmware_patch: int
    reset_cause: int  # MCUSR at boot: 1 power-on, 2 external (DTR), 4 brown-out, 8 watchdog
    sensor_period_us: int
    command_timeout_ms: int
    touch_threshold: int  # [ADC counts]
    firmware_name: bytes  # ASCII, NUL padded to 16 bytes

    def __post_init__(self) -> None:
        object.__setattr__(self, "firmware_name", bytes(self.firmware_name).ljust(16, b"\x00")[:16])

    @property
    def firmware(self) -> str:
        name = self.firmware_name.rstrip(b"\x00").decode("ascii", "replace")
        return f"{name} {self.firmware_major}.{self.firmware_minor}.{self.firmware_patch}"


@dataclass(frozen=True)
class Sensor:
    """Device -> host, every sensor cycle (200 Hz)."""

    TYPE = 0x02
    FORMAT = "<IIIHHHB3h3hI"
    x_time_us: int  # firmware micros() at the X sample
    y_time_us: int  # at the Y sample (about 1 ms later)
    imu_time_us: int  # at the MPU6050 read
    x_raw: int  # [ADC counts] median X
    y_raw: int  # [ADC counts] median Y
    pressure_raw: int  # [ADC counts] 0 when nothing touches
    flags: int  # FLAG_*
    gyro_x: int  # [LSB] MPU6050 chip axes, 131 LSB/(deg/s) at +-250 deg/s
    gyro_y: int
    gyro_z: int
    accel_x: int  # [LSB] 16384 LSB/g at +-2 g
    accel_y: int
    accel_z: int
    command_sequence: int  # sequence of the last command applied to the valves

    @property
    def touching(self) -> bool:
        return bool(self.flags & FLAG_TOUCHING)

    @property
    def imu_valid(self) -> bool:
        return bool(self.flags & FLAG_IMU_VALID)


@dataclass(frozen=True)
class Status:
    """Device -> host, 10 Hz and in answer to CONFIG: health counters."""

    TYPE = 0x03
    FORMAT = "<IHHHHHHHHHHH"
    uptime_ms: int
    fault_flags: int  # bit (code - 1) set while that fault is active
    command_timeout_ms: int
    touch_threshold: int
    valve_x_mv: int  # [mV at the valve] applied now
    valve_y_mv: int
    rx_frames: int  # valid host frames received (wraps at 65536, like all counters)
    rx_crc_errors: int
    rx_frame_errors: int
    i2c_errors: int
    command_timeouts: int
    loop_overruns: int


@dataclass(frozen=True)
class Fault:
    """Device -> host, once when a fault happens."""

    TYPE = 0x04
    FORMAT = "<BH"
    code: int  # FAULT_*
    detail: int

    @property
    def name(self) -> str:
        return FAULT_NAMES.get(self.code, f"fault_{self.code}")


@dataclass(frozen=True)
class Command:
    """Host -> device: the two valve set-points."""

    TYPE = 0x10
    FORMAT = "<HHI"
    valve_x_mv: int  # [mV at the valve], 0-10000, 5000 neutral
    valve_y_mv: int
    command_sequence: int  # ValveCommand.sequence, echoed in Sensor.command_sequence


@dataclass(frozen=True)
class Config:
    """Host -> device: settings; answered by a STATUS frame."""

    TYPE = 0x11
    FORMAT = "<HH"
    command_timeout_ms: int  # firmware command watchdog, 20-1000 ms
    touch_threshold: int  # [ADC counts] pressure at which the ball counts as touching


@dataclass(frozen=True)
class HelloRequest:
    """Host -> device: ask for a HELLO (when the port open did not reset the board)."""

    TYPE = 0x12
    FORMAT = "<"


FRAME_TYPES = (Hello, Sensor, Status, Fault, Command, Config, HelloRequest)
_BY_TYPE = {t.TYPE: (t, struct.Struct(t.FORMAT)) for t in FRAME_TYPES}
_FIELDS = {t: tuple(f.name for f in fields(t)) for t in FRAME_TYPES}
Frame = Hello | Sensor | Status | Fault | Command | Config | HelloRequest


def crc16(data: bytes) -> int:
    return binascii.crc_hqx(data, CRC_INIT)


def encode(frame: Frame, sequence: int) -> bytes:
    """The bytes on the wire for ``frame``: COBS(packet) + delimiter."""
    layout = _BY_TYPE[frame.TYPE][1]
    body = HEADER.pack(frame.TYPE, sequence & 0xFFFF) + layout.pack(*(getattr(frame, n) for n in _FIELDS[type(frame)]))
    return cobs.encode(body + CRC.pack(crc16(body))) + DELIMITER


def decode_packet(encoded: bytes) -> tuple[int, Frame]:
    """(sequence, frame) from one COBS block (delimiter stripped); ProtocolError if bad."""
    if len(encoded) > MAX_PACKET + 1:
        raise ProtocolError("oversize", f"{len(encoded)} bytes between delimiters")
    try:
        packet = cobs.decode(encoded)
    except cobs.DecodeError as error:
        raise ProtocolError("framing", f"COBS: {error}") from None
    if len(packet) < HEADER.size + CRC.size:
        raise ProtocolError("framing", f"{len(packet)}-byte packet is shorter than header and CRC")
    body, (received,) = packet[:-2], CRC.unpack(packet[-2:])
    if crc16(body) != received:
        raise ProtocolError("crc", f"CRC {received:#06x} != {crc16(body):#06x}")
    frame_type, sequence = HEADER.unpack_from(body)
    if frame_type not in _BY_TYPE:
        raise ProtocolError("unknown_type", f"frame type {frame_type:#04x}")
    cls, layout = _BY_TYPE[frame_type]
    if len(body) - HEADER.size != layout.size:
        raise ProtocolError("length", f"{cls.__name__} payload of {len(body) - HEADER.size} bytes, not {layout.size}")
    return sequence, cls(*layout.unpack_from(body, HEADER.size))


@dataclass
class LinkCounters:
    """What went wrong on the receive side, for /diagnostics."""

    frames: int = 0
    bytes: int = 0
    crc: int = 0
    framing: int = 0  # COBS errors and runt packets
    oversize: int = 0
    length: int = 0
    unknown_type: int = 0
    dropped: int = 0  # frames missing from the sequence numbers
    resyncs: int = 0  # sequence jumped back (device restarted without a HELLO reaching us)

    @property
    def errors(self) -> int:
        return self.crc + self.framing + self.oversize + self.length + self.unknown_type


@dataclass
class StreamDecoder:
    """Feed it bytes as they come; it yields every valid frame and counts the rest.

    A HELLO restarts the expected sequence (the device booted); any other forward gap
    counts as dropped frames. Never raises on any input.
    """

    counters: LinkCounters = field(default_factory=LinkCounters)
    last_error: str = ""
    _pending: bytearray = field(default_factory=bytearray)
    _discarding: bool = False  # inside an oversize block: skip to the next delimiter
    _expected: int | None = None

    def feed(self, data: bytes) -> Iterator[tuple[int, Frame]]:
        self.counters.bytes += len(data)
        while data:
            end = data.find(DELIMITER)
            chunk, data = (data, b"") if end < 0 else (data[:end], data[end + 1 :])
            if not self._discarding:
                self._pending += chunk
                if len(self._pending) > MAX_PACKET + 1:
                    self._error("oversize", f"more than {MAX_PACKET + 1} bytes without a delimiter")
                    self._pending.clear()
                    self._discarding = True
            if end < 0:
                return
            block, self._pending = bytes(self._pending), bytearray()
            if self._discarding:
                self._discarding = False
                continue
            if not block:  # back-to-back delimiters (e.g. a sender flushing): not an error
                continue
            try:
                sequence, frame = decode_packet(block)
            except ProtocolError as error:
                self._error(error.kind, str(error))
                continue
            self._track(sequence, frame)
            yield sequence, frame

    def _error(self, kind: str, message: str) -> None:
        setattr(self.counters, kind, getattr(self.counters, kind) + 1)
        self.last_error = message

    def _track(self, sequence: int, frame: Frame) -> None:
        self.counters.frames += 1
        if self._expected is not None and not isinstance(frame, Hello):
            gap = (sequence - self._expected) & 0xFFFF
            if gap < 0x8000:
                self.counters.dropped += gap
            else:
                self.counters.resyncs += 1
        self._expected = (sequence + 1) & 0xFFFF

    def reset(self) -> None:
        """Forget partial input and the sequence (a new connection)."""
        self._pending.clear()
        self._discarding = False
        self._expected = None
