"""What the driver does, without ROS: frames in, SI samples out; commands in, frames out.

The node (driver_node.py) only turns the samples into messages, ValveCommand messages
into ``command`` calls, and ``diagnostics()`` into /diagnostics.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from pamplate_driver.calibration import ImuCalibration, TouchscreenCalibration
from pamplate_driver.clock import FirmwareClock
from pamplate_driver.commands import CommandConfig, CommandGate, neutral
from pamplate_driver.link import LinkConfig, LinkState, SerialLink
from pamplate_driver.protocol import FAULT_NAMES, Config, Fault, Frame, Hello, Sensor, Status
from pamplate_driver.throttle import Throttle

RESET_CAUSES = {1: "power-on", 2: "reset pin (port opened)", 4: "brown-out", 8: "watchdog"}
#: [s] a repeated firmware fault (or watchdog neutral) is logged at most this often, per kind.
WARNING_PERIOD = 5.0
_HALF_U32 = 1 << 31
#: The MPU6050's 16-bit gyro register: a rate beyond its range reads as one of these.
GYRO_REGISTER_LIMITS = (-32768, 32767)


@dataclass(frozen=True)
class TouchSample:
    x_stamp_ns: int
    y_stamp_ns: int
    touching: bool
    x: float  # [m], NaN when not touching
    y: float
    x_raw: int
    y_raw: int
    pressure_raw: int


@dataclass(frozen=True)
class ImuSample:
    stamp_ns: int
    angular_velocity: tuple[float, float, float]  # [rad/s] imu frame
    linear_acceleration: tuple[float, float, float]  # [m/s^2]


@dataclass(frozen=True)
class Report:
    """One /diagnostics status: level 0 OK, 1 WARN, 2 ERROR."""

    level: int
    message: str
    values: tuple[tuple[str, str], ...]


class Bridge:
    def __init__(
        self,
        link: LinkConfig,
        commands: CommandConfig,
        touchscreen: TouchscreenCalibration,
        imu: ImuCalibration,
        voltage_range: tuple[float, float],
        clock_ns: Callable[[], int],
        publish_touch: Callable[[TouchSample], None],
        publish_imu: Callable[[ImuSample], None],
        log: Callable[[int, str], None],
    ) -> None:
        """``log(level, text)`` with level 0 info, 1 warning, 2 error."""
        self.touchscreen, self.imu = touchscreen, imu
        self.gate = CommandGate(commands, *voltage_range)
        self.clock = FirmwareClock()
        self.status: Status | None = None
        self.faults: Counter[str] = Counter()
        self.sensor_frames = 0
        self.imu_invalid = 0
        self.gyro_clipped = 0  # IMU samples with a gyro axis at its register's limit
        self._gyro_clipped_mark = 0  # gyro_clipped at the last diagnostics report
        self.restarts_detected = 0  # firmware restarts seen without their HELLO
        self._clock_ns, self._touch, self._imu, self._log = clock_ns, publish_touch, publish_imu, log
        self._throttle = Throttle(WARNING_PERIOD)
        self._lock = threading.Lock()
        self._rate_mark = (clock_ns(), 0)
        # (sensor frames, firmware us of the last one): the rate on the firmware's own clock
        self._last_sensor = self._firmware_rate_mark = (0, 0)
        self._resyncs_seen = 0
        self.link = SerialLink(link, self._on_frame, clock_ns, lambda text: log(1, text), commands.max_age)

    def start(self) -> None:
        self.link.start()

    def close(self) -> bool:
        """Stop reading and write neutral to the port directly; True if it was written."""
        self.link.stop()
        return self.link.send_final(neutral())

    # Host -> device ---------------------------------------------------------------

    def command(self, valve_x: float, valve_y: float, sequence: int, stamp_ns: int) -> None:
        """A ValveCommand: checked, clamped and sent (CommandRefused if refused)."""
        with self._lock:
            frame = self.gate.accept(valve_x, valve_y, sequence, stamp_ns, self._clock_ns())
        self.link.send_command(frame, stamp_ns)

    def tick(self) -> None:
        """Host watchdog: call often (every few ms)."""
        now = self._clock_ns()
        with self._lock:
            frame = self.gate.watchdog(now)
        if frame is not None:
            self.link.send_command(frame, now)
            self._warn("watchdog", f"no valid valve command for {self.gate.config.host_timeout} s: valves to neutral")

    def set_commands(self, config: CommandConfig) -> None:
        with self._lock:
            self.gate.config = config
        self.link.set_max_age(config.max_age)
        self._send_config()

    def _warn(self, key: str, text: str) -> None:
        text = self._throttle(key, text)
        if text:
            self._log(1, text)

    # Device -> host ---------------------------------------------------------------

    def _on_frame(self, sequence: int, frame: Frame, received_ns: int) -> None:
        resyncs = self.link.decoder.counters.resyncs
        if resyncs != self._resyncs_seen and not isinstance(frame, Hello):
            self._resyncs_seen = resyncs
            self._restarted(f"sequence number jumped back to {sequence}")
        if isinstance(frame, Sensor):
            self._on_sensor(frame, received_ns)
        elif isinstance(frame, Hello):
            self.clock.reset()
            self.status = None
            cause = ", ".join(n for bit, n in RESET_CAUSES.items() if frame.reset_cause & bit) or "unknown"
            self._log(0, f"{frame.firmware} (protocol {frame.protocol_version}) on {self.link.config.port}, "
                         f"started by {cause}")
            self._send_config()
        elif isinstance(frame, Status):
            if self.status is not None and (self.status.uptime_ms - frame.uptime_ms) % (1 << 32) < _HALF_U32 \
                    and frame.uptime_ms != self.status.uptime_ms:
                self._restarted(f"uptime went back from {self.status.uptime_ms} to {frame.uptime_ms} ms")
            self.status = frame
        elif isinstance(frame, Fault):
            self.faults[frame.name] += 1
            self._warn(f"fault {frame.name}", f"firmware fault {frame.name} (detail {frame.detail})")

    def _restarted(self, reason: str) -> None:
        """The firmware restarted and its HELLO did not reach us: a new time mapping, the config again."""
        self.restarts_detected += 1
        self.clock.reset()
        self.status = None
        self.link.device_restarted()
        self._log(1, f"firmware restarted without a HELLO reaching the driver ({reason}): "
                     "time mapping reset, settings sent again")
        self._send_config()

    def _send_config(self) -> None:
        config = self.gate.config
        self.link.send(Config(round(config.firmware_timeout * 1000), self.touchscreen.pressure_threshold))

    def _on_sensor(self, frame: Sensor, received_ns: int) -> None:
        self.sensor_frames += 1
        jump = self.clock.discontinuity(frame.imu_time_us, received_ns)
        if jump:
            self._restarted(jump)
        self.clock.observe(frame.imu_time_us, received_ns)
        self._last_sensor = (self.sensor_frames, self.clock.unwrap(frame.imu_time_us))
        self.link.echoed(frame.command_sequence, received_ns)
        touching = frame.touching
        x, y = self.touchscreen.to_metres(frame.x_raw, frame.y_raw) if touching else (math.nan, math.nan)
        self._touch(TouchSample(self.clock.to_host_ns(frame.x_time_us), self.clock.to_host_ns(frame.y_time_us),
                                touching, x, y, frame.x_raw, frame.y_raw, frame.pressure_raw))
        if not frame.imu_valid:
            self.imu_invalid += 1  # a failed I2C read: no IMU sample rather than a wrong one
            return
        gyro = (frame.gyro_x, frame.gyro_y, frame.gyro_z)
        if any(raw in GYRO_REGISTER_LIMITS for raw in gyro):
            self.gyro_clipped += 1  # published all the same: the rate is at least this
            self._warn("gyro clipped", "gyro at its full scale: the plate turns faster than the MPU6050's range, "
                       "its rate reads as the range (the estimator and an identification are off)")
        self._imu(ImuSample(self.clock.to_host_ns(frame.imu_time_us),
                            self.imu.angular_velocity(gyro),
                            self.imu.linear_acceleration((frame.accel_x, frame.accel_y, frame.accel_z))))

    # Diagnostics ------------------------------------------------------------------

    def diagnostics(self) -> Report:
        now = self._clock_ns()
        then, frames_then = self._rate_mark
        self._rate_mark = (now, self.sensor_frames)
        rate = (self.sensor_frames - frames_then) / max((now - then) * 1e-9, 1e-9)
        clipped, self._gyro_clipped_mark = self.gyro_clipped - self._gyro_clipped_mark, self.gyro_clipped
        (frames, firmware_us), (frames_before, firmware_us_before) = self._last_sensor, self._firmware_rate_mark
        self._firmware_rate_mark = (frames, firmware_us)
        span = (firmware_us - firmware_us_before) * 1e-6  # [s] negative after a restart
        firmware_rate = (frames - frames_before) / span if span > 0 else math.nan
        link, hello, status = self.link, self.link.hello, self.status
        rx, out = link.decoder.counters, link.output.counters
        expected = 1e6 / hello.sensor_period_us if hello else math.nan
        values = [
            ("state", link.state.value),
            ("port", link.config.port),
            ("firmware", hello.firmware if hello else ""),
            ("protocol version", str(hello.protocol_version) if hello else ""),
            ("sensor rate [Hz]", f"{rate:.1f}"),
            ("expected rate [Hz]", f"{expected:.1f}"),
            ("sensor rate on the firmware clock [Hz]", f"{firmware_rate:.1f}"),
            ("frames", str(rx.frames)),
            ("crc errors", str(rx.crc)),
            ("framing errors", str(rx.framing + rx.oversize + rx.length + rx.unknown_type)),
            ("dropped frames", str(rx.dropped)),
            ("decoder resyncs", str(rx.resyncs)),
            ("reconnects", str(link.reconnects)),
            ("device resets", str(link.device_resets)),
            ("device restarts without HELLO", str(self.restarts_detected)),
            ("imu read failures", str(self.imu_invalid)),
            ("gyro readings at full scale", str(self.gyro_clipped)),
            ("commands sent", str(link.commands_written)),
            ("command age at write [ms] (last / max)", f"{out.last_age_ns / 1e6:.1f} / {out.max_age_ns / 1e6:.1f}"),
            ("command echo after write [ms] (last / max)",
             f"{out.last_echo_ns / 1e6:.1f} / {out.max_echo_ns / 1e6:.1f}"),
            ("commands superseded before write", str(out.superseded)),
            ("commands expired before write", str(out.expired)),
            ("commands held (device not reading)", str(out.held)),
            ("neutral behind stale commands", str(out.stale_neutral)),
            ("short writes", str(out.short_writes)),
            ("commands clamped", str(self.gate.counters.clamped)),
            ("commands refused (non-finite)", str(self.gate.counters.non_finite)),
            ("commands refused (stale)", str(self.gate.counters.stale)),
            ("commands refused (future)", str(self.gate.counters.future)),
            ("host watchdog neutral", str(self.gate.counters.watchdog_neutral)),
            ("firmware faults", ", ".join(f"{k}: {v}" for k, v in sorted(self.faults.items()))),
        ]
        if status is not None:
            active = [n for code, n in FAULT_NAMES.items() if status.fault_flags & (1 << (code - 1))]
            values += [
                ("firmware active faults", ", ".join(active)),
                ("firmware valves [mV]", f"{status.valve_x_mv} {status.valve_y_mv}"),
                ("firmware rx crc errors", str(status.rx_crc_errors)),
                ("firmware command timeouts", str(status.command_timeouts)),
                ("firmware i2c errors", str(status.i2c_errors)),
                ("firmware loop overruns", str(status.loop_overruns)),
            ]
        if link.state is not LinkState.CONNECTED:
            level, message = 2, link.state.value
        elif rate < 0.9 * expected:
            level, message = 1, f"sensor rate {rate:.0f} Hz below {expected:.0f} Hz"
        elif status is not None and status.fault_flags:
            level, message = 1, "firmware reports faults"
        elif clipped:
            level, message = 1, f"gyro at its full scale on {clipped} samples"
        else:
            level, message = 0, "streaming"
        return Report(level, message, tuple(values))

    def set_calibration(self, touchscreen: TouchscreenCalibration | None = None,
                        imu: ImuCalibration | None = None) -> None:
        self.touchscreen = touchscreen or self.touchscreen
        self.imu = imu or self.imu
        if touchscreen is not None:
            self._send_config()

