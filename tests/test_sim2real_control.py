"""Offset-free and delay-robust control (issue 15, part 3) on the batch simulator."""

from dataclasses import replace

import numpy as np
import pytest
from pamplate_control.closed_loop import run_rig
from pamplate_control.config import build_loop, load_controller_config
from pamplate_control.control_loop import LoopDelays
from pamplate_control.estimator import DisturbanceConfig
from pamplate_sim.effects import PlantEffects
from pamplate_sim.plant import load_plant_params
from pamplate_sim.sensors import load_sensor_configs
from ros_processes import CONFIG

PARAMS = load_plant_params(CONFIG / "plant.yaml")
TOUCH, IMU = load_sensor_configs(CONFIG / "simulator.yaml")
CONTROLLER = load_controller_config(CONFIG / "controller.yaml")
#: Offset-free control on (docs/control.md): off in controller.yaml by default.
OFFSET_FREE = replace(CONTROLLER, disturbance=DisturbanceConfig(0.1, 0.1, 0.03, 0.2))


def start(x):
    x0 = np.zeros(10)
    x0[0] = x
    return x0


def error(run):
    return np.hypot(*np.moveaxis(run.states[:, :, [0, 2]] - run.references, -1, 0))


def test_the_compensation_is_the_steady_state_of_the_disturbances():
    estimator = build_loop(PARAMS, OFFSET_FREE).estimator
    estimator._x[12:16] = np.array([0.01, -0.02, 0.3, -0.1]) / estimator._scale[12:16]
    shift, u_shift = estimator.compensation()
    # a level offset is held by tilting the plate back, a valve offset by its opposite
    np.testing.assert_allclose(shift[[4, 6]], [-0.01, 0.02], atol=1e-12)
    np.testing.assert_allclose(np.delete(shift, [4, 6]), 0.0, atol=1e-9)
    np.testing.assert_allclose(u_shift, [-0.3, 0.1], atol=1e-12)


def test_a_level_offset_and_a_torque_offset_leave_no_steady_state_error():
    # Plant 0: the plate 1 deg off level about both axes; plant 1: unequal muscles.
    # The same test with the disturbances off (controller.yaml) fails.
    level = np.deg2rad(1.0)
    effects = PlantEffects(level_offset=[[level, 0.0], [-level, 0.0]], torque_offset=[[0.0, 0.3], [0.0, -0.2]])
    run = run_rig(PARAMS, OFFSET_FREE, TOUCH, IMU, [start(0.05), start(0.05)], 5.0, seed=1, effects=effects)
    assert not run.left_plate.any()
    settled = error(run)[run.t >= 3.0]
    assert settled.mean(axis=0).max() < 0.0005, settled.mean(axis=0)


def test_disturbances_all_zero_are_off_and_a_partial_set_is_refused():
    assert build_loop(PARAMS, CONTROLLER).estimator.size == 12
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
