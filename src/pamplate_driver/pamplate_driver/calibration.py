"""Raw sensor values to SI units: the touchscreen map and the MPU6050 scales.

No ROS here. The touchscreen map is affine, ``[x, y] = M @ [x_raw, y_raw, 1]``,
fitted by least squares to the raw readings at four marked points near the corners
(their plate coordinates are part of the calibration, so the marks can be anywhere
as long as they span the plate). The gyro is ``scale * (raw - bias)`` per axis, the
bias measured with the plate held still. The MPU6050 is mounted with its axes along
the plate's (x, y, z up), so chip axes are imu-frame axes (docs/driver.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any

import numpy as np

#: MPU6050 at +-250 deg/s: 131 LSB per deg/s.
GYRO_SCALE_250DPS = math.radians(1.0) / 131.0
#: MPU6050 at +-2 g: 16384 LSB per g (standard gravity: the chip's unit).
ACCEL_SCALE_2G = 9.80665 / 16384.0
ADC_MAX = 1023
CORNER_NAMES = ("-x,-y", "+x,-y", "+x,+y", "-x,+y")


def _meta(description: str, unit: str) -> dict[str, str]:
    return {"description": description, "unit": unit}


def _numbers(prefix: str, name: str, value: Any, length: int) -> tuple[float, ...]:
    try:
        numbers = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{prefix}.{name} must be a list of {length} numbers, got {value!r}") from None
    if len(numbers) != length or not all(math.isfinite(v) for v in numbers):
        raise ValueError(f"{prefix}.{name} must be {length} finite numbers, got {value!r}")
    return numbers


def _number(prefix: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{prefix}.{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class TouchscreenCalibration:
    """Parameters ``touchscreen.*``: calibration points and the touch threshold."""

    corner_x_raw: tuple[float, ...] = field(metadata=_meta(f"X reading at the marks {CORNER_NAMES}", "ADC counts"))
    corner_y_raw: tuple[float, ...] = field(metadata=_meta(f"Y reading at the marks {CORNER_NAMES}", "ADC counts"))
    corner_x: tuple[float, ...] = field(metadata=_meta("plate x of the four marks", "m"))
    corner_y: tuple[float, ...] = field(metadata=_meta("plate y of the four marks", "m"))
    pressure_threshold: int = field(metadata=_meta("pressure reading from which the ball touches", "ADC counts"))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> TouchscreenCalibration:
        p = "touchscreen"
        threshold = values["pressure_threshold"]
        if isinstance(threshold, bool) or not isinstance(threshold, int) or not 1 <= threshold <= ADC_MAX:
            raise ValueError(f"{p}.pressure_threshold must be an integer in 1..{ADC_MAX}, got {threshold!r}")
        calibration = cls(
            *(_numbers(p, n, values[n], 4) for n in ("corner_x_raw", "corner_y_raw", "corner_x", "corner_y")),
            pressure_threshold=threshold,
        )
        _ = calibration.matrix  # fit now: a degenerate set fails validation, not the first sample
        return calibration

    @cached_property
    def matrix(self) -> np.ndarray:
        """The 2x3 affine map, raw counts (with a 1) to metres."""
        return fit_affine(np.column_stack([self.corner_x_raw, self.corner_y_raw]),
                          np.column_stack([self.corner_x, self.corner_y]))

    def to_metres(self, x_raw: float, y_raw: float) -> tuple[float, float]:
        x, y = self.matrix @ np.array([x_raw, y_raw, 1.0])
        return float(x), float(y)


def fit_affine(raw: np.ndarray, metres: np.ndarray) -> np.ndarray:
    """Least-squares 2x3 M with metres ~ M @ [raw, 1]; ValueError if the points are degenerate."""
    design = np.column_stack([raw, np.ones(len(raw))])
    if np.linalg.matrix_rank(design) < 3:
        raise ValueError(
            "touchscreen: the calibration points do not span the plate (the raw readings are on one line)"
        )
    solution, *_ = np.linalg.lstsq(design, metres, rcond=None)
    matrix = solution.T
    if abs(np.linalg.det(matrix[:, :2])) < 1e-12:
        raise ValueError("touchscreen: the calibration map is degenerate (the marks are on one line)")
    return matrix


def fit_residual(calibration: TouchscreenCalibration) -> float:
    """Largest distance between a mark and where the fitted map puts its reading [m]."""
    return max(
        math.dist(calibration.to_metres(xr, yr), (x, y))
        for xr, yr, x, y in zip(calibration.corner_x_raw, calibration.corner_y_raw,
                                calibration.corner_x, calibration.corner_y, strict=True)
    )


@dataclass(frozen=True)
class ImuCalibration:
    """Parameters ``imu.*``: MPU6050 scales and the gyro bias."""

    gyro_scale: float = field(metadata=_meta("gyro sensitivity (131 LSB per deg/s at +-250 deg/s)", "rad/s per LSB"))
    gyro_bias: tuple[float, ...] = field(metadata=_meta("gyro reading at rest, x y z", "LSB"))
    accel_scale: float = field(metadata=_meta("accelerometer sensitivity (16384 LSB per g at +-2 g)", "m/s^2 per LSB"))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> ImuCalibration:
        calibration = cls(
            gyro_scale=_number("imu", "gyro_scale", values["gyro_scale"]),
            gyro_bias=_numbers("imu", "gyro_bias", values["gyro_bias"], 3),
            accel_scale=_number("imu", "accel_scale", values["accel_scale"]),
        )
        for name in ("gyro_scale", "accel_scale"):
            if getattr(calibration, name) <= 0:
                raise ValueError(f"imu.{name} must be positive, got {getattr(calibration, name)}")
        return calibration

    def angular_velocity(self, raw: Sequence[int]) -> tuple[float, float, float]:
        """[rad/s] in the imu frame."""
        return tuple(self.gyro_scale * (r - b) for r, b in zip(raw, self.gyro_bias, strict=True))

    def linear_acceleration(self, raw: Sequence[int]) -> tuple[float, float, float]:
        """[m/s^2] specific force in the imu frame."""
        return tuple(self.accel_scale * r for r in raw)


def gyro_bias(samples: np.ndarray) -> tuple[float, float, float]:
    """Mean raw gyro reading of (K, 3) samples taken at rest [LSB]."""
    samples = np.asarray(samples, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != 3 or len(samples) == 0:
        raise ValueError(f"need (K, 3) gyro samples, got shape {samples.shape}")
    return tuple(float(v) for v in samples.mean(axis=0))


def as_parameters(calibration: TouchscreenCalibration | ImuCalibration) -> dict[str, Any]:
    """The calibration as plain YAML values (lists, not tuples)."""
    return {f.name: list(v) if isinstance(v := getattr(calibration, f.name), tuple) else v
            for f in fields(calibration)}
