"""The ``calibrate`` tool: touchscreen map and gyro bias, written into the driver's YAML.

Talks to the Arduino directly (stop the driver first: the port is opened
exclusively). It asks the user, on stdin/stdout, to put the ball on each of the four
marks whose plate coordinates are ``touchscreen.corner_x/corner_y`` in the YAML, then
to hold the plate still; it records the raw readings, fits the affine map, and writes
``touchscreen.corner_x_raw``, ``touchscreen.corner_y_raw`` and ``imu.gyro_bias`` back
into the YAML, keeping its comments. The valves stay neutral throughout (the tool
sends no command, so the firmware's watchdog holds them).
"""

from __future__ import annotations

import argparse
import queue
import sys
import time
from pathlib import Path

import numpy as np
from pamplate_runtime.params_files import node_key
from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedSeq

from pamplate_driver.calibration import (
    CORNER_NAMES,
    ImuCalibration,
    TouchscreenCalibration,
    fit_residual,
    gyro_bias,
)
from pamplate_driver.clock import FirmwareClock
from pamplate_driver.link import LinkConfig, LinkState, SerialLink
from pamplate_driver.protocol import Sensor

#: Largest spread of the raw readings while the ball lies on a mark [counts].
TOUCH_SPREAD_LIMIT = 8.0
#: Largest gyro standard deviation of a plate held still [LSB] (15 LSB = 0.11 deg/s).
GYRO_SPREAD_LIMIT = 15.0
ATTEMPTS = 3
#: Readings are taken from this long after the user pressed Enter [ns]: a frame sampled
#: before the answer (the ball on its way) must not count, and the firmware clock's mapping
#: to host time is good to well under it.
SETTLE_NS = 50_000_000


class CalibrationFailed(RuntimeError):
    pass


class Session:
    """The link to the board and the stream of sensor frames, each with its X sample's host time."""

    def __init__(self, link: LinkConfig) -> None:
        self.frames: queue.Queue[tuple[int, Sensor]] = queue.Queue()
        self.clock = FirmwareClock()
        self.link = SerialLink(link, self._on_frame, time.monotonic_ns, lambda text: print(text, flush=True))

    def _on_frame(self, _sequence: int, frame, received_ns: int) -> None:
        if isinstance(frame, Sensor):
            if self.clock.discontinuity(frame.imu_time_us, received_ns):
                self.clock.reset()  # the board restarted: its micros() begin again
            self.clock.observe(frame.imu_time_us, received_ns)
            self.frames.put((self.clock.to_host_ns(frame.x_time_us), frame))

    def connect(self, timeout: float) -> None:
        self.link.start()
        deadline = time.monotonic() + timeout
        while self.link.state is not LinkState.CONNECTED:
            if time.monotonic() > deadline:
                raise CalibrationFailed(f"no HELLO from {self.link.config.port} within {timeout} s "
                                        "(is the board plugged in, and the driver stopped?)")
            time.sleep(0.05)
        print(f"connected to {self.link.hello.firmware} on {self.link.config.port}", flush=True)

    def collect(self, count: int, timeout: float, sampled_after_ns: int) -> list[Sensor]:
        """The next ``count`` sensor frames sampled after host time ``sampled_after_ns`` (fewer if
        ``timeout`` passes). A frame that was on its way at that time is left out, however late
        it arrives: it shows the ball before the user answered."""
        frames, deadline = [], time.monotonic() + timeout
        while len(frames) < count and time.monotonic() < deadline:
            try:
                sampled_ns, frame = self.frames.get(timeout=0.1)
            except queue.Empty:
                continue
            if sampled_ns > sampled_after_ns:
                frames.append(frame)
        return frames

    def close(self) -> None:
        self.link.close()


def ask(text: str) -> int:
    """Host time [ns] just after the user answered, plus SETTLE_NS."""
    print(f"{text}, then press Enter", flush=True)
    if not sys.stdin.readline():
        raise CalibrationFailed("stdin closed: calibration aborted")
    return time.monotonic_ns() + SETTLE_NS


def measure_mark(session: Session, name: str, x: float, y: float, samples: int) -> tuple[float, float]:
    for _ in range(ATTEMPTS):
        answered = ask(f"Put the ball on the mark near corner {name}, at x={x:+.3f} m, y={y:+.3f} m, "
                       "and leave it still")
        frames = [f for f in session.collect(samples, samples * 0.005 * 3 + SETTLE_NS / 1e9, answered)
                  if f.touching]
        if len(frames) < samples // 2:
            print(f"  only {len(frames)} of {samples} readings saw the ball: is it on the screen?", flush=True)
            continue
        raw = np.array([(f.x_raw, f.y_raw) for f in frames], dtype=float)
        spread = float(np.max(raw.max(axis=0) - raw.min(axis=0)))
        if spread > TOUCH_SPREAD_LIMIT:
            print(f"  the readings moved by {spread:.0f} counts: the ball was rolling; again", flush=True)
            continue
        x_raw, y_raw = raw.mean(axis=0)  # sub-count resolution; the spread check kept out a rolling ball
        print(f"  raw X {x_raw:.1f}, Y {y_raw:.1f} counts ({len(frames)} readings)", flush=True)
        return float(x_raw), float(y_raw)
    raise CalibrationFailed(f"no steady reading on the mark near {name} after {ATTEMPTS} attempts")


def measure_gyro_bias(session: Session, seconds: float) -> tuple[float, float, float]:
    for _ in range(ATTEMPTS):
        answered = ask(f"Hold the plate still for {seconds:g} s (take the ball off if you like)")
        frames = [f for f in session.collect(round(seconds / 0.005), seconds * 3 + SETTLE_NS / 1e9, answered)
                  if f.imu_valid]
        if len(frames) < 10:
            print(f"  only {len(frames)} IMU readings arrived", flush=True)
            continue
        samples = np.array([(f.gyro_x, f.gyro_y, f.gyro_z) for f in frames], dtype=float)
        spread = float(samples.std(axis=0).max())
        if spread > GYRO_SPREAD_LIMIT:
            print(f"  gyro standard deviation {spread:.1f} LSB: the plate moved; again", flush=True)
            continue
        bias = gyro_bias(samples)
        print(f"  gyro bias {bias[0]:.2f} {bias[1]:.2f} {bias[2]:.2f} LSB ({len(frames)} readings)", flush=True)
        return bias
    raise CalibrationFailed(f"the plate did not hold still after {ATTEMPTS} attempts")


def run(config_path: Path, port: str | None, samples: int, still_seconds: float, connect_timeout: float) -> None:
    yaml = YAML()
    document = yaml.load(config_path.read_text())
    params = document[node_key("driver")]["ros__parameters"]
    serial_values = dict(params["serial"])
    if port:
        serial_values["port"] = port
    touch_old = TouchscreenCalibration.from_mapping(params["touchscreen"])
    ImuCalibration.from_mapping(params["imu"])  # refuse to write into a file that is already broken
    session = Session(LinkConfig.from_mapping(serial_values))
    try:
        session.connect(connect_timeout)
        raw = [measure_mark(session, name, x, y, samples)
               for name, x, y in zip(CORNER_NAMES, touch_old.corner_x, touch_old.corner_y, strict=True)]
        bias = measure_gyro_bias(session, still_seconds)
    finally:
        session.close()
    fitted = TouchscreenCalibration.from_mapping({
        **params["touchscreen"],
        "corner_x_raw": [r[0] for r in raw],
        "corner_y_raw": [r[1] for r in raw],
    })
    print(f"touchscreen map [m] = M @ [x_raw, y_raw, 1], M =\n{np.array2string(fitted.matrix, precision=6)}")
    print(f"largest mark residual of the fit: {fit_residual(fitted) * 1000:.2f} mm")
    touch = params["touchscreen"]
    touch["corner_x_raw"] = flow_list([round(r[0], 2) for r in raw])
    touch["corner_y_raw"] = flow_list([round(r[1], 2) for r in raw])
    params["imu"]["gyro_bias"] = flow_list([round(b, 3) for b in bias])
    with open(config_path, "w") as stream:
        yaml.dump(document, stream)
    print(f"wrote the calibration into {config_path}", flush=True)


def flow_list(values: list[float]) -> CommentedSeq:
    """A list written inline ([a, b, c]) like the rest of the file."""
    seq = CommentedSeq(values)
    seq.fa.set_flow_style()
    return seq


def default_config() -> Path:
    """The installed driver.yaml; with colcon --symlink-install that is the workspace's config/driver.yaml."""
    from pamplate_driver.driver_node import installed_driver_yaml

    return installed_driver_yaml().resolve()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="calibrate",
        description="Calibrate the rig's touchscreen (four marks) and gyro bias; writes the driver's YAML. "
                    "Stop the driver first.")
    parser.add_argument("--config", type=Path, default=None, help="driver YAML to update (default: the installed "
                        "driver.yaml, i.e. the workspace's config/driver.yaml)")
    parser.add_argument("--port", default=None, help="serial port (default: serial.port from the YAML)")
    parser.add_argument("--samples", type=int, default=100, help="sensor frames per mark (200 per second)")
    parser.add_argument("--still-seconds", type=float, default=2.0, help="how long the plate is held still [s]")
    parser.add_argument("--connect-timeout", type=float, default=10.0, help="wait this long for the board [s]")
    args = parser.parse_args(argv)
    config = args.config or default_config()
    try:
        run(config, args.port, args.samples, args.still_seconds, args.connect_timeout)
    except (CalibrationFailed, ValueError, OSError, KeyError) as error:
        print(f"calibration failed: {error}", file=sys.stderr, flush=True)
        return 1
    return 0
