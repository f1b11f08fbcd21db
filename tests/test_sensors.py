"""Touchscreen and MPU6050 models: counts, timing, frames, filtering, noise, validation."""

import math
from dataclasses import replace

import numpy as np
import pytest
from pamplate_sim.plant import STATE_SIZE, load_plant_params
from pamplate_sim.sensors import (
    STANDARD_GRAVITY,
    ImuConfig,
    ImuModel,
    TouchscreenConfig,
    TouchscreenModel,
    load_sensor_configs,
)
from ros_processes import CONFIG


@pytest.fixture(scope="module")
def params():
    return load_plant_params(CONFIG / "plant.yaml")


@pytest.fixture(scope="module")
def configs():
    return load_sensor_configs(CONFIG / "simulator.yaml")


def quiet_touch(configs, **changes):
    return replace(configs[0], noise_counts=0.0, pressure_noise_counts=0.0, **changes)


def quiet_imu(configs, **changes):
    return replace(configs[1], gyro_noise_std=0.0, accel_noise_std=0.0, gyro_bias=(0, 0, 0), **changes)


def states(n, **columns):
    s = np.zeros((n, STATE_SIZE))
    for index, name in enumerate(("x", "xd", "y", "yd", "tx", "txd", "ty", "tyd", "px", "py")):
        if name in columns:
            s[:, index] = columns[name]
    return s


def test_installed_yaml_is_the_workspace_yaml(configs):
    assert load_sensor_configs() == configs


def test_counts_span_the_plate_and_metres_are_quantized(params, configs):
    model = TouchscreenModel(quiet_touch(configs), params, np.random.default_rng(0), n=3)
    w, length = params.plate_width, params.plate_length
    s = states(3, x=[-w / 2, 0.0, w / 2], y=[length / 2, 0.0, -length / 2])
    reading = model.sample(s, s)
    assert reading.x_raw.tolist() == [0, 512, 1023] and reading.y_raw.tolist() == [1023, 512, 0]
    assert reading.touching.all()
    positions = np.linspace(-0.17, 0.17, 101)
    model = TouchscreenModel(quiet_touch(configs), params, np.random.default_rng(0), n=101)
    s = states(101, x=positions, y=positions * 0.8)
    reading = model.sample(s, s)
    assert np.max(np.abs(reading.x - positions)) <= w / 1023 / 2 + 1e-12  # half a count
    assert np.max(np.abs(reading.y - positions * 0.8)) <= length / 1023 / 2 + 1e-12


def test_x_and_y_come_from_their_own_instants(params, configs):
    model = TouchscreenModel(quiet_touch(configs), params, np.random.default_rng(0))
    reading = model.sample(states(1, x=0.05, y=0.09), states(1, x=-0.1, y=-0.02))
    assert reading.x[0] == pytest.approx(0.05, abs=2e-4) and reading.y[0] == pytest.approx(-0.02, abs=2e-4)


def test_offset_and_gain_errors_show_as_position_errors(params, configs):
    config = quiet_touch(configs, x_offset_counts=10.0, y_gain=1.1)
    reading = TouchscreenModel(config, params, np.random.default_rng(0)).sample(*[states(1, x=0.0, y=0.1)] * 2)
    assert reading.x[0] == pytest.approx(10 / 1023 * params.plate_width, abs=2e-4)
    assert reading.y[0] == pytest.approx(0.11, abs=2e-4)


def test_no_touch_off_the_plate(params, configs):
    model = TouchscreenModel(quiet_touch(configs), params, np.random.default_rng(0), n=3)
    off = states(3, x=[0.0, params.plate_width, 0.0], y=[0.0, 0.0, -params.plate_length])
    reading = model.sample(off, off)
    assert reading.touching.tolist() == [True, False, False]
    assert np.isnan(reading.x[1:]).all() and np.isnan(reading.y[1:]).all()
    assert reading.pressure_raw[1:].tolist() == [0, 0] and reading.x_raw[1:].tolist() == [0, 0]
    assert reading.pressure_raw[0] == 600
    # Leaving between the X and the Y sample is no touch too.
    leaving = TouchscreenModel(quiet_touch(configs), params, np.random.default_rng(0))
    assert not leaving.sample(states(1), states(1, x=params.plate_width)).touching[0]


def test_noise_is_seeded_and_median_filtered(params, configs):
    config = replace(configs[0], noise_counts=4.0)
    s = states(5000, x=0.01, y=-0.02)
    first = TouchscreenModel(config, params, np.random.default_rng(7), n=5000).sample(s, s)
    again = TouchscreenModel(config, params, np.random.default_rng(7), n=5000).sample(s, s)
    other = TouchscreenModel(config, params, np.random.default_rng(8), n=5000).sample(s, s)
    assert np.array_equal(first.x_raw, again.x_raw) and not np.array_equal(first.x_raw, other.x_raw)
    # Median of 5: std about 0.54 of one sample's (4 counts) -> ~2.1 counts; well below 4.
    spread = np.std(first.x_raw)
    assert 1.5 < spread < 3.0


def test_gyro_axes_follow_rep103(params, configs):
    model = ImuModel(quiet_imu(configs), params, np.random.default_rng(0), n=2)
    s = states(2, txd=[0.5, 0.0], tyd=[0.0, -0.3])
    gyro = model.sample(s, np.zeros_like(s), 0.005).gyro
    lsb = math.radians(1 / 131)
    np.testing.assert_allclose(gyro, [[0.0, -0.5, 0.0], [-0.3, 0.0, 0.0]], atol=lsb)
    assert np.allclose(np.rint(gyro / lsb) * lsb, gyro)  # multiples of the LSB


def test_accelerometer_reads_gravity_on_a_tilted_plate(params, configs):
    model = ImuModel(quiet_imu(configs), params, np.random.default_rng(0), n=2)
    s = states(2, tx=[0.1, 0.0], ty=[0.0, -0.08])
    accel = model.sample(s, np.zeros_like(s), 0.005).accel
    g = params.gravity
    lsb = STANDARD_GRAVITY / 16384
    np.testing.assert_allclose(accel[0], [g * math.sin(0.1), 0.0, g * math.cos(0.1)], atol=lsb)
    np.testing.assert_allclose(accel[1], [0.0, g * math.sin(-0.08), g * math.cos(0.08)], atol=lsb)


def test_accelerometer_off_the_pivot_sees_the_plate_accelerate(params, configs):
    # 5 cm below the pivot, the plate's angular acceleration about y moves the sensor along x.
    model = ImuModel(quiet_imu(configs, mount_position=(0.0, 0.0, -0.05)), params, np.random.default_rng(0))
    s = states(1)
    s_dot = states(1, txd=20.0)  # theta_x accelerating: rotation about -y
    accel = model.sample(s, s_dot, 0.005).accel
    assert accel[0, 0] == pytest.approx(20.0 * 0.05, abs=1e-3)


def test_ranges_saturate(params, configs):
    model = ImuModel(quiet_imu(configs, mount_position=(0.0, 0.0, -0.05)), params, np.random.default_rng(0))
    s = states(1, tyd=10.0)
    reading = model.sample(s, states(1, txd=1000.0), 0.005)  # 50 m/s^2 along x at the sensor
    assert reading.gyro[0, 0] == pytest.approx(math.radians(32767 / 131))  # +-250 deg/s
    assert reading.gyro[0, 0] == pytest.approx(model.config.gyro_full_scale, rel=1e-12)
    assert reading.accel[0, 0] == pytest.approx(32767 / 16384 * STANDARD_GRAVITY)  # +-2 g


def test_low_pass_is_first_order_at_the_cutoff(params, configs):
    model = ImuModel(quiet_imu(configs), params, np.random.default_rng(0))
    model.sample(states(1), states(1), 0.001)
    dt, rate = 0.001, 1.0
    responses = [model.sample(states(1, tyd=rate), states(1), dt).gyro[0, 0] for _ in range(10)]
    expected = 1 - np.exp(-2 * np.pi * 42.0 * dt * np.arange(1, 11))
    np.testing.assert_allclose(responses, expected, atol=math.radians(1 / 131))
    model.reset()
    assert model.sample(states(1, tyd=rate), states(1), dt).gyro[0, 0] == pytest.approx(rate, abs=1e-4)


def test_bias_and_noise(params, configs):
    config = replace(configs[1], gyro_bias=(0.01, -0.02, 0.005), gyro_noise_std=0.002)
    model = ImuModel(config, params, np.random.default_rng(3), n=20000)
    gyro = model.sample(states(20000), states(20000), 0.005).gyro
    np.testing.assert_allclose(gyro.mean(axis=0), [0.01, -0.02, 0.005], atol=1e-4)
    assert np.std(gyro[:, 0]) == pytest.approx(0.002, rel=0.05)


@pytest.mark.parametrize(
    "cls, name, value, words",
    [
        (TouchscreenConfig, "rate", -200.0, "touchscreen.rate must be positive"),
        (TouchscreenConfig, "x_to_y_delay", 0.01, "touchscreen.x_to_y_delay"),
        (TouchscreenConfig, "median_samples", 5.0, "touchscreen.median_samples must be an integer"),
        (TouchscreenConfig, "noise_counts", float("nan"), "touchscreen.noise_counts must be finite"),
        (ImuConfig, "lowpass_cutoff", 0.0, "imu.lowpass_cutoff must be positive"),
        (ImuConfig, "gyro_bias", [0.0, 0.0], "imu.gyro_bias must be a list of 3"),
        (ImuConfig, "gyro_noise_std", -1.0, "imu.gyro_noise_std must be >= 0"),
    ],
)
def test_bad_config_is_refused_by_name(configs, cls, name, value, words):
    base = configs[0] if cls is TouchscreenConfig else configs[1]
    values = {f: getattr(base, f) for f in base.__dataclass_fields__}
    values[name] = value
    with pytest.raises(ValueError, match=words.replace(".", r"\.")):
        cls.from_mapping(values)
    with pytest.raises(ValueError, match="missing"):
        cls.from_mapping({k: v for k, v in values.items() if k != "rate"})
