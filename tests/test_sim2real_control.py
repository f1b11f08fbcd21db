"""Offset-free and delay-robust control (issue 15, part 3) on the batch simulator."""

from dataclasses import replace

import numpy as np
import pytest
from pamplate_control.closed_loop import run_rig
from pamplate_control.config import build_loop, load_controller_config
from pamplate_control.control_loop import LoopDelays
from pamplate_control.estimator import DisturbanceConfig
from pamplate_control.robustness import closed_loop_matrix, spectral_radius
from pamplate_sim.effects import PlantEffects
from pamplate_sim.plant import load_plant_params
from pamplate_sim.sensors import load_sensor_configs
from ros_processes import CONFIG

PARAMS = load_plant_params(CONFIG / "plant.yaml")
TOUCH, IMU = load_sensor_configs(CONFIG / "simulator.yaml")
CONTROLLER = load_controller_config(CONFIG / "controller.yaml")
#: The disturbance states off.
WITHOUT_DISTURBANCES = replace(CONTROLLER, disturbance=DisturbanceConfig(0.0, 0.0, 0.0, 0.0))


def start(x):
    x0 = np.zeros(10)
    x0[0] = x
    return x0


def error(run):
    return np.hypot(*np.moveaxis(run.states[:, :, [0, 2]] - run.references, -1, 0))


def test_the_compensation_is_the_steady_state_of_the_disturbances():
    estimator = build_loop(PARAMS, CONTROLLER).estimator
    level, offset = np.array([0.01, -0.02]), np.array([0.3, -0.1])
    estimator._x[12:16] = np.concatenate([level, offset]) / estimator._scale[12:16]
    shift, u_shift = estimator.compensation()
    # a level offset is held by tilting the plate back (gravity then sees it level), against
    # the muscles' spring, which sees the tilt; a valve offset by its opposite
    np.testing.assert_allclose(shift[[4, 6]], -level, atol=1e-12)
    held = -np.array(PARAMS.springs) * level / PARAMS.torque_gain  # [Pa] K dp = k theta
    np.testing.assert_allclose(shift[[8, 9]], held, rtol=1e-9)
    np.testing.assert_allclose(np.delete(shift, [4, 6, 8, 9]), 0.0, atol=1e-9)
    np.testing.assert_allclose(u_shift, -offset + held / np.array(PARAMS.valve_gains), atol=1e-12)


def test_a_level_offset_and_a_torque_offset_leave_no_steady_state_error():
    # Plant 0: the plate 1 deg off level about both axes; plant 1: unequal muscles.
    # With the disturbances off the balls stay about 20 mm off (measured).
    level = np.deg2rad(1.0)
    effects = PlantEffects(level_offset=[[level, 0.0], [-level, 0.0]], torque_offset=[[0.0, 0.3], [0.0, -0.2]])
    run = run_rig(PARAMS, CONTROLLER, TOUCH, IMU, [start(0.05), start(0.05)], 5.0, seed=1, effects=effects)
    assert not run.left_plate.any()
    settled = error(run)[run.t >= 3.0]
    assert settled.mean(axis=0).max() < 0.0005, settled.mean(axis=0)


def test_disturbances_are_on_by_default_all_zero_are_off_and_a_partial_set_is_refused():
    assert build_loop(PARAMS, CONTROLLER).estimator.size == 16
    assert build_loop(PARAMS, WITHOUT_DISTURBANCES).estimator.size == 12
    with pytest.raises(ValueError, match="all positive"):
        DisturbanceConfig(0.1, 0.0, 0.03, 0.2)


def test_forty_milliseconds_of_command_delay_designed_for():
    designed = replace(CONTROLLER, delay=LoopDelays(0.04, 0.0))
    run = run_rig(PARAMS, designed, TOUCH, IMU, [start(0.1)], 4.0, seed=2, command_delay=0.04)
    assert not run.left_plate.any()
    assert error(run)[run.t >= 2.5].max() < 0.005
    # The same delay not designed for loses the ball.
    blind = run_rig(PARAMS, CONTROLLER, TOUCH, IMU, [start(0.1)], 4.0, seed=2, command_delay=0.04)
    assert blind.left_plate.all() or error(blind)[blind.t >= 2.5].max() > 0.02


@pytest.mark.parametrize("periods", [0, 4])
def test_the_linear_closed_loop_without_model_error_has_the_separated_poles(periods):
    """Exact model, delay designed for: the LQR's poles, the stationary filter's, and zeros
    for the commands in flight (the predictor cancels the delay)."""
    period = CONTROLLER.period
    loop = build_loop(PARAMS, replace(CONTROLLER, delay=LoopDelays(periods * period, 0.0)))
    poles = np.linalg.eigvals(closed_loop_matrix(loop, periods * period))
    filter_poles = loop.estimator.steady_state(period, tuple(loop.estimator.rows))[2]
    expected = np.concatenate([loop.design.closed_loop_poles, filter_poles, np.zeros(2 * max(periods, 1))])
    assert poles.size == expected.size
    for pole in expected:  # each expected pole is one of the loop's (defective zeros are sensitive)
        assert np.abs(poles - pole).min() < (1e-3 if pole == 0 else 1e-6), pole


def test_twenty_milliseconds_designed_for_survive_a_twofold_loop_gain_error():
    loop = build_loop(PARAMS, replace(CONTROLLER, delay=LoopDelays(0.02, 0.0)))
    radii = {k: spectral_radius(loop, 0.02, k) for k in (0.5, 0.7, 1.0, 1.4, 2.0)}
    assert max(radii.values()) < 1.0, radii
    # The same linear loop with the earlier design (bryson.voltage 0.3, input drift 0.1 V/sqrt(s)) on the
    # spring-free plant it was made for: unstable at x2 (against the muscles' spring it is 0.998 too).
    earlier = replace(CONTROLLER, bryson=replace(CONTROLLER.bryson, voltage=0.3),
                      disturbance=replace(CONTROLLER.disturbance, input_drift=0.1))
    free = PARAMS.with_springs(0.0)
    assert spectral_radius(build_loop(free, replace(earlier, delay=LoopDelays(0.02, 0.0))), 0.02, 2.0) > 1.0


@pytest.mark.timeout(900)
def test_twenty_milliseconds_and_a_twofold_valve_gain_error_on_the_nonlinear_plant():
    designed = replace(CONTROLLER, delay=LoopDelays(0.02, 0.0))
    plants = [PARAMS.with_valve_gains(PARAMS.valve_gain_x * k) for k in (2.0, 0.5)]
    run = run_rig(PARAMS, designed, TOUCH, IMU, [start(0.1)] * 2, 5.0, seed=3, plant_params=plants,
                  command_delay=0.02)
    assert not run.left_plate.any()
    assert error(run)[run.t >= 4.0].max() < 0.005, error(run)[run.t >= 4.0].max(axis=0)


def test_a_valve_dead_band_makes_a_limit_cycle_that_its_compensation_removes():
    # 0.1 V of dead band (the top of REALISTIC's range) on both valves, 10 cm start
    effects = PlantEffects(dead_band=0.1)
    means = []
    for dead_band in (0.0, 0.1):
        config = replace(CONTROLLER, valve=replace(CONTROLLER.valve, dead_band=(dead_band,) * 2,
                                                              dead_band_smoothing=0.02))
        run = run_rig(PARAMS, config, TOUCH, IMU, [start(0.1)], 4.0, seed=1, effects=effects)
        assert not run.left_plate.any()
        means.append(error(run)[run.t >= 3.0, 0].mean())
    assert means[0] > 0.005 and means[1] < 0.001, means  # measured: 15 mm without, 0.3 mm with


def test_a_muscle_hysteresis_makes_a_limit_cycle_that_its_compensation_removes():
    # 0.15 bar (the top of REALISTIC's range) on both pairs, 12.5 ms of command delay designed for
    effects = PlantEffects(hysteresis=1.5e4)
    delayed = replace(CONTROLLER, delay=LoopDelays(0.0125, 0.0))
    means = []
    for hysteresis in (0.0, 1.5e4):
        config = replace(delayed, valve=replace(CONTROLLER.valve, hysteresis=(hysteresis,) * 2))
        run = run_rig(PARAMS, config, TOUCH, IMU, [start(0.1)], 4.0, seed=1, effects=effects, command_delay=0.0125)
        assert not run.left_plate.any()
        means.append(error(run)[run.t >= 3.0, 0].mean())
    assert means[0] > 0.005 and means[1] < 0.001, means  # measured: 11.8 mm without, 0.24 mm with


def test_each_axis_designed_on_its_own_spring_does_not_overshoot():
    # Beam x's muscles stiffer than beam y's (90 and 40 N m/rad: the drawn plants' pairs differ up
    # to 2.1:1), 12.5 ms of command delay designed for, 10 cm start along x. Designed on each
    # pair's spring the ball overshoots by 3.9 mm (measured); on one spring for both, their
    # mean, by 12.4 mm, and it takes 0.8 s longer to settle (docs/control.md, session 23).
    plant = PARAMS.with_springs(90.0, 40.0)
    delayed = replace(CONTROLLER, delay=LoopDelays(0.0125, 0.0))
    run = run_rig(PARAMS, delayed, TOUCH, IMU, [start(0.1)] * 2, 3.0, seed=3, plant_params=[plant] * 2,
                  command_delay=0.0125, designs=[plant, PARAMS.with_springs(65.0)])
    assert not run.left_plate.any()
    per_axis, mean = -run.states[:, :, 0].min(axis=0)
    assert per_axis < 0.006 and mean > 0.008, (per_axis, mean)
