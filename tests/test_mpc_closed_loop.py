"""The MPC law in the loop against the nonlinear batch simulator (sensor models, estimator).

Simulated time; the solver's time budget is generous so that the behaviour does not
depend on how busy the machine is (the fallback has its own test in test_mpc.py, the
solve times are measured by bench/bench_mpc.py). Margins against the benchmark: settling
from 10 cm about 0.84 s from the run's start (0.74 s from the first command), plate angle
0.096 rad.
"""

from dataclasses import replace

import numpy as np
import pytest
from pamplate_control.closed_loop import run_rig
from pamplate_control.config import load_controller_config
from pamplate_sim.plant import load_plant_params
from pamplate_sim.sensors import load_sensor_configs
from ros_processes import CONFIG

PARAMS = load_plant_params(CONFIG / "plant.yaml")
TOUCH, IMU = load_sensor_configs(CONFIG / "simulator.yaml")
BASE = load_controller_config(CONFIG / "controller.yaml")
MPC = replace(BASE, law="mpc", mpc=replace(BASE.mpc, time_budget=1.0))


def start_at(*positions):
    x0 = np.zeros((len(positions), 10))
    x0[:, 0] = positions
    return x0


def settled_after(run, band=0.005):
    """[s] per plant: the last time the ball was outside ``band`` of the centre."""
    e = np.hypot(run.states[:, :, 0], run.states[:, :, 2])
    return np.array([run.t[np.nonzero(e[:, i] > band)[0][-1]] for i in range(e.shape[1])])


def test_from_ten_centimetres_faster_than_lqr_and_within_the_plate_angle():
    mpc = run_rig(PARAMS, MPC, TOUCH, IMU, start_at(0.1), 3.0, seed=1)
    lqr = run_rig(PARAMS, BASE, TOUCH, IMU, start_at(0.1), 3.0, seed=1)
    assert np.abs(lqr.states[:, 0, 4]).max() > 0.12  # the LQR passes the limit
    assert np.abs(mpc.states[:, 0, 4]).max() < 0.103  # 0.1 rad, with 3 % for the soft limit and model error
    assert settled_after(mpc)[0] < 1.0 < settled_after(lqr)[0]  # about 0.84 s and 1.1 s
    assert not mpc.left_plate.any()


#: +-20 % plants: each parameter alone in its weakening direction (heavier ball, weaker or
#: slower valve, shorter lever), and all four in the strengthening one (more loop gain, less
#: delay margin). bench/bench_mpc.py runs all ten one-at-a-time corners (each valve alone).
PERTURBED = (
    dict(ball_mass=1.2),
    dict(valve_gain_x=0.8, valve_gain_y=0.8),
    dict(lever_arm=0.8),
    dict(valve_time_constant=1.2),
    dict(ball_mass=0.8, valve_gain_x=1.2, valve_gain_y=1.2, lever_arm=1.2, valve_time_constant=0.8),
)


@pytest.mark.timeout(900)  # one estimator set-up per plant: minutes on a machine at load 20
def test_stable_with_twenty_percent_plant_errors_and_ten_milliseconds_more_delay():
    plants = [replace(PARAMS, **{n: getattr(PARAMS, n) * f for n, f in change.items()}) for change in PERTURBED]
    run = run_rig(PARAMS, MPC, TOUCH, IMU, start_at(*[0.1] * len(plants)), 3.0, seed=2, plant_params=plants)
    assert not run.left_plate.any()
    assert settled_after(run).max() < 2.0, settled_after(run)
    delayed = run_rig(PARAMS, MPC, TOUCH, IMU, start_at(0.1), 3.0, seed=3, command_delay=0.01)
    assert not delayed.left_plate.any()
    assert settled_after(delayed)[0] < 2.0
