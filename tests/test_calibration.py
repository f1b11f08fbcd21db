"""Raw to SI: the touchscreen's affine map from four marks, the MPU6050 scales, and
the validation of the calibration parameters."""

import math

import numpy as np
import pytest
import yaml
from pamplate_driver.calibration import (
    ImuCalibration,
    TouchscreenCalibration,
    as_parameters,
    fit_residual,
    gyro_bias,
)
from pamplate_runtime.params_files import node_key
from ros_processes import CONFIG

MARKS_X = [-0.16, 0.16, 0.16, -0.16]
MARKS_Y = [-0.125, -0.125, 0.125, 0.125]


def driver_yaml():
    return yaml.safe_load((CONFIG / "driver.yaml").read_text())[node_key("driver")]["ros__parameters"]


def test_the_shipped_calibration_is_valid_and_is_the_nominal_map():
    touch = TouchscreenCalibration.from_mapping(driver_yaml()["touchscreen"])
    imu = ImuCalibration.from_mapping(driver_yaml()["imu"])
    # Nominal: 511.5 counts at the centre, full scale (1023) across the 0.36 x 0.29 m plate.
    assert touch.to_metres(511.5, 511.5) == pytest.approx((0.0, 0.0), abs=1e-5)
    assert touch.to_metres(1023, 0) == pytest.approx((0.18, -0.145), abs=1e-4)
    assert imu.angular_velocity((131, 0, -131)) == pytest.approx((math.radians(1), 0, -math.radians(1)), rel=1e-6)
    assert imu.linear_acceleration((0, 0, 16384)) == pytest.approx((0, 0, 9.80665))


def test_a_rotated_scaled_shifted_screen_is_fitted_exactly():
    # A screen mounted 3 degrees rotated, with its own gains and offsets: raw = A metres + b.
    a = np.array([[2800.0, 150.0], [-140.0, -3300.0]])
    b = np.array([505.0, 520.0])
    raw = np.array([a @ (x, y) + b for x, y in zip(MARKS_X, MARKS_Y, strict=True)])
    touch = TouchscreenCalibration(tuple(raw[:, 0]), tuple(raw[:, 1]), tuple(MARKS_X), tuple(MARKS_Y), 100)
    assert fit_residual(touch) < 1e-9
    for point in [(0.0, 0.0), (0.1, -0.05), (-0.17, 0.14)]:
        x_raw, y_raw = a @ point + b
        assert touch.to_metres(x_raw, y_raw) == pytest.approx(point, abs=1e-9)


def test_least_squares_spreads_a_bad_mark_over_the_fit():
    values = {**driver_yaml()["touchscreen"]}
    values["corner_x_raw"] = [56.83 + 9, 966.17, 966.17, 56.83]  # one reading 9 counts off (3 mm)
    touch = TouchscreenCalibration.from_mapping(values)
    assert 0.5e-3 < fit_residual(touch) < 3.2e-3


@pytest.mark.parametrize("name, value, message", [
    ("corner_x_raw", [100.0, 100.0, 100.0, 100.0], "do not span"),
    ("corner_x_raw", [1.0, 2.0, 3.0], "4 finite numbers"),
    ("corner_y", [0.1, 0.1, float("nan"), 0.1], "touchscreen.corner_y"),
    ("pressure_threshold", 0, "touchscreen.pressure_threshold"),
    ("pressure_threshold", 2.5, "touchscreen.pressure_threshold"),
])
def test_bad_touchscreen_parameters_are_refused_by_name(name, value, message):
    values = {**driver_yaml()["touchscreen"], name: value}
    with pytest.raises(ValueError, match=message):
        TouchscreenCalibration.from_mapping(values)


@pytest.mark.parametrize("name, value", [("gyro_scale", -1.0), ("gyro_bias", [0.0, 1.0]), ("accel_scale", "x")])
def test_bad_imu_parameters_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=f"imu.{name}"):
        ImuCalibration.from_mapping({**driver_yaml()["imu"], name: value})


def test_gyro_bias_is_removed_and_the_rate_has_the_reading_sign():
    rng = np.random.default_rng(3)
    still = np.array([12.8, -12.8, 0.4]) + 5.0 * rng.standard_normal((400, 3))
    bias = gyro_bias(np.rint(still))
    assert bias == pytest.approx((12.8, -12.8, 0.4), abs=0.8)
    imu = ImuCalibration.from_mapping({**driver_yaml()["imu"], "gyro_bias": list(bias)})
    rate = imu.angular_velocity((round(bias[0]) + 131, round(bias[1]), round(bias[2]) - 262))
    assert rate == pytest.approx((math.radians(1), 0, -math.radians(2)), abs=math.radians(0.01))
    with pytest.raises(ValueError):
        gyro_bias(np.zeros((0, 3)))


def test_as_parameters_round_trips():
    touch = TouchscreenCalibration.from_mapping(driver_yaml()["touchscreen"])
    assert TouchscreenCalibration.from_mapping(as_parameters(touch)) == touch
