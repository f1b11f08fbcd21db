"""Kalman estimator: steady state equals python-control's dlqe; asynchronous and missing samples."""

import numpy as np
import pytest
from pamplate_control.config import design, load_controller_config
from pamplate_control.estimator import KalmanEstimator, measurements
from pamplate_control.feedforward import feedforward_from_model
from pamplate_control.lqr import discretize
from pamplate_control.trajectories import Circle
from pamplate_sim.plant import linear_model, load_plant_params
from ros_processes import CONFIG
from scipy.linalg import block_diag

PARAMS = load_plant_params(CONFIG / "plant.yaml")
CONFIG_DEFAULT = load_controller_config(CONFIG / "controller.yaml").estimator
A, B = linear_model(PARAMS)
T = 0.005
GAIN = design(PARAMS, load_controller_config(CONFIG / "controller.yaml")).gain
FF = feedforward_from_model(A, B)
ALL = ("touch_x", "touch_y", "gyro_x", "gyro_y", "accel_x", "accel_y")


def estimator():
    return KalmanEstimator(A, B, CONFIG_DEFAULT, PARAMS.gravity, max_age=0.1)


def test_time_varying_filter_converges_to_the_dlqe_steady_state():
    kf = estimator()
    gain, prior, poles = kf.steady_state(T, ALL)
    assert np.all(np.abs(poles) < 1.0)
    u = np.zeros(2)
    for _ in range(6000):  # the gyro biases settle slowest
        kf.predict(T, u)
        before = kf.p
        kf.update([(name, 0.0, 0.0) for name in ALL], [(T, u)])
    np.testing.assert_allclose(np.diag(before), np.diag(prior), rtol=1e-5)
    # dlqe's L is the predictor gain A P C' (C P C' + R)^-1 of the joint update.
    c = np.array([kf.rows[n].c for n in ALL])
    r = np.diag([kf.rows[n].std ** 2 for n in ALL])
    phi = block_diag(discretize(A, B, T)[0], np.eye(2))  # the gyro biases stay put
    joint = phi @ before @ c.T @ np.linalg.inv(c @ before @ c.T + r)
    np.testing.assert_allclose(joint, gain, rtol=1e-4, atol=1e-6 * np.abs(gain).max())


def test_measurement_rows_follow_the_imu_axes():
    rows = measurements(CONFIG_DEFAULT, 9.81)
    assert rows["gyro_y"].c[5] == -1.0  # angular_velocity.y = -theta_x_dot
    assert rows["gyro_x"].c[7] == 1.0  # angular_velocity.x = theta_y_dot
    assert rows["accel_x"].c[4] == pytest.approx(9.81)  # a_x = g sin(theta_x)
    assert rows["touch_y"].c[2] == 1.0


def simulate(kf, seconds, x0, ages=(0.0, 0.001, 0.0), drop=0.0, seed=3, trajectory=None, gyro_bias=(0.0, 0.0)):
    """Linear plant, stabilized by LQR on the true state, following ``trajectory`` if given.

    Samples are taken with the given ages (touch x, touch y, IMU), the gyro's with
    ``gyro_bias`` [rad/s] added; returns the estimate errors and the true states.
    """
    rng = np.random.default_rng(seed)
    phi, gamma = discretize(A, B, T)
    back = {age: discretize(A, B, age) if age > 0 else (np.eye(10), np.zeros((10, 2))) for age in set(ages)}
    x = np.array(x0, dtype=float)
    errors, states = [], []
    std = {n: kf.rows[n].std for n in ALL}
    for k in range(int(seconds / T)):
        x_ref, u_ff = FF.reference(trajectory.sample(k * T)) if trajectory else (np.zeros(10), np.zeros(2))
        u = u_ff - GAIN @ (x - x_ref) + 0.05 * np.array([np.sin(3 * k * T), np.cos(2 * k * T)])
        x = phi @ x + gamma @ u
        kf.predict(T, u)
        for name, age in zip(("touch_x", "touch_y", "gyro"), ages, strict=True):
            if rng.random() < drop:
                continue
            # The state "age" seconds ago, from the exact continuous model with u held.
            back_phi, back_gamma = back[age]
            past = np.concatenate([np.linalg.solve(back_phi, x - back_gamma @ u), gyro_bias])
            names = (name,) if name != "gyro" else ("gyro_x", "gyro_y", "accel_x", "accel_y")
            samples = [(n, kf.rows[n].c @ past + std[n] * rng.standard_normal(), age) for n in names]
            kf.update(samples, [(T, u)])
        errors.append(kf.x - x)
        states.append(x)
    return np.array(errors), np.array(states)


def test_estimate_converges_from_a_wrong_start_to_the_predicted_accuracy():
    kf = estimator()
    errors, _ = simulate(kf, 4.0, [0.08, 0.0, -0.05, 0.0, 0.01, 0.0, 0.0, 0.0, 2000.0, 0.0])
    late = errors[len(errors) // 2 :]
    sigma = np.sqrt(np.diag(kf.p))
    for i in (0, 1, 2, 3, 4, 5):
        rms = np.sqrt(np.mean(late[:, i] ** 2))
        assert rms < 3 * sigma[i], (i, rms, sigma[i])
    assert np.sqrt(np.mean(late[:, 0] ** 2)) < 1e-3  # ball position better than 1 mm


def test_a_late_sample_is_retrodicted():
    # Y arrives one period late while the ball circles at 0.13 m/s: taken as current it
    # would lag the ball by about v * 5 ms = 0.6 mm.
    circle = Circle(0.0, 0.0, 0.1, 5.0)
    start = FF.reference(circle.sample(0.0))[0]
    late = (0.0, 0.005, 0.0)
    kf_wrong = estimator()
    kf_wrong.update = _ignore_age(kf_wrong.update)
    lags = []
    for kf in (estimator(), kf_wrong):
        errors, states = simulate(kf, 5.0, start, ages=late, trajectory=circle)
        # Lag of the y estimate behind the ball: error = -lag * velocity (least squares).
        e, v = errors[200:, 2], states[200:, 3]
        lags.append(-np.dot(e, v) / np.dot(v, v))
    right, wrong = lags
    assert wrong > 0.002  # most of the 5 ms show up as lag
    assert abs(right) < 0.2 * wrong, lags


def test_a_command_acting_for_less_than_a_time_quantum_leaves_the_older_ones_in_the_retrodiction():
    # A delay.command of whole periods (0.01 s at 200 Hz) makes a command begin to act a
    # rounding error before the period: the newest held piece is shorter than TIME_QUANTUM.
    # Dropping the pieces after it (as a loop that stopped at the first empty piece did) left
    # the late samples' retrodiction without the commands: plant 156 of the 200 held a 10 mm
    # limit cycle on the circle when designed for 14.95 ms (docs/control.md, session 27).
    u = np.array([1.0, -0.5])
    sample = [("gyro_y", 0.01, 0.02), ("touch_x", 0.0, 0.02)]  # 20 ms old
    after = {}
    for label, inputs in (("sliver", [(1e-9, u), (0.02, u)]), ("whole", [(0.02 + 1e-9, u)]),
                          ("none", [(0.02, np.zeros(2))])):
        kf = estimator()
        kf.update(sample, inputs)
        after[label] = kf.x
    commands = np.abs(after["whole"] - after["none"]).max()
    assert commands > 0  # the held commands matter to this update
    np.testing.assert_allclose(after["sliver"], after["whole"], rtol=0, atol=1e-6 * commands)


def _ignore_age(update):
    return lambda samples, inputs: update([(name, value, 0.0) for name, value, _ in samples], inputs)


def test_missing_samples_grow_the_covariance_and_the_filter_recovers():
    kf = estimator()
    simulate(kf, 2.0, np.zeros(10))
    settled = kf.p[0, 0]
    u = np.zeros(2)
    for _ in range(10):  # 50 ms without any sample
        kf.predict(T, u)
    assert kf.p[0, 0] > 2 * settled
    errors, _ = simulate(kf, 2.0, np.zeros(10), drop=0.3)  # then 30 % of the samples lost
    assert np.all(np.isfinite(errors))
    assert np.sqrt(np.mean(errors[200:, 0] ** 2)) < 1e-3


def test_reset_forgets_the_estimate():
    kf = estimator()
    kf.update([("touch_x", 0.1, 0.0)], [(T, np.zeros(2))])
    assert kf.x[0] == pytest.approx(0.1, abs=1e-3)
    kf.reset()
    assert np.all(kf.x == 0)
    np.testing.assert_allclose(kf.p, CONFIG_DEFAULT.initial_covariance())


def test_the_joint_update_equals_fusing_one_sample_at_a_time():
    # Independent sensor noises: the joint update is the sequence of scalar updates.
    joint, sequential = estimator(), estimator()
    simulate(joint, 0.5, np.zeros(10))
    simulate(sequential, 0.5, np.zeros(10))
    before = joint.x
    inputs = [(0.002, np.array([0.1, -0.2])), (T, np.array([0.3, 0.05]))]
    samples = [("touch_x", 0.01, 0.003), ("touch_y", -0.02, 0.002)]
    samples += [(n, v, 0.0046) for n, v in zip(ALL[2:], (0.1, -0.05, 0.3, 0.2), strict=True)]
    joint.update(samples, inputs)
    for sample in samples:
        sequential.update([sample], inputs)
    np.testing.assert_allclose(joint.x, sequential.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(joint.p, sequential.p, rtol=1e-7, atol=1e-12 * np.abs(joint.p).max())
    assert abs(joint.x[0] - before[0]) > 1e-3  # the samples did move the estimate


def test_a_jumped_position_is_returned_and_nothing_is_fused():
    kf = estimator()
    simulate(kf, 1.0, np.zeros(10))
    x, p = kf.x, kf.p
    samples = [("touch_x", 0.05, 0.0), ("touch_y", 0.0, 0.0), ("gyro_x", 0.0, 0.0)]
    assert kf.update(samples, [(T, np.zeros(2))], gate=(0.02, 10.0)) == [("touch_x", 0.05)]
    np.testing.assert_array_equal(kf.x, x)
    np.testing.assert_array_equal(kf.p, p)
    # Within the absolute limit it is fused, however many sigmas off it is.
    assert kf.update(samples, [(T, np.zeros(2))], gate=(0.06, 10.0)) == []
    assert kf.x[0] - x[0] > 0.01  # moved towards the sample (17 mm of the 58 mm innovation, measured)


def test_a_sample_older_than_max_age_is_refused():
    kf = estimator()
    with pytest.raises(ValueError, match="older than max_age"):
        kf.update([("touch_x", 0.0, 0.2)], [(T, np.zeros(2))])


def test_the_gyro_bias_is_learnt_and_leaves_the_plate_rate_unbiased():
    bias = np.array([0.02, -0.015])  # [rad/s] about 1 deg/s, left after a calibration gone stale
    kf = estimator()
    errors, _ = simulate(kf, 8.0, np.zeros(10), gyro_bias=bias)
    np.testing.assert_allclose(kf.gyro_bias, bias, atol=0.1 * np.abs(bias).max())
    late = errors[len(errors) // 2 :]
    for i in (5, 7):  # plate rates: their mean error is what an unestimated bias would leave
        assert abs(late[:, i].mean()) < 0.1 * np.abs(bias).max(), (i, late[:, i].mean())
    assert np.sqrt(np.mean(late[:, 0] ** 2)) < 1e-3


def test_a_restart_keeps_the_gyro_bias_learnt():
    kf = estimator()
    simulate(kf, 4.0, np.zeros(10), gyro_bias=(0.02, -0.015))
    learnt, variance = kf.gyro_bias, np.diag(kf.p)[10:]
    kf.reset()
    np.testing.assert_array_equal(kf.gyro_bias, learnt)
    np.testing.assert_allclose(np.diag(kf.p)[10:], variance)
    np.testing.assert_array_equal(kf.x, np.zeros(10))
    np.testing.assert_allclose(kf.p[:10, :10], CONFIG_DEFAULT.initial_covariance()[:10, :10])


def test_filters_of_one_model_share_read_only_tables():
    """A batch of loops on one design builds its discretizations once (they took 90 % of a
    4-plant benchmark run); shared, they must not be writable."""
    first, second = estimator(), estimator()
    assert first._tables is second._tables
    first.predict(T, np.ones(2))
    np.testing.assert_array_equal(second.x, np.zeros(10))
    with pytest.raises(ValueError, match="read-only"):
        first._transition(round(T / 1e-4))[0][0, 0] = 2.0
