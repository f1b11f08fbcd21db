"""The plant effects beyond the design model (pamplate_sim.effects) and the sampler."""

from dataclasses import fields, replace

import numpy as np
import pytest
import yaml
from pamplate_sim.batch import BatchPlant
from pamplate_sim.effects import PlantEffects, effect_terms, hysteresis_rate, muscle_torque
from pamplate_sim.plant import PlantParams, derivatives_axis_first, load_plant_params
from pamplate_sim.randomize import FIXED, REALISTIC, sample_plants
from pamplate_sim.sensors import ImuModel, TouchscreenModel, load_sensor_configs
from ros_processes import CONFIG

PARAMS = load_plant_params(CONFIG / "plant.yaml")
TOUCH, IMU = load_sensor_configs(CONFIG / "simulator.yaml")
NEUTRAL = PARAMS.valve_neutral_voltage


def start(n=3):
    rng = np.random.default_rng(0)
    x0 = rng.normal(0.0, 0.02, (n, 10))
    x0[:, 8:] *= 1e5
    return x0


def test_all_effects_off_is_the_design_model_exactly():
    u = np.full((3, 2), NEUTRAL) + [[0.3, -0.2], [0.0, 0.1], [-1.0, 2.0]]
    plain, off = BatchPlant(PARAMS, start()), BatchPlant(PARAMS, start(), effects=PlantEffects())
    for plant in (plain, off):
        plant.advance(u, 0.5)
    np.testing.assert_array_equal(off.state, plain.state)


def test_a_level_offset_moves_where_the_ball_rests():
    level = 0.01
    # without the muscles' spring, which holds the angle the IMU reads, not the tilt
    params = PARAMS.with_springs(0.0)
    plant = BatchPlant(params, np.zeros((2, 10)), effects=PlantEffects(level_offset=[[level, 0.0], [0.0, 0.0]]))
    rates = plant.state_derivative(np.full((2, 2), NEUTRAL))
    # the level plant accelerates the ball as a plate tilted by the offset would
    tilted = np.zeros((1, 10))
    tilted[0, 4] = level
    np.testing.assert_allclose(rates[0], BatchPlant(params, tilted).state_derivative(np.full((1, 2), NEUTRAL))[0])
    np.testing.assert_array_equal(rates[1], 0.0)


def test_contraction_makes_the_pair_a_spring_of_the_tondu_lopez_stiffness():
    effects = PlantEffects(muscle_length=0.2, mean_pressure=3e5)
    terms = effect_terms(effects, PARAMS)
    a = 3.0 / np.tan(PARAMS.braid_angle) ** 2
    area = np.pi / 4 * PARAMS.muscle_diameter**2
    # dF/deps of one muscle, times dEps/dtheta = L / l0, two muscles, lever L
    expected = 2 * PARAMS.lever_arm * (2 * 3e5 * area * a * (1 - PARAMS.initial_contraction)) * PARAMS.lever_arm / 0.2
    torque = muscle_torque(np.array([[0.01], [0.0]]), np.zeros((2, 1)), None, PARAMS.torque_gain, terms)
    assert torque[0, 0] == pytest.approx(-expected * 0.01)


def test_the_spring_overlay_is_the_effects_spring_at_the_middle_of_its_range():
    # config/muscle_spring.yaml's lumped springs (plant.muscle_stiffness_x, _y; plant.yaml keeps 0,
    # the paper's model) is the effect's Tondu-Lopez spring at the middle of REALISTIC's mean
    # pressure and muscle length; without a muscle length the effect keeps the plant's spring
    overlay = yaml.safe_load((CONFIG / "muscle_spring.yaml").read_text())["/**"]["ros__parameters"]["plant"]
    sprung = replace(PARAMS, **overlay)
    middle = {name: np.mean(REALISTIC[name]) for name in ("muscle_length", "mean_pressure")}
    np.testing.assert_allclose(effect_terms(PlantEffects(**middle), PARAMS).stiffness[:, 0], sprung.springs,
                               rtol=1e-3)
    uneven = sprung.with_springs(30.0, 50.0)  # each axis keeps its own
    np.testing.assert_array_equal(effect_terms(PlantEffects(), uneven).stiffness, [[30.0], [50.0]])


def test_hysteresis_gives_a_loop_of_the_configured_width():
    hysteresis, width = 1e4, 1e4
    terms = effect_terms(PlantEffects(hysteresis=hysteresis, hysteresis_width=width), PARAMS)
    # dp driven up by 10 widths, then down by 20: the Bouc-Wen state saturates at +1, then -1
    z, step = np.zeros((2, 1)), 100.0  # [Pa] per Euler step
    for direction, steps in ((1.0, 1000), (-1.0, 2000)):
        for _ in range(steps):
            z = z + step * hysteresis_rate(z, np.full((2, 1), direction), terms)
        assert z[0, 0] == pytest.approx(direction, abs=1e-3)
    dp = np.zeros((2, 1))
    rising = muscle_torque(np.zeros((2, 1)), dp, np.ones((2, 1)), PARAMS.torque_gain, terms)
    falling = muscle_torque(np.zeros((2, 1)), dp, -np.ones((2, 1)), PARAMS.torque_gain, terms)
    assert (falling - rising)[0, 0] == pytest.approx(2 * PARAMS.torque_gain * hysteresis)
    plant = BatchPlant(PARAMS, np.zeros((1, 10)), effects=PlantEffects(hysteresis=hysteresis))
    plant.advance(np.array([[NEUTRAL + 0.2, NEUTRAL]]), 0.05)
    assert plant._s[10, 0] > 0.5  # the batch plant integrates it


def test_valve_dead_band_asymmetry_and_flow_limit():
    effects = PlantEffects(dead_band=0.2, gain_asymmetry=[0.1, -0.1], max_pressure_rate=1e6)
    plant = BatchPlant(PARAMS, np.zeros((3, 10)), effects=effects)
    rates = plant.state_derivative(np.array([[NEUTRAL + 0.15, NEUTRAL], [NEUTRAL + 0.3, NEUTRAL - 0.3], [10.0, 0.0]]))
    gain = PARAMS.valve_gain_x / PARAMS.valve_time_constant
    assert rates[0, 8] == 0.0  # inside the dead band
    assert rates[1, 8] == pytest.approx(1.1 * 0.1 * gain) and rates[1, 9] == pytest.approx(-1.1 * 0.1 * gain)
    np.testing.assert_allclose(rates[2, 8:], [1e6, -1e6])  # flow saturation


def test_end_stops_hold_the_angle_and_are_flagged():
    plant = BatchPlant(PARAMS, np.zeros((2, 10)), effects=PlantEffects(end_stop=[[0.1, np.inf], [0.1, np.inf]]))
    plant.advance(np.full((2, 2), NEUTRAL + 1.0), 0.1)  # the plate swings over
    assert np.abs(plant.state[0, [4, 6]]).max() <= 0.1
    assert plant.state[1, 4] > 0.15  # the plant without a stop kept going
    np.testing.assert_array_equal(plant.touched_end_stop, [True, False])
    assert (plant.end_stop_steps[:, 0] > 0).all() and (plant.end_stop_steps[:, 1] == 0).all()


def test_end_stop_steps_are_counted_per_axis():
    plant = BatchPlant(PARAMS, np.zeros((1, 10)), effects=PlantEffects(end_stop=0.05, restitution=0.0))
    plant.advance(np.array([[NEUTRAL + 1.0, NEUTRAL]]), 0.05)  # theta_x only
    assert plant.end_stop_steps[1, 0] == 0 and plant.touched_end_stop[0] == (plant.end_stop_steps[0, 0] > 0)
    before = plant.end_stop_steps[0, 0]
    plant.advance(np.array([[NEUTRAL + 1.0, NEUTRAL]]), 0.2)  # pressed against it: every step counts
    assert plant.end_stop_steps[0, 0] - before == 200
    assert plant.state[0, 4] == 0.05


def test_gyro_scale_and_touchscreen_bow():
    rng = np.random.default_rng(0)
    imu = ImuModel(IMU, PARAMS, rng, 1, gyro_scale=[0.05, 0.0])
    state = np.zeros((1, 10))
    state[0, 7] = 0.5  # theta_y_dot: gyro x
    clean = ImuModel(IMU, PARAMS, np.random.default_rng(0), 1).sample(state, np.zeros((1, 10)), 0.005)
    scaled = imu.sample(state, np.zeros((1, 10)), 0.005)
    assert scaled.gyro[0, 0] - IMU.gyro_bias[0] == pytest.approx(1.05 * (clean.gyro[0, 0] - IMU.gyro_bias[0]), rel=0.01)
    quiet = TOUCH.__class__(**{**vars(TOUCH), "noise_counts": 0.0})
    screen = TouchscreenModel(quiet, PARAMS, rng, 1, nonlinearity=0.1)
    state[0, 0] = PARAMS.plate_width / 4
    reading = screen.sample(state, state)
    assert reading.x[0] == pytest.approx(PARAMS.plate_width / 4 * 1.025, abs=4e-4)  # 1 + 0.1 (1/2)^2


def test_the_sampler_is_seeded_and_within_bounds():
    a, b = sample_plants(PARAMS, 20, seed=3), sample_plants(PARAMS, 20, seed=3)
    assert a.params == b.params
    np.testing.assert_array_equal(a.effects.level_offset, b.effects.level_offset)
    for p in a.params:
        for f in fields(PlantParams):
            ratio = getattr(p, f.name) / getattr(PARAMS, f.name) if getattr(PARAMS, f.name) else 1.0
            assert ratio == 1.0 if f.name in FIXED else 0.8 <= ratio <= 1.2
    assert np.abs(a.effects.level_offset).max() <= 0.0175
    assert a.effects.level_offset.shape == (2, 20)
    assert sample_plants(PARAMS, 20, seed=4).params != a.params
    assert "seed 3" in a.describe(0, PARAMS)


def test_seed_15_draws_the_plants_the_benchmark_tables_name():
    # docs/control.md names the benchmark's plants by their index in seed 15's draw (plant 11:
    # valve gain x0.887, level offset 0.15 and 0.82 deg); a new plant.yaml field must not shift it
    plants = sample_plants(PARAMS, 200, seed=15)
    # the two valve gains share one factor (they were one field)
    np.testing.assert_allclose(np.array(plants.params[11].valve_gains) / PARAMS.valve_gains, 0.886980, atol=1e-6)
    np.testing.assert_allclose(plants.effects.level_offset[:, 11], [0.00267136, 0.01434694], atol=1e-8)
    assert plants.command_delay[199] == pytest.approx(0.0174238, abs=1e-7)


def test_taking_plants_keeps_each_plant_whole():
    plants = sample_plants(PARAMS, 6, seed=3)
    plants = replace(plants, effects=replace(plants.effects, dead_band=0.05))  # one for all: kept
    some = plants.take([4, 1])
    assert some.params == [plants.params[4], plants.params[1]]
    np.testing.assert_array_equal(some.effects.hysteresis, plants.effects.hysteresis[:, [4, 1]])
    assert some.effects.dead_band == 0.05
    np.testing.assert_array_equal(some.command_delay, plants.command_delay[[4, 1]])
    assert some.describe(0, PARAMS, delays=True) == plants.describe(4, PARAMS, delays=True).replace(
        "plant 4", "plant 0")


def test_the_valve_target_held_over_a_step_changes_nothing():
    """BatchPlant computes the valve's target once per held input; RK4 with it computed at
    every stage (derivatives_axis_first alone) gives the same states, bit for bit."""
    plants = sample_plants(PARAMS, 5, seed=1)
    effects = replace(plants.effects, end_stop=np.inf)
    u = np.full((5, 2), NEUTRAL) + np.linspace(-2.0, 2.0, 10).reshape(5, 2)
    plant = BatchPlant(plants.params, start(5), dt=1e-3, effects=effects)
    s = plant._s.copy()
    p, terms, u_t = plant.params, plant._terms, np.ascontiguousarray(u.T)
    for _ in range(20):
        k1 = derivatives_axis_first(s, u_t, p, terms)
        k2 = derivatives_axis_first(s + 0.5e-3 * k1, u_t, p, terms)
        k3 = derivatives_axis_first(s + 0.5e-3 * k2, u_t, p, terms)
        k4 = derivatives_axis_first(s + 1e-3 * k3, u_t, p, terms)
        k2 += k3
        k1 += k4
        k1 += 2.0 * k2
        s = s + (1e-3 / 6.0) * k1
    plant.advance(u, 0.02)
    np.testing.assert_array_equal(plant._s, s)


def test_new_effects_that_add_the_hysteresis_states_are_refused():
    plant = BatchPlant(PARAMS, start(2), effects=PlantEffects(dead_band=0.05))
    plant.set_model(PARAMS, PlantEffects(dead_band=0.1))  # the same rows: taken
    assert plant.effects.dead_band == 0.1
    with pytest.raises(ValueError, match="hysteresis states"):
        plant.set_model(PARAMS, PlantEffects(hysteresis=1e4))
