"""Physically plausible ranges of the plant's and the simulator's parameters (no ROS).

Declared in each parameter's descriptor (``ros2 param describe`` shows them) and enforced
at start-up and on ``ros2 param set``. They bound what a rig of this kind can be (a ball
on a plate tilted by pneumatic muscles), wide enough for any such rig, narrow enough that
a typo by orders of magnitude is refused. Limits that depend on another parameter are
checked by the functions below.
"""

from __future__ import annotations

from collections.abc import Mapping

from pamplate_runtime.config import Range

from pamplate_sim.batch import MAX_STEP

#: RK4 on the valve lag dp' = -dp / tau is stable while step / tau < 2.79; at 2 steps per
#: tau the lag's decay per step is off by 0.04 % (R(-0.5) = 0.60677 against e^-0.5 = 0.60653).
STEPS_PER_VALVE_TIME_CONSTANT = 2.0

PLANT = {
    "plant.ball_mass": Range(1e-3, 2.0),  # [kg] a 6 mm steel ball to a 2 kg one
    "plant.ball_radius": Range(1e-3, 0.1),  # [m]
    "plant.plate_mass": Range(0.05, 50.0),  # [kg]
    "plant.plate_width": Range(0.05, 2.0),  # [m]
    "plant.plate_length": Range(0.05, 2.0),  # [m]
    "plant.gravity": Range(9.7, 9.9),  # [m/s^2] anywhere on the Earth's surface (9.76-9.83)
    "plant.muscle_diameter": Range(1e-3, 0.1),  # [m] Festo DMSP: 5-40 mm
    "plant.braid_angle": Range(0.05, 1.5),  # [rad] below pi/2
    "plant.initial_contraction": Range(0.0, 0.5),  # [-] muscles contract at most 25-30 %
    "plant.lever_arm": Range(0.01, 1.0),  # [m]
    "plant.valve_gain_x": Range(1e3, 1e7),  # [Pa/V] 0.01-100 bar per volt
    "plant.valve_gain_y": Range(1e3, 1e7),  # [Pa/V]
    "plant.valve_time_constant": Range(1e-4, 10.0),  # [s] and >= 2 integration steps (simulator)
    "plant.valve_neutral_voltage": Range(-10.0, 24.0),  # [V] analogue valve inputs: 0-10 V, +-10 V, 24 V
    "plant.valve_min_voltage": Range(-10.0, 24.0),  # [V]
    "plant.valve_max_voltage": Range(-10.0, 24.0),  # [V]
    "plant.pressure_difference_limit": Range(1e4, 2e6),  # [Pa] 0.1-20 bar supply
    "plant.muscle_stiffness_x": Range(0.0, 1e4),  # [N m/rad] 0 (the paper's model) to 50x Tondu-Lopez at 6 bar
    "plant.muscle_stiffness_y": Range(0.0, 1e4),  # [N m/rad]
}

SIMULATOR = {
    "real_time_factor": Range(0.0, 100.0),  # [-]
    "integration_step": Range(1e-5, MAX_STEP),  # [s]
    "command_timeout": Range(1e-3, 1.0),  # [s] the firmware's watchdog: 20-1000 ms
    "command_max_age": Range(1e-3, 1.0),  # [s] as the driver's commands.max_age
    "lockstep_period": Range(1e-4, 0.1),  # [s] the controller's period: 10 Hz to 10 kHz
    "lockstep_timeout": Range(0.01, 600.0),  # [s] wall time a stalled controller is waited for
    "diagnostics_period": Range(0.01, 60.0),  # [s]
    "seed": Range(-1, 2**63 - 1),  # [-]
    "randomize_seed": Range(-1, 2**63 - 1),  # [-]
    "initial_x": Range(-1.0, 1.0),  # [m] and on the plate (the rig checks)
    "initial_y": Range(-1.0, 1.0),  # [m]
    "touchscreen.rate": Range(1.0, 2000.0),  # [Hz]
    "touchscreen.x_to_y_delay": Range(1e-5, 0.1),  # [s] and below 1/rate
    "touchscreen.adc_max_counts": Range(255, 65535),  # [counts] 8 to 16 bit
    "touchscreen.x_offset_counts": Range(-1000.0, 1000.0),  # [counts]
    "touchscreen.y_offset_counts": Range(-1000.0, 1000.0),  # [counts]
    "touchscreen.x_gain": Range(0.5, 2.0),  # [-]
    "touchscreen.y_gain": Range(0.5, 2.0),  # [-]
    "touchscreen.noise_counts": Range(0.0, 100.0),  # [counts]
    "touchscreen.median_samples": Range(1, 99),  # [-]
    "touchscreen.pressure_counts": Range(0.0, 65535.0),  # [counts]
    "touchscreen.pressure_noise_counts": Range(0.0, 1000.0),  # [counts]
    "touchscreen.touch_threshold_counts": Range(0.0, 65535.0),  # [counts]
    "imu.rate": Range(1.0, 8000.0),  # [Hz] the MPU6050's fastest output
    "imu.gyro_lsb_per_dps": Range(1.0, 1000.0),  # [LSB/(deg/s)] MPU6050: 16.4-131
    "imu.accel_lsb_per_g": Range(100.0, 100000.0),  # [LSB/g] MPU6050: 2048-16384
    "imu.lowpass_cutoff": Range(1.0, 1000.0),  # [Hz]
    "imu.gyro_noise_std": Range(0.0, 1.0),  # [rad/s]
    "imu.accel_noise_std": Range(0.0, 10.0),  # [m/s^2]
    "imu.gyro_bias": Range(-0.5, 0.5),  # [rad/s] each axis
    "imu.accel_bias": Range(-5.0, 5.0),  # [m/s^2] each axis
    "imu.mount_position": Range(-1.0, 1.0),  # [m] each axis
}


#: The parameters :func:`check_valve_step` reads.
VALVE_STEP = ("plant.valve_time_constant", "integration_step")


def check_valve_step(values: Mapping[str, float]) -> None:
    """ValueError unless the integrator resolves the valve lag (else the simulator goes NaN)."""
    valve_time_constant, integration_step = (values[name] for name in VALVE_STEP)
    shortest = STEPS_PER_VALVE_TIME_CONSTANT * integration_step
    if not valve_time_constant >= shortest:
        raise ValueError(
            f"plant.valve_time_constant ({valve_time_constant:g} s) must be at least "
            f"{STEPS_PER_VALVE_TIME_CONSTANT:g} x integration_step = {shortest:g} s: the integrator cannot resolve a "
            "faster valve (lower integration_step to simulate it)"
        )
