"""The simulated rig behind the simulator node: sample timing, command hold, services."""

from dataclasses import replace

import numpy as np
import pytest
import yaml
from pamplate_runtime.config import NODE_PARAMETERS
from pamplate_runtime.params_files import node_key
from pamplate_sim.effects import PlantEffects
from pamplate_sim.plant import load_plant_params
from pamplate_sim.randomize import RANDOMISED, REALISTIC, sample_plants, simulator_plant
from pamplate_sim.rig import ImuSample, SimulatedRig, SimulatorConfig, TouchSample
from pamplate_sim.sensors import load_sensor_configs
from ros_processes import CONFIG


@pytest.fixture(scope="module")
def params():
    return load_plant_params(CONFIG / "plant.yaml")


@pytest.fixture(scope="module")
def config():
    values = yaml.safe_load((CONFIG / "simulator.yaml").read_text())[node_key("simulator")]["ros__parameters"]
    own = {k: v for k, v in values.items() if k not in ("touchscreen", "imu", *NODE_PARAMETERS)}
    return SimulatorConfig.from_mapping(own)


@pytest.fixture
def rig(params, config):
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    touch = replace(touch, noise_counts=0.0, pressure_noise_counts=0.0)
    imu = replace(imu, gyro_noise_std=0.0, accel_noise_std=0.0, gyro_bias=(0.0, 0.0, 0.0))
    return SimulatedRig(params, touch, imu, config, np.random.default_rng(0))


def test_samples_on_the_sensor_clocks(rig):
    samples = rig.advance_to(1.0)
    touches = [s for s in samples if isinstance(s, TouchSample)]
    imus = [s for s in samples if isinstance(s, ImuSample)]
    assert len(touches) == 200 and len(imus) == 201  # IMU at 0, 5, ..., 1000 ms; Y of the last cycle after 1 s
    assert [t.x_time for t in touches] == pytest.approx(np.arange(200) / 200.0)
    assert [t.y_time - t.x_time for t in touches] == pytest.approx([1e-3] * 200)
    assert [s.time for s in imus] == pytest.approx(np.arange(201) / 200.0)
    times = [s.y_time if isinstance(s, TouchSample) else s.time for s in samples]
    assert times == sorted(times)
    assert rig.time == pytest.approx(1.0)


def test_real_time_slips_by_whole_periods_of_both_sensor_clocks(params, config):
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    rig = SimulatedRig(params, replace(touch, rate=100.0), replace(imu, rate=250.0), config, np.random.default_rng(0))
    assert rig.sample_grid == pytest.approx(0.020)  # 10 ms and 4 ms repeat together every 20 ms
    assert SimulatedRig(params, touch, imu, config, np.random.default_rng(0)).sample_grid == pytest.approx(0.005)
    odd = SimulatedRig(params, replace(touch, rate=99.9), replace(imu, rate=250.0), config, np.random.default_rng(0))
    assert odd.sample_grid == 0.0  # no common period within 1 s: the slip is not rounded


def test_x_and_y_are_read_at_their_own_instants(rig, params):
    rig.place_ball(0.0, -0.1, 0.0, 1.0)  # rolling along +y at 1 m/s
    samples = rig.advance_to(0.1)
    truth = {round(s.time, 6): s.state for s in samples if isinstance(s, ImuSample)}
    half_count_y = params.plate_length / 1023 / 2
    for touch in (s for s in samples if isinstance(s, TouchSample)):
        at_x = truth[round(touch.x_time, 6)]
        y_at_y = at_x[2] + at_x[3] * 1e-3  # 1 ms later: 1 mm further, 3.5 counts
        assert touch.reading.y[0] == pytest.approx(y_at_y, abs=half_count_y + 2e-5)
        assert abs(touch.reading.y[0] - at_x[2]) > 0.8e-3


def test_command_is_held_for_the_timeout_then_neutral(rig, params):
    timeout = rig.config.command_timeout
    assert rig.command(np.array([5.02, 4.96]))  # small: the unstable plate stays near level
    rig.advance_to(timeout - 0.001)
    assert rig.applied_input.tolist() == [5.02, 4.96] and not rig.command_stale
    peak = rig.state[8:10].copy()
    assert peak[0] > 0 > peak[1]
    rig.advance_to(timeout + 0.001)
    assert rig.command_stale and rig.applied_input.tolist() == [5.0, 5.0]
    rig.advance_to(timeout + 5 * params.valve_time_constant)
    assert rig.ball_on_plate
    assert np.all(np.abs(rig.state[8:10]) < 0.01 * np.abs(peak))  # exp(-5) of it: decayed to neutral's 0


def test_non_finite_command_is_treated_as_missing(rig):
    assert rig.command(np.array([6.0, 5.0]))
    assert not rig.command(np.array([np.nan, 5.0]))
    assert not rig.command(np.array([5.0, np.inf]))
    assert rig.commands_accepted == 1 and rig.commands_rejected == 2
    assert rig.applied_input.tolist() == [6.0, 5.0]  # the last good one, until it goes stale


def test_push_place_reset(rig, params):
    assert rig.push(0.01, 0.0, 0.2, -0.1) is None
    assert rig.state[[0, 1, 3]].tolist() == pytest.approx([0.01, 0.2, -0.1])
    assert "off the plate" in rig.push(1.0, 0.0, 0.0, 0.0)
    assert "finite" in rig.push(np.nan, 0.0, 0.0, 0.0)
    assert rig.place_ball(0.05, -0.03, 0.0, 0.0) is None
    assert rig.state.tolist() == pytest.approx([0.05, 0, -0.03, 0, 0, 0, 0, 0, 0, 0])
    assert "off the plate" in rig.place_ball(0.3, 0.0, 0.0, 0.0)
    rig.command(np.array([7.0, 7.0]))
    assert rig.reset() is None
    assert rig.state.tolist() == [0.0] * 10 and rig.command_stale


def test_ball_leaving_is_no_touch_until_placed(rig, params):
    rig.place_ball(params.plate_width / 2 - 0.005, 0.0, 0.5, 0.0)
    samples = rig.advance_to(0.1)
    assert not rig.ball_on_plate
    assert not [s for s in samples if isinstance(s, TouchSample)][-1].reading.touching[0]
    assert "left the plate" in rig.push(0.0, 0.0, 0.1, 0.0)
    rig.place_ball(0.0, 0.0, 0.0, 0.0)
    samples = rig.advance_to(0.2)
    assert rig.ball_on_plate and [s for s in samples if isinstance(s, TouchSample)][-1].reading.touching[0]


def test_initial_position_off_the_plate_is_refused(params, config):
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    with pytest.raises(ValueError, match="initial_x"):
        SimulatedRig(params, touch, imu, replace(config, initial_x=0.5), np.random.default_rng(0))


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("real_time_factor", -1.0, "real_time_factor must be >= 0"),
        ("integration_step", 0.006, "integration_step must be at most"),
        ("command_timeout", 0.0, "command_timeout must be positive"),
        ("initial_x", float("nan"), "initial_x must be finite"),
        ("seed", 1.5, "seed must be an integer"),
    ],
)
def test_bad_simulator_config_is_named(config, name, value, words):
    values = {f: getattr(config, f) for f in config.__dataclass_fields__}
    values[name] = value
    with pytest.raises(ValueError, match=words):
        SimulatorConfig.from_mapping(values)


def test_imu_samples_flag_the_end_stop_met_since_the_last_one(params, config):
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    rig = SimulatedRig(params, touch, imu, config, np.random.default_rng(0), PlantEffects(end_stop=0.05))
    samples = []
    for t in (0.04, 0.08, 0.12):  # within command_timeout of each other: the plate reaches the stop at 45 ms
        rig.command(np.array([params.valve_neutral_voltage + 1.0, params.valve_neutral_voltage]))
        samples += [s for s in rig.advance_to(t) if isinstance(s, ImuSample)]
    flagged = [s for s in samples if s.at_end_stop.any()]
    assert len(flagged) >= 10 and not any(s.at_end_stop.any() for s in samples if s.time < 0.04)
    assert all(0.04 < s.state[4] <= 0.05 for s in flagged)  # at the stop, or bounced off it since the last sample
    assert not any(s.at_end_stop[1] for s in samples)  # theta_y never
    rig.place_ball(0.0, 0.0, 0.0, 0.0)  # level plate, valves neutral: away from the stop, no flag
    rig.command(np.full(2, params.valve_neutral_voltage))
    later = [s for s in rig.advance_to(0.1) if isinstance(s, ImuSample)]
    assert not any(s.at_end_stop.any() for s in later[1:])


def test_a_randomised_plant_runs_its_parameters_and_effects(params, config):
    plant = simulator_plant(params, 7)
    assert plant.params == sample_plants(params, 1, 7).params[0] and plant.params != params
    assert plant.values["randomize_seed"] == "7" and set(plant.values) == {
        "randomize_seed", *(f"plant.{n}" for n in RANDOMISED), *(f"effects.{n}" for n in REALISTIC)}
    assert plant.values["plant.ball_mass"].startswith(f"{plant.params.ball_mass:.6g} (x")
    assert "seed 7" in plant.name and "seed 7" in plant.summary
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    rig = SimulatedRig(plant.params, touch, imu, config, np.random.default_rng(0), plant.effects)
    nominal = SimulatedRig(params, touch, imu, config, np.random.default_rng(0))
    for r in (rig, nominal):
        r.advance_to(0.2)
    # neutral valves: the drawn torque offset and level offset move the plate and the ball
    assert abs(rig.state[4]) > 1e-4 and nominal.state[4] == 0.0
    off = simulator_plant(params, -1)
    assert off.params is params and off.effects is None and off.values == {"randomize_seed": "-1"}


def test_randomize_seed_below_minus_one_is_refused(config):
    with pytest.raises(ValueError, match="randomize_seed must be -1 or >= 0"):
        replace(config, randomize_seed=-2)


def test_a_plate_without_a_ball_never_touches_and_turns_on_the_plate_alone(params, config):
    """simulator.yaml ``ball: false``: the touchscreen reads no touch, the plate's angular
    acceleration is K dp / J_p (no ball's weight or inertia on it), the ball's services refuse."""
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    plate = SimulatedRig(params, touch, imu, replace(config, ball=False, initial_x=0.1), np.random.default_rng(0))
    with_ball = SimulatedRig(params, touch, imu, replace(config, initial_x=0.1), np.random.default_rng(0))
    for rig in (plate, with_ball):
        rig.command(np.array([5.2, 4.9]))
    samples = plate.advance_to(0.3)
    with_ball.advance_to(0.3)
    touches = [s.reading for s in samples if isinstance(s, TouchSample)]
    assert len(touches) == 60 and not any(r.touching[0] for r in touches)
    assert all(np.isnan(r.x[0]) and r.pressure_raw[0] == 0 for r in touches)
    state = plate.state
    assert np.all(state[:4] == 0.0)  # no ball: it neither sits at initial_x nor rolls
    rates = plate.plant.state_derivative(plate.applied_input[None])[0]
    gains = params.torque_gain / np.array([params.plate_inertia_x, params.plate_inertia_y])
    assert rates[[5, 7]] == pytest.approx(gains * state[[8, 9]], rel=1e-12)
    ball_rates = with_ball.plant.state_derivative(with_ball.applied_input[None])[0]
    assert ball_rates[5] != pytest.approx(gains[0] * with_ball.state[8], rel=1e-3)  # the ball's weight acts
    assert "no ball" in plate.place_ball(0.0, 0.0, 0.0, 0.0) and "no ball" in plate.push(0.01, 0.0, 0.0, 0.0)
    assert plate.reset() is None and np.all(plate.state == 0.0)
