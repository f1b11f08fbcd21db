"""Plausible ranges of the controller's and the reference node's parameters (no ROS).

Declared in the descriptors, enforced at start-up and on ``ros2 param set``, and by the
configs built from YAML offline (:func:`check`). Noise levels span several decades
around the rig's; a value orders of magnitude off is a typo, not a tuning.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pamplate_runtime.config import Range

#: Bryson's limits, of the LQR (``bryson.*``) and of the MPC (``mpc.bryson.*``).
BRYSON = {
    "position": Range(1e-4, 1.0),  # [m]
    "velocity": Range(1e-4, 10.0),  # [m/s]
    "angle": Range(1e-4, 1.0),  # [rad]
    "angular_rate": Range(1e-3, 100.0),  # [rad/s]
    "pressure_difference": Range(1.0, 2e6),  # [Pa]
    "voltage": Range(1e-3, 10.0),  # [V]
}

CONTROLLER = {
    "rate": Range(10.0, 1000.0),  # [Hz] the valves' bandwidth to the estimator's 0.1 ms time step
    **{f"{group}.{name}": limit for group in ("bryson", "mpc.bryson") for name, limit in BRYSON.items()},
    "lqr.q": Range(-1e12, 1e12),  # entries (Q itself: symmetric positive semidefinite)
    "lqr.r": Range(-1e12, 1e12),  # [1/V^2] entries (R itself: symmetric positive definite)
    "estimator.touch_position": Range(1e-6, 0.1),  # [m]
    "estimator.gyro_rate": Range(1e-6, 1.0),  # [rad/s]
    "estimator.accelerometer": Range(1e-5, 10.0),  # [m/s^2]
    "estimator.ball_acceleration": Range(1e-6, 100.0),  # [m/s^2/sqrt(Hz)]
    "estimator.plate_angular_acceleration": Range(1e-6, 1000.0),  # [rad/s^2/sqrt(Hz)]
    "estimator.pressure_rate": Range(1e-3, 1e8),  # [Pa/s/sqrt(Hz)]
    "estimator.gyro_bias_drift": Range(1e-9, 1.0),  # [rad/s/sqrt(s)]
    "estimator.initial_position": Range(1e-6, 1.0),  # [m]
    "estimator.initial_velocity": Range(1e-6, 10.0),  # [m/s]
    "estimator.initial_angle": Range(1e-6, 1.0),  # [rad]
    "estimator.initial_angular_rate": Range(1e-6, 100.0),  # [rad/s]
    "estimator.initial_pressure_difference": Range(1.0, 1e7),  # [Pa]
    "estimator.initial_gyro_bias": Range(1e-6, 1.0),  # [rad/s]
    "estimator.imu_delay": Range(0.0, 0.05),  # [s] a DLPF at 3 Hz or faster
    # [s] at most the estimator's tables (config.check_sample_ages: timeout + imu_delay)
    "failsafe.touchscreen_timeout": Range(1e-3, 0.4),
    "failsafe.imu_timeout": Range(1e-3, 0.4),
    "failsafe.warmup": Range(1e-3, 10.0),  # [s]
    "failsafe.reference_timeout": Range(1e-3, 10.0),  # [s]
    "failsafe.position_jump": Range(1e-3, 0.5),  # [m]
    "failsafe.reference_edge_margin": Range(0.0, 0.5),  # [m] and below half the plate
    "failsafe.max_plate_angle": Range(1e-3, 0.5),  # [rad]
    "delay.command": Range(0.0, 0.1),  # [s] control_loop.MAX_DELAY: the command history
    "delay.sensor": Range(0.0, 0.1),  # [s]
    "valve.dead_band": Range(0.0, 1.0),  # [V] a tenth of the valve's 5 V span
    "valve.dead_band_smoothing": Range(0.0, 1.0),  # [V]
    "valve.hysteresis": Range(0.0, 1.0e5),  # [Pa] a sixth of the supply's pressure difference
    "valve.hysteresis_width": Range(1.0e2, 1.0e6),  # [Pa]
    "disturbance.level_drift": Range(0.0, 10.0),  # [rad/sqrt(s)] 0: not estimated
    "disturbance.input_drift": Range(0.0, 10.0),  # [V/sqrt(s)]
    "disturbance.initial_level": Range(0.0, 0.5),  # [rad]
    "disturbance.initial_input": Range(0.0, 5.0),  # [V]
    "mpc.horizon": Range(1.0, 400.0),  # [periods] (a whole number; 2 s at 200 Hz)
    "mpc.max_angle": Range(1e-3, 0.5),  # [rad]
    "mpc.edge_margin": Range(0.0, 0.5),  # [m] and below half the plate
    "mpc.slew_rate": Range(0.0, 1e5),  # [V/s] 0: no limit
    "mpc.tail": Range(0.0, 2000.0),  # [periods] (a whole number; 10 s at 200 Hz) 0: none
    "mpc.tail_stride": Range(1.0, 400.0),  # [periods] (a whole number)
    "mpc.slack_weight": Range(1e-3, 1e9),  # [-]
    "mpc.tolerance": Range(1e-9, 1.0),  # [-]
    "mpc.time_budget": Range(1e-5, 1.0),  # [s]
    "excitation.amplitude": Range(0.0, 2.0),  # [V] 0: off; 2 V accelerates the plate at ~500 rad/s^2
    "excitation.bit_period": Range(1e-3, 10.0),  # [s]
    "excitation.start": Range(0.0, 3600.0),  # [s]
    "excitation.levels": Range(1, 64),  # [-] 1: binary
}

REFERENCE = {
    "rate": Range(1.0, 1000.0),  # [Hz]
    "center_x": Range(-1.0, 1.0),  # [m] and on the plate (feasibility check)
    "center_y": Range(-1.0, 1.0),  # [m]
    "transition_time": Range(0.01, 60.0),  # [s]
    "circle.radius": Range(0.0, 1.0),  # [m]
    "circle.period": Range(0.1, 3600.0),  # [s]
    "circle.direction": Range(-1, 1),  # [-] 1 or -1
    "figure8.amplitude_x": Range(0.0, 1.0),  # [m]
    "figure8.amplitude_y": Range(0.0, 1.0),  # [m]
    "figure8.period": Range(0.1, 3600.0),  # [s]
    "square.side": Range(0.0, 2.0),  # [m]
    "square.period": Range(0.1, 3600.0),  # [s]
    "limits.edge_margin": Range(0.0, 0.5),  # [m] and below half the plate
    "limits.max_plate_angle": Range(1e-3, 0.5),  # [rad]
    "limits.max_voltage": Range(1e-3, 10.0),  # [V]
    "limits.max_pressure_fraction": Range(1e-3, 1.0),  # [-]
}


def check(ranges: Mapping[str, Range], values: Mapping[str, Any], describe) -> None:
    """ValueError naming the first parameter of ``values`` outside its range; ``describe(name)``
    gives its (unit, description). A value of the wrong type is left to the config to name."""
    for name, value in values.items():
        if name in ranges and not isinstance(value, (bool, str)):
            try:
                ranges[name].check(name, value, describe(name)[0])
            except TypeError:
                continue
