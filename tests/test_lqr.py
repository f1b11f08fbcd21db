"""LQR design: Bryson's rule, the discrete gain, validation of weights and model."""

from dataclasses import replace

import control
import numpy as np
import pytest
from pamplate_control.config import design, load_controller_config
from pamplate_control.lqr import (
    BrysonLimits,
    bryson_weights,
    design_lqr,
    discretize,
    unstabilizable_modes,
    validate_weights,
    weight_matrix,
)
from pamplate_sim.plant import linear_model, load_plant_params
from ros_processes import CONFIG

PARAMS = load_plant_params(CONFIG / "plant.yaml")
LIMITS = BrysonLimits(position=0.05, velocity=0.2, angle=0.05, angular_rate=0.5, pressure_difference=1e5, voltage=2.0)


def test_bryson_rule_builds_the_documented_weights():
    q, r = bryson_weights(LIMITS)
    per_axis = [0.05, 0.2, 0.05, 0.2, 0.05, 0.5, 0.05, 0.5, 1e5, 1e5]  # state order of the paper's Eq. 23
    np.testing.assert_allclose(q, np.diag(1.0 / np.square(per_axis)))
    np.testing.assert_allclose(r, np.eye(2) / 4.0)


def test_bryson_limits_must_be_positive():
    with pytest.raises(ValueError, match="bryson.angle"):
        BrysonLimits(0.05, 0.2, -0.05, 0.5, 1e5, 2.0)


def test_discrete_design_is_stable_and_matches_python_control():
    q, r = bryson_weights(LIMITS)
    result = design_lqr(PARAMS, 0.005, q, r)
    assert np.all(np.abs(result.closed_loop_poles) < 1.0)
    eig = np.linalg.eigvals(result.ad - result.bd @ result.gain)
    assert np.all(np.abs(eig) < 1.0)
    a, b = linear_model(PARAMS)
    sampled = control.c2d(control.ss(a, b, np.eye(10), 0), 0.005, method="zoh")
    np.testing.assert_allclose(result.ad, sampled.A, rtol=1e-12, atol=1e-12)
    gain, _, _ = control.dlqr(sampled.A, sampled.B, q, r)
    np.testing.assert_allclose(result.gain, gain, rtol=1e-9, atol=1e-12)


def test_open_loop_is_unstable_and_feedback_has_the_stabilizing_sign():
    # the ball's weight tips the plate: poles near +-3.5 rad/s without the muscles' spring,
    # +-0.34 rad/s against it (sqrt(5/7 g m_b g / k_theta))
    sprung = PARAMS.with_springs(38.97)  # Tondu-Lopez at 1.5 bar, 0.2 m (plant.yaml)
    assert np.linalg.eigvals(linear_model(sprung)[0]).real.max() == pytest.approx(
        np.sqrt(5 / 7 * PARAMS.gravity * PARAMS.ball_mass * PARAMS.gravity / sprung.muscle_stiffness_x), rel=0.05
    )
    assert np.linalg.eigvals(linear_model(PARAMS)[0]).real.max() > 3.0  # plant.yaml: no spring
    gain = design_lqr(PARAMS, 0.005, *bryson_weights(LIMITS)).gain
    # Ball at +x: the controller raises the +x edge (voltage above neutral) so it rolls back.
    assert (-gain @ np.eye(10)[0])[0] > 0
    assert (-gain @ np.eye(10)[2])[1] > 0


def test_default_config_design_is_stable_at_other_rates():
    config = load_controller_config(CONFIG / "controller.yaml")
    for rate in (100.0, 200.0, 500.0):
        result = design(PARAMS, replace(config, rate=rate))
        assert result.period == pytest.approx(1 / rate)
        assert np.abs(result.closed_loop_poles).max() < 1.0


@pytest.mark.parametrize(
    "q, r, reason",
    [
        (-np.eye(10), np.eye(2), "Q must be positive semidefinite"),
        (np.eye(10), np.zeros((2, 2)), "R must be positive definite"),
        (np.eye(10), np.array([[1.0, 2.0], [0.0, 1.0]]), "R must be symmetric"),
        (np.eye(10), np.diag([1.0, np.nan]), "R has a non-finite"),
        (np.eye(9), np.eye(2), "Q must be 10x10"),
    ],
)
def test_bad_weights_are_refused_with_the_reason(q, r, reason):
    with pytest.raises(ValueError, match=reason):
        validate_weights(q, r)
    with pytest.raises(ValueError, match=reason):
        design_lqr(PARAMS, 0.005, q, r)


def test_positive_semidefinite_q_is_accepted():
    q = np.diag([1.0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0])
    result = design_lqr(PARAMS, 0.005, q, np.eye(2))
    assert np.abs(result.closed_loop_poles).max() < 1.0


def test_weight_matrix_takes_diagonal_or_full():
    np.testing.assert_array_equal(weight_matrix([1, 2], 2, "lqr.r"), np.diag([1.0, 2.0]))
    np.testing.assert_array_equal(weight_matrix([1, 2, 3, 4], 2, "lqr.r"), [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(ValueError, match="lqr.r needs 2 diagonal or 4"):
        weight_matrix([1, 2, 3], 2, "lqr.r")


def test_unstabilizable_pair_is_detected():
    a, b = linear_model(PARAMS)
    ad, bd = discretize(a, b, 0.005)
    assert unstabilizable_modes(ad, bd) == []
    bd_x_only = bd.copy()
    bd_x_only[:, 1] = 0.0  # valve y disconnected: the unstable y-axis modes cannot be moved
    bad = unstabilizable_modes(ad, bd_x_only)
    assert len(bad) >= 1 and all(abs(z) >= 1.0 for z in bad)


def test_bad_period_is_refused():
    with pytest.raises(ValueError, match="control period"):
        design_lqr(PARAMS, 0.0, *bryson_weights(LIMITS))
