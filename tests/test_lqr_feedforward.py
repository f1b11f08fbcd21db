"""Feedforward: the reference state and input satisfy the linear model they come from."""

import numpy as np
import pytest
from pamplate_control.feedforward import ORDER, feedforward_from_model
from pamplate_sim.plant import linear_model, load_plant_params
from ros_processes import CONFIG

PARAMS = load_plant_params(CONFIG / "plant.yaml")
A, B = linear_model(PARAMS)
FF = feedforward_from_model(A, B)


def polynomial_derivatives(coefficients, t):
    """Derivatives 0..ORDER+1 of sum c_k t^k, per axis: (ORDER+2, 2)."""
    out = np.zeros((ORDER + 2, 2))
    for axis, c in enumerate(coefficients):
        poly = np.polynomial.Polynomial(c)
        for k in range(ORDER + 2):
            out[k, axis] = poly.deriv(k)(t) if k else poly(t)
    return out


def test_reference_follows_the_model_exactly_for_a_quartic():
    # Fifth derivative zero: the truncated series is exact.
    coefficients = ([0.02, -0.01, 0.03, 0.004, -0.002], [-0.01, 0.02, -0.02, 0.003, 0.001])
    for t in (0.0, 0.7, 1.9):
        d = polynomial_derivatives(coefficients, t)
        x_ref, u_ff = FF.reference(d[: ORDER + 1])
        x_dot, _ = FF.reference(d[1 : ORDER + 2])  # d/dt of a linear map of the derivatives
        np.testing.assert_allclose(x_dot, A @ x_ref + B @ u_ff, rtol=1e-9, atol=1e-9)
        assert x_ref[0] == pytest.approx(d[0, 0]) and x_ref[2] == pytest.approx(d[0, 1])
        assert x_ref[1] == pytest.approx(d[1, 0]) and x_ref[3] == pytest.approx(d[1, 1])


def test_static_offset_needs_the_torque_of_the_ball_weight():
    # Ball held at x = 5 cm: the plate must be level-ish and the muscles hold m_b g x.
    d = np.zeros((ORDER + 1, 2))
    d[0] = (0.05, 0.0)
    x_ref, u_ff = FF.reference(d)
    torque = PARAMS.torque_gain * x_ref[8]
    # Ball at rest needs theta with g sin(theta) = 0 ... and the plate equation m_b g (x - r theta) = K dp.
    assert x_ref[4] == pytest.approx(0.0, abs=1e-12)
    assert torque == pytest.approx(PARAMS.ball_mass * PARAMS.gravity * 0.05, rel=1e-9)
    assert u_ff[0] == pytest.approx(x_ref[8] / PARAMS.valve_gain_x, rel=1e-9)
    assert u_ff[1] == 0.0


def test_circle_needs_the_plate_angle_of_its_centripetal_acceleration():
    omega, radius = 2 * np.pi / 10, 0.1
    d = np.zeros((ORDER + 1, 2))
    d[:, 0] = radius * omega ** np.arange(ORDER + 1) * np.array([1, 0, -1, 0, 1])  # x = R cos(wt) at t = 0
    x_ref, _ = FF.reference(d)
    # Ball acceleration -R w^2 comes (mostly) from the tilt: 5/7 g theta = R w^2.
    assert x_ref[4] == pytest.approx(7 / 5 * radius * omega**2 / PARAMS.gravity, rel=0.02)


def test_model_with_a_pole_at_zero_is_refused():
    a, b = linear_model(PARAMS, simplified=True)
    with pytest.raises(ValueError, match="pole at s = 0"):
        feedforward_from_model(a, b)
