"""Closed loop against the nonlinear batch simulator, sensor models and estimator in the loop.

Margins are stated against what the benchmark measures (bench/bench_control.py):
settling about 1.5 s from 10 cm, circle RMS error about 1 mm.
"""

from dataclasses import replace

import numpy as np
import pytest
from pamplate_control.closed_loop import Delay, run_rig
from pamplate_control.config import load_controller_config
from pamplate_control.failsafe import MODE_ACTIVE, MODE_FAILSAFE
from pamplate_control.trajectories import Center, Circle, Transition
from pamplate_sim.plant import load_plant_params
from pamplate_sim.sensors import load_sensor_configs
from ros_processes import CONFIG

PARAMS = load_plant_params(CONFIG / "plant.yaml")
TOUCH, IMU = load_sensor_configs(CONFIG / "simulator.yaml")
CONTROLLER = load_controller_config(CONFIG / "controller.yaml")


def offset(x, y):
    x0 = np.zeros(10)
    x0[0], x0[2] = x, y
    return x0


def on(circle):
    """The state (10,) at the circle's start: its position and velocity."""
    x0 = np.zeros(10)
    x0[[0, 2]], x0[[1, 3]] = circle.sample(0.0)[:2]
    return x0


def error(run):
    return np.hypot(*np.moveaxis(run.states[:, :, [0, 2]] - run.references, -1, 0))


def test_from_ten_centimetres_the_ball_stays_on_and_settles():
    run = run_rig(PARAMS, CONTROLLER, TOUCH, IMU, [offset(0.1, 0.0), offset(-0.07, 0.07)], 4.0, seed=1)
    assert not run.left_plate.any()
    e = error(run)
    after = run.t >= 3.0  # target 2.0 s (benchmark), margin 1 s
    assert e[after].max() < 0.005, e[after].max(axis=0)
    assert np.all(run.modes[run.t > 0.2] == MODE_ACTIVE)


def test_circle_is_tracked():
    circle = Transition(Center(), 0.0, Circle(0.0, 0.0, 0.1, 10.0), 2.0)
    run = run_rig(PARAMS, CONTROLLER, TOUCH, IMU, offset(0.0, 0.0), 14.0, circle, seed=2)
    assert not run.left_plate.any()
    e = error(run)[run.t >= 4.0, 0]
    assert np.sqrt(np.mean(e**2)) < 0.004  # target 5 mm; measured about 1 mm
    assert e.max() < 0.008


def test_feedforward_reduces_the_tracking_error():
    circle = Circle(0.0, 0.0, 0.1, 5.0)
    start = offset(0.1, 0.0)
    runs = [
        run_rig(PARAMS, replace(CONTROLLER, feedforward=ff), TOUCH, IMU, start, 8.0, circle, seed=3)
        for ff in (True, False)
    ]
    with_ff, without = (np.sqrt(np.mean(error(r)[r.t >= 3.0] ** 2)) for r in runs)
    assert with_ff < 0.5 * without, (with_ff, without)


def test_robust_to_plant_parameter_errors():
    varied = [
        replace(PARAMS, ball_mass=PARAMS.ball_mass * 1.3),
        PARAMS.with_valve_gains(PARAMS.valve_gain_x * 0.7),
        replace(PARAMS, valve_time_constant=PARAMS.valve_time_constant * 1.5),
    ]
    run = run_rig(PARAMS, CONTROLLER, TOUCH, IMU, [offset(0.08, -0.05)] * 3, 5.0, seed=4, plant_params=varied)
    assert not run.left_plate.any()
    assert error(run)[run.t >= 4.0].max() < 0.006


def test_lifted_ball_goes_neutral_and_the_loop_takes_it_back_when_put_down():
    def lift(t, plant):
        if 1.0 <= t < 1.5:  # off the plate: the screen reports no touch; hold it level at rest
            state = plant.state[0].copy()
            state[0] = 0.5
            plant.set_state(state[None])
        elif 1.5 <= t < 1.51:
            plant.set_state(offset(0.05, 0.0)[None])

    run = run_rig(PARAMS, CONTROLLER, TOUCH, IMU, offset(0.0, 0.0), 5.0, disturb=lift, seed=5)
    lifted = (run.t > 1.05) & (run.t < 1.5)
    assert np.all(run.modes[lifted] == MODE_FAILSAFE)
    np.testing.assert_array_equal(run.voltages[lifted], PARAMS.valve_neutral_voltage)
    assert np.all(run.modes[run.t > 1.8] == MODE_ACTIVE)
    assert error(run)[run.t >= 4.5].max() < 0.005


def test_stable_with_transport_delays():
    # Samples reach the controller 8 ms after their instant, commands act 2 ms after the
    # step: the estimator retrodicts each sample with the commands really held since.
    run = run_rig(
        PARAMS, CONTROLLER, TOUCH, IMU, offset(0.08, -0.05), 4.0, seed=6, sensor_delay=0.008, command_delay=0.002
    )
    assert not run.left_plate.any()
    assert error(run)[run.t >= 3.0].max() < 0.005
    late = run.voltages[run.t >= 3.0, 0] - PARAMS.valve_neutral_voltage
    assert np.abs(late).max() < 2.0  # no limit cycle between the valve's end stops


def test_a_command_delay_just_short_of_whole_periods_tracks_as_well_as_one_just_past():
    # Designed for 9.97 ms (randomised plant 128's mean delay), a command begins to act 0.03 ms,
    # less than the filter's time quantum, before the period two periods on; the filter must
    # still undo the commands held over each late sample's age (docs/control.md, "A command
    # held for less than 0.1 ms"). A delay.command of exactly 0.01 s falls either side by
    # floating-point rounding. On this plate (a spring of 60 N m/rad, plant 128's delays)
    # without that: 6.6 mm RMS against 0.37 mm (measured).
    design = PARAMS.with_springs(60.0)
    told = [replace(CONTROLLER, delay=replace(CONTROLLER.delay, command=d)) for d in (0.00997, 0.01003)]
    circle = Circle(0.0, 0.0, 0.1, 10.0)
    start = on(circle)
    run = run_rig(design, told, TOUCH, IMU, [start] * 2, 6.0, circle, seed=8,
                  command_delay=Delay(0.0099, 0.0002), sensor_delay=0.0036)
    assert not run.left_plate.any()
    short, past = np.sqrt(np.mean(error(run)[run.t >= 2.0] ** 2, axis=0))
    assert short < 1.5 * past + 0.5e-3, (short, past)


def test_each_plant_runs_the_controller_given_for_it():
    # One controller per plant (bench_robustness.py --design-delay own, --identified): plant i
    # of the mixed batch runs exactly as in a batch where every plant has controller i.
    told = [replace(CONTROLLER, delay=replace(CONTROLLER.delay, command=d)) for d in (0.0, 0.02)]
    designs = [PARAMS, PARAMS.with_valve_gains(1.3 * PARAMS.valve_gain_x)]
    start = [offset(0.05, 0.0)] * 2
    mixed = run_rig(PARAMS, told, TOUCH, IMU, start, 1.0, seed=7, command_delay=0.02, designs=designs)
    for i, (config, design) in enumerate(zip(told, designs, strict=True)):
        alone = run_rig(design, config, TOUCH, IMU, start, 1.0, seed=7, command_delay=0.02, plant_params=[PARAMS] * 2)
        np.testing.assert_array_equal(mixed.voltages[:, i], alone.voltages[:, i])
    assert not np.array_equal(mixed.voltages[:, 0], mixed.voltages[:, 1])
    with pytest.raises(ValueError, match="one controller config or 2"):
        run_rig(PARAMS, told[:1], TOUCH, IMU, start, 1.0)
    with pytest.raises(ValueError, match="2 designs"):
        run_rig(PARAMS, CONTROLLER, TOUCH, IMU, start, 1.0, designs=designs[:1])


def test_a_stalled_plant_process_is_ridden_out():
    """0.2 s in which no sample leaves the plant and no command reaches it (a starved
    simulator or driver): the samples of the gap arrive in a burst, the held command
    gives way to neutral after the watchdog, and the loop recovers on its own. (At
    0.3 s the ball still stays on, with excursions up to about 55 mm.)"""
    circle = Circle(0.0, 0.0, 0.1, 10.0)
    start = on(circle)
    run = run_rig(PARAMS, CONTROLLER, TOUCH, IMU, [offset(0.0, 0.0), start] * 2, 4.0, [Center(), circle] * 2,
                  seed=4, stall=(1.5, 0.2))
    assert not run.left_plate.any()
    e = error(run)
    assert e[run.t > 1.5].max() < 0.05  # measured up to about 22 mm
    assert e[run.t > 3.5].max() < 0.005
    stalled = (run.t > 1.65) & (run.t < 1.7)
    assert np.all(run.modes[stalled] == MODE_FAILSAFE)  # stale sensors: neutral valves
    assert np.all(run.modes[run.t > 2.5] == MODE_ACTIVE)


def test_a_stale_gyro_calibration_leaves_no_ball_offset():
    # 2 deg/s of gyro bias (the sensor warmed up since its calibration): taken as plate
    # rate, it left the ball about 9 mm off centre before the bias was estimated.
    bias = np.deg2rad(2.0)
    imu = replace(IMU, gyro_bias=(bias, -bias, 0.0))
    run = run_rig(PARAMS, CONTROLLER, TOUCH, imu, offset(0.1, 0.0), 6.0, seed=1)
    assert not run.left_plate.any()
    late = run.t >= 4.0
    assert error(run)[late, 0].mean() < 0.001
    np.testing.assert_allclose(run.gyro_biases[-1, 0], (bias, -bias), rtol=0.1)
