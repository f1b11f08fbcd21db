"""Trajectories: derivatives consistent up to the snap, smooth switching, feasibility."""

import numpy as np
import pytest
from pamplate_control.config import read_parameters
from pamplate_control.feedforward import feedforward_from_model
from pamplate_control.trajectories import (
    Center,
    Circle,
    Figure8,
    Square,
    Transition,
    Waypoints,
    check_feasible,
)
from pamplate_sim.plant import linear_model, load_plant_params
from ros_processes import CONFIG

from pamplate_control import reference_config

PARAMS = load_plant_params(CONFIG / "plant.yaml")
FF = feedforward_from_model(*linear_model(PARAMS))
DEFAULTS = read_parameters(CONFIG / "reference.yaml", "reference")
LIMITS = reference_config.limits(DEFAULTS, PARAMS)

TRAJECTORIES = [
    Center(0.02, -0.03),
    Circle(0.0, 0.0, 0.1, 10.0),
    Circle(0.01, 0.02, 0.05, 6.0, direction=-1),
    Figure8(0.0, 0.0, 0.1, 0.08, 10.0),
    Square(0.0, 0.0, 0.15, 12.0),
    Waypoints([(0.0, 0.0), (0.1, 0.05), (-0.05, 0.08)], 3.0),
    Transition(Center(0.0, 0.0), 4.0, Circle(0.0, 0.0, 0.1, 10.0), 2.0),
]


@pytest.mark.parametrize("trajectory", TRAJECTORIES, ids=lambda t: t.name)
def test_each_derivative_is_the_time_derivative_of_the_one_before(trajectory):
    t = np.linspace(0.05, 14.0, 700)
    h = 1e-4
    here, ahead, behind = trajectory.sample(t), trajectory.sample(t + h), trajectory.sample(t - h)
    numeric = (ahead[:, :-1] - behind[:, :-1]) / (2 * h)
    scale = np.abs(here[:, 1:]).max() + 1e-9
    np.testing.assert_allclose(numeric, here[:, 1:], atol=1e-5 * scale * 100 + 1e-9)


def test_scalar_time_gives_one_sample():
    assert Circle(0.0, 0.0, 0.1, 10.0).sample(0.0).shape == (5, 2)
    assert Circle(0.0, 0.0, 0.1, 10.0).sample(np.zeros(3)).shape == (3, 5, 2)


def test_circle_geometry_and_direction():
    circle = Circle(0.01, 0.02, 0.1, 8.0)
    t = np.linspace(0, 8, 101)
    p = circle.sample(t)[:, 0] - (0.01, 0.02)
    np.testing.assert_allclose(np.hypot(*p.T), 0.1)
    np.testing.assert_allclose(p[0], (0.1, 0.0), atol=1e-12)
    assert circle.sample(2.0)[0, 1] - 0.02 == pytest.approx(0.1)  # a quarter turn counter-clockwise: +y
    assert Circle(0.0, 0.0, 0.1, 8.0, direction=-1).sample(2.0)[0, 1] == pytest.approx(-0.1)


def test_square_rests_at_each_corner():
    square = Square(0.0, 0.0, 0.2, 8.0)
    for k in range(5):
        sample = square.sample(2.0 * k)
        assert np.all(np.abs(sample[0]) == pytest.approx(0.1))
        np.testing.assert_allclose(sample[1:], 0.0, atol=1e-12)


def test_transition_starts_at_the_old_and_ends_on_the_new():
    old, new = Center(0.05, 0.0), Circle(0.0, 0.0, 0.1, 10.0)
    blend = Transition(old, 3.0, new, 2.0)
    np.testing.assert_allclose(blend.sample(0.0), old.sample(3.0), atol=1e-12)
    np.testing.assert_allclose(blend.sample(2.5), new.sample(2.5), atol=1e-12)


def test_default_trajectories_are_feasible():
    for trajectory in TRAJECTORIES:
        check_feasible(trajectory, FF, LIMITS)


@pytest.mark.parametrize(
    "trajectory, reason",
    [
        (Circle(0.0, 0.0, 0.14, 10.0), "leaves the plate: \\|y\\|"),
        (Center(0.2, 0.0), "leaves the plate: \\|x\\|"),
        (Circle(0.0, 0.0, 0.1, 1.0), "needs more than the valves can give: plate angle"),
        (Square(0.0, 0.0, 0.2, 1.0), "needs more than the valves can give"),
    ],
)
def test_infeasible_trajectories_are_refused_with_the_reason(trajectory, reason):
    with pytest.raises(ValueError, match=reason):
        check_feasible(trajectory, FF, LIMITS)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="radius"):
        Circle(0.0, 0.0, -0.1, 10.0)
    with pytest.raises(ValueError, match="direction"):
        Circle(0.0, 0.0, 0.1, 10.0, direction=2)
    with pytest.raises(ValueError, match="period"):
        Figure8(0.0, 0.0, 0.1, 0.1, 0.0)
    with pytest.raises(ValueError, match="at least two"):
        Waypoints([(0.0, 0.0)], 1.0)
