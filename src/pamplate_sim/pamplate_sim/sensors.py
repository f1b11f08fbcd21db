"""Sensor models of the rig (no ROS): the 4-wire touchscreen and the MPU6050.

Both are vectorized over N plants and draw their noise from a numpy Generator, so a
seeded run is reproducible. They return what the hardware driver publishes: the
touchscreen's ADC counts and the metres the driver's nominal calibration makes of them,
and the IMU's quantized rates and specific forces in SI units (REP-103, imu frame =
plate frame: x along the width w, y along the length l, z up).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pamplate_runtime.config import check_values, doc, from_mapping
from pamplate_runtime.params_files import node_key

from pamplate_sim.plant import PlantParams, ball_on_plate

#: The MPU6050 scales its accelerometer in standard gravities.
STANDARD_GRAVITY = 9.80665
#: [LSB] the MPU6050's 16-bit registers: a reading beyond its range is one of these.
REGISTER_RANGE = (-32768, 32767)


@dataclass(frozen=True)
class TouchscreenConfig:
    """The resistive 4-wire screen read by a 10-bit ADC, X first, then Y."""

    rate: float = field(metadata=doc("Hz", "touchscreen read cycles per second", read_only=True))
    x_to_y_delay: float = field(metadata=doc("s", "time from the X sample to the Y sample", read_only=True))
    adc_max_counts: int = field(metadata=doc("counts", "full-scale ADC reading (10 bit)"))
    x_offset_counts: float = field(metadata=doc("counts", "X reading error at the plate centre"))
    y_offset_counts: float = field(metadata=doc("counts", "Y reading error at the plate centre"))
    x_gain: float = field(metadata=doc("-", "X scale relative to full scale across w"))
    y_gain: float = field(metadata=doc("-", "Y scale relative to full scale across l"))
    noise_counts: float = field(metadata=doc("counts", "std of one ADC sample"))
    median_samples: int = field(metadata=doc("-", "ADC samples per coordinate, median taken"))
    pressure_counts: float = field(metadata=doc("counts", "pressure reading with the ball on"))
    pressure_noise_counts: float = field(metadata=doc("counts", "std of the pressure reading"))
    touch_threshold_counts: float = field(metadata=doc("counts", "pressure that counts as touch"))

    def __post_init__(self) -> None:
        check_values(
            "touchscreen",
            self,
            positive=("rate", "x_to_y_delay", "adc_max_counts", "x_gain", "y_gain", "median_samples"),
            non_negative=("noise_counts", "pressure_counts", "pressure_noise_counts", "touch_threshold_counts"),
        )
        if self.x_to_y_delay >= 1.0 / self.rate:
            raise ValueError(f"touchscreen.x_to_y_delay ({self.x_to_y_delay} s) must be shorter than a cycle (1/rate)")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> TouchscreenConfig:
        return from_mapping(cls, "touchscreen", values)


@dataclass(frozen=True)
class ImuConfig:
    """MPU6050: gyro +-250 deg/s, accelerometer +-2 g, digital low-pass ~42 Hz."""

    rate: float = field(metadata=doc("Hz", "IMU samples per second", read_only=True))
    gyro_lsb_per_dps: float = field(metadata=doc("LSB/(deg/s)", "gyro scale (+-250 deg/s range)"))
    accel_lsb_per_g: float = field(metadata=doc("LSB/g", "accelerometer scale (+-2 g range)"))
    lowpass_cutoff: float = field(metadata=doc("Hz", "first-order low-pass (the DLPF) cut-off"))
    gyro_noise_std: float = field(metadata=doc("rad/s", "white noise on each gyro sample"))
    accel_noise_std: float = field(metadata=doc("m/s^2", "white noise on each accel sample"))
    gyro_bias: tuple[float, float, float] = field(metadata=doc("rad/s", "gyro bias left after calibration, x y z"))
    accel_bias: tuple[float, float, float] = field(metadata=doc("m/s^2", "accelerometer bias, x y z"))
    mount_position: tuple[float, float, float] = field(
        metadata=doc("m", "IMU position from the plate's pivot, plate frame")
    )

    def __post_init__(self) -> None:
        check_values(
            "imu",
            self,
            positive=("rate", "gyro_lsb_per_dps", "accel_lsb_per_g", "lowpass_cutoff"),
            non_negative=("gyro_noise_std", "accel_noise_std"),
        )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> ImuConfig:
        return from_mapping(cls, "imu", values)

    @property
    def gyro_full_scale(self) -> float:
        """[rad/s] the largest rate the 16-bit gyro register reads: faster reads as this."""
        return math.radians(REGISTER_RANGE[1] / self.gyro_lsb_per_dps)


def load_sensor_configs(path: str | Path | None = None, node: str = "simulator") -> tuple[TouchscreenConfig, ImuConfig]:
    """``touchscreen:`` and ``imu:`` from a ROS parameters file (``<node>: ros__parameters:``).

    The default is the installed ``share/pamplate_sim/config/simulator.yaml``, the copy of
    ``config/simulator.yaml`` where these values are written (once).
    """
    if path is None:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory("pamplate_sim")) / "config" / "simulator.yaml"
    with open(path) as stream:
        document = yaml.safe_load(stream)
    try:
        values = document[node_key(node)]["ros__parameters"]
        return TouchscreenConfig.from_mapping(values["touchscreen"]), ImuConfig.from_mapping(values["imu"])
    except (KeyError, TypeError):
        raise ValueError(f"{path}: expected '{node_key(node)}: ros__parameters:' with touchscreen: and imu:") from None
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None


@dataclass(frozen=True)
class TouchReading:
    x: np.ndarray  # (N,) [m], NaN where not touching
    y: np.ndarray  # (N,) [m], NaN where not touching
    x_raw: np.ndarray  # (N,) [counts], 0 where not touching
    y_raw: np.ndarray  # (N,) [counts], 0 where not touching
    pressure_raw: np.ndarray  # (N,) [counts], 0 where not touching
    touching: np.ndarray  # (N,) bool


class TouchscreenModel:
    """Counts = centre + gain * full scale * position / plate size + offset + noise, quantized.

    The metres are the driver's nominal calibration of those counts (full scale across
    the plate, zero at the centre), so offsets and gains show up as position errors.
    ``nonlinearity`` k (a number, (x, y), or (2, N); PlantEffects.touch_nonlinearity) bows
    the reading: position (1 + k (2 position / size)^2). ``ball=False``: nothing on the screen,
    never a touch (what the driver reports for a lifted ball).
    """

    def __init__(
        self, config: TouchscreenConfig, params: PlantParams, rng: np.random.Generator, n: int = 1, nonlinearity=0.0,
        ball: bool = True,
    ):
        self.config, self.params, self.rng, self.n, self.ball = config, params, rng, n, ball
        self._bow = _per_axis(nonlinearity, n)

    def _counts(self, position: np.ndarray, size, gain: float, offset: float) -> np.ndarray:
        c = self.config
        ideal = c.adc_max_counts / 2 + gain * c.adc_max_counts * position / size + offset
        samples = np.rint(ideal[:, None] + c.noise_counts * self.rng.standard_normal((self.n, c.median_samples)))
        # The median from a sort: np.median's own overhead showed in the real-time simulator's profile.
        ordered = np.sort(np.clip(samples, 0, c.adc_max_counts), axis=1)
        middle = (ordered[:, (c.median_samples - 1) // 2] + ordered[:, c.median_samples // 2]) / 2
        return middle.astype(np.int64)

    def to_metres(self, counts: np.ndarray, size) -> np.ndarray:
        """The nominal calibration: counts back to metres from the plate centre."""
        full = self.config.adc_max_counts
        return (np.asarray(counts, dtype=float) - full / 2) / full * size

    def sample(self, state_at_x: np.ndarray, state_at_y: np.ndarray) -> TouchReading:
        """Read X from ``state_at_x`` and Y (and the pressure) from ``state_at_y``, both (N, 10)."""
        c, p = self.config, self.params
        x, y = state_at_x[:, 0], state_at_y[:, 2]
        x = x * (1.0 + self._bow[0] * (2.0 * x / p.plate_width) ** 2)
        y = y * (1.0 + self._bow[1] * (2.0 * y / p.plate_length) ** 2)
        x_raw = self._counts(x, p.plate_width, c.x_gain, c.x_offset_counts)
        y_raw = self._counts(y, p.plate_length, c.y_gain, c.y_offset_counts)
        on = ball_on_plate(state_at_x, p) & ball_on_plate(state_at_y, p) & self.ball
        pressure = np.rint(c.pressure_counts + c.pressure_noise_counts * self.rng.standard_normal(self.n))
        pressure = np.where(on, np.clip(pressure, 0, c.adc_max_counts), 0).astype(np.int64)
        touching = on & (pressure > c.touch_threshold_counts)
        x_raw, y_raw, pressure = (np.where(touching, v, 0) for v in (x_raw, y_raw, pressure))
        x = np.where(touching, self.to_metres(x_raw, p.plate_width), np.nan)
        y = np.where(touching, self.to_metres(y_raw, p.plate_length), np.nan)
        return TouchReading(x, y, x_raw, y_raw, pressure, touching)


@dataclass(frozen=True)
class ImuReading:
    gyro: np.ndarray  # (N, 3) [rad/s]
    accel: np.ndarray  # (N, 3) [m/s^2], specific force


def plate_angular_velocity(state: np.ndarray) -> np.ndarray:
    """Plate angular velocity (N, 3) in the plate frame [rad/s].

    Orientation: R = R_y(-theta_x) R_x(theta_y) (tilt about y raises +x, then about x
    raises +y), so omega = (theta_y_dot, -theta_x_dot cos(theta_y), theta_x_dot sin(theta_y)).
    """
    rate_x, ang_y, rate_y = state[:, 5], state[:, 6], state[:, 7]
    return np.stack([rate_y, -rate_x * np.cos(ang_y), rate_x * np.sin(ang_y)], axis=1)


def plate_angular_acceleration(state: np.ndarray, state_dot: np.ndarray) -> np.ndarray:
    """Time derivative of :func:`plate_angular_velocity` (N, 3) [rad/s^2]."""
    rate_x, ang_y, rate_y = state[:, 5], state[:, 6], state[:, 7]
    acc_x, acc_y = state_dot[:, 5], state_dot[:, 7]
    c, s = np.cos(ang_y), np.sin(ang_y)
    return np.stack([acc_y, -acc_x * c + rate_x * rate_y * s, acc_x * s + rate_x * rate_y * c], axis=1)


def specific_force(state: np.ndarray, state_dot: np.ndarray, gravity, mount: np.ndarray) -> np.ndarray:
    """What an accelerometer at ``mount`` (plate frame, from the fixed pivot) reads (N, 3) [m/s^2]."""
    ang_x, ang_y = state[:, 4], state[:, 6]
    g = np.asarray(gravity)
    up = np.stack([np.sin(ang_x), np.sin(ang_y) * np.cos(ang_x), np.cos(ang_y) * np.cos(ang_x)], axis=1)
    omega = plate_angular_velocity(state)
    alpha = plate_angular_acceleration(state, state_dot)
    mount = np.asarray(mount)
    motion = _cross(alpha, mount) + _cross(omega, _cross(omega, mount))
    return g[..., None] * up + motion


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of rows (N, 3) and (3,) or (N, 3): np.cross's axis handling cost ten times this
    arithmetic for one plant (it showed in the real-time simulator's profile)."""
    a1, a2, a3, b1, b2, b3 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1], axis=-1)


class ImuModel:
    """Gyro and accelerometer: kinematics, first-order low-pass, bias, noise, LSB quantization, range.

    ``gyro_scale`` s (a number, (x, y) or (2, N); PlantEffects.gyro_scale): the gyro's
    x and y read (1 + s) times the rate.
    """

    def __init__(
        self, config: ImuConfig, params: PlantParams, rng: np.random.Generator, n: int = 1, gyro_scale=0.0
    ):
        self.config, self.params, self.rng, self.n = config, params, rng, n
        self.set_gyro_scale(gyro_scale)
        self._gyro_scale = config.gyro_lsb_per_dps * 180.0 / math.pi  # LSB per rad/s
        self._accel_scale = config.accel_lsb_per_g / STANDARD_GRAVITY  # LSB per m/s^2
        self.reset()

    def set_gyro_scale(self, gyro_scale) -> None:
        """The gyro's x and y read (1 + ``gyro_scale``) times the rate from now on."""
        scale = np.ones((self.n, 3))
        scale[:, :2] += _per_axis(gyro_scale, self.n).T
        self._gyro_gain = scale

    def reset(self) -> None:
        """Forget the low-pass state (the next sample starts the filter afresh)."""
        self._filtered: tuple[np.ndarray, np.ndarray] | None = None

    def sample(self, state: np.ndarray, state_dot: np.ndarray, dt: float) -> ImuReading:
        """One sample; ``dt`` [s] is the time since the previous one (for the low-pass)."""
        c = self.config
        gyro = plate_angular_velocity(state) * self._gyro_gain
        accel = specific_force(state, state_dot, self.params.gravity, np.asarray(c.mount_position))
        if self._filtered is None:
            self._filtered = (gyro, accel)
        else:
            blend = 1.0 - math.exp(-2.0 * math.pi * c.lowpass_cutoff * dt)
            old_gyro, old_accel = self._filtered
            self._filtered = (old_gyro + blend * (gyro - old_gyro), old_accel + blend * (accel - old_accel))
        gyro, accel = self._filtered
        gyro = gyro + np.asarray(c.gyro_bias) + c.gyro_noise_std * self.rng.standard_normal((self.n, 3))
        accel = accel + np.asarray(c.accel_bias) + c.accel_noise_std * self.rng.standard_normal((self.n, 3))
        return ImuReading(_quantize(gyro, self._gyro_scale), _quantize(accel, self._accel_scale))


def _per_axis(value, n: int) -> np.ndarray:
    """A number, a pair (x, y) or an array (2, N) as (2, N)."""
    value = np.asarray(value, dtype=float)
    return np.broadcast_to(value if value.ndim == 2 else value.reshape(-1, 1), (2, n))


def _quantize(value: np.ndarray, lsb_per_unit: float) -> np.ndarray:
    """Round to the 16-bit register's LSB and saturate at its range, back in SI units."""
    return np.clip(np.rint(value * lsb_per_unit), *REGISTER_RANGE) / lsb_per_unit
