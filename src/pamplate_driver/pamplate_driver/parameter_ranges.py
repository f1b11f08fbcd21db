"""Plausible ranges of the driver's parameters (no ROS): declared in the descriptors and
enforced at start-up and on ``ros2 param set``, as the simulator's and the controller's."""

from __future__ import annotations

from pamplate_runtime.config import Range

from pamplate_driver.calibration import ADC_MAX

DRIVER = {
    "serial.baud": Range(300, 4_000_000),  # [bit/s] the Mega's USB serial
    "serial.reconnect_period": Range(0.01, 60.0),  # [s]
    # [s] longer than the stock bootloader's 0.835 s wait after the port-open reset: a
    # HELLO_REQUEST within it holds the board in the bootloader (docs/protocol.md)
    "serial.hello_timeout": Range(1.0, 60.0),
    "serial.silence_timeout": Range(0.01, 60.0),  # [s]
    "commands.host_timeout": Range(1e-3, 1.0),  # [s] and below firmware_timeout
    "commands.firmware_timeout": Range(0.02, 1.0),  # [s] what the firmware accepts
    "commands.max_age": Range(1e-3, 1.0),  # [s]
    "touchscreen.corner_x": Range(-1.0, 1.0),  # [m] each mark
    "touchscreen.corner_y": Range(-1.0, 1.0),  # [m]
    "touchscreen.corner_x_raw": Range(0.0, ADC_MAX),  # [ADC counts]
    "touchscreen.corner_y_raw": Range(0.0, ADC_MAX),  # [ADC counts]
    "touchscreen.pressure_threshold": Range(1, ADC_MAX),  # [ADC counts]
    "imu.gyro_scale": Range(1e-6, 1e-2),  # [rad/s per LSB] MPU6050: 1.33e-4 (+-250 deg/s) to 1.06e-3
    "imu.gyro_bias": Range(-32768.0, 32767.0),  # [LSB] each axis, a 16-bit reading
    "imu.accel_scale": Range(1e-5, 1e-2),  # [m/s^2 per LSB] MPU6050: 5.99e-4 (+-2 g) to 4.79e-3
}
