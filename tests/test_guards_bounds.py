"""Bounds without ROS: the simulator's services, its integrator output, and the reference
node's feasibility check of short transitions."""

from dataclasses import replace

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from pamplate_control.config import read_parameters
from pamplate_control.feedforward import feedforward_from_model
from pamplate_control.trajectories import Center, Circle, Square, Transition, check_feasible
from pamplate_runtime.config import NODE_PARAMETERS
from pamplate_runtime.params_files import node_key
from pamplate_sim.plant import linear_model, load_plant_params
from pamplate_sim.rig import MAX_BALL_SPEED, ImuSample, SimulatedRig, SimulatorConfig, TouchSample
from pamplate_sim.sensors import load_sensor_configs
from ros_processes import CONFIG

from pamplate_control import failsafe, reference_config

PARAMS = load_plant_params(CONFIG / "plant.yaml")
FF = feedforward_from_model(*linear_model(PARAMS))
LIMITS = reference_config.limits(read_parameters(CONFIG / "reference.yaml", "reference"), PARAMS)
HALF = (PARAMS.plate_width / 2, PARAMS.plate_length / 2)
FINITE = st.floats(allow_nan=False, allow_infinity=False)
ANY = st.floats(allow_nan=True, allow_infinity=True)


def make_rig(params=PARAMS) -> SimulatedRig:
    values = yaml.safe_load((CONFIG / "simulator.yaml").read_text())[node_key("simulator")]["ros__parameters"]
    own = {k: v for k, v in values.items() if k not in ("touchscreen", "imu", *NODE_PARAMETERS)}
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    return SimulatedRig(params, touch, imu, SimulatorConfig.from_mapping(own), np.random.default_rng(5))


RIG = make_rig()


# Services -------------------------------------------------------------------------------


def test_absurd_pushes_and_placements_are_refused_with_the_reason():
    rig = make_rig()
    assert "above 2.0 m/s" in rig.push(0.0, 0.0, 1e300, 0.0)
    assert "above 2.0 m/s" in rig.place_ball(0.0, 0.0, 0.0, -1e300)
    assert "above 2.0 m/s" in rig.push(0.0, 0.0, 1.5, 1.5)  # 2.1 m/s together
    assert rig.state.tolist() == [0.0] * 10  # nothing changed
    assert rig.push(0.0, 0.0, 1.0, -1.0) is None


@settings(max_examples=300, deadline=None)
@given(ANY, ANY, ANY, ANY)
def test_a_push_is_done_exactly_when_the_ball_stays_on_the_plate_and_below_the_speed_limit(dx, dy, dvx, dvy):
    RIG.place_ball(0.02, -0.01, 0.1, 0.0)
    before = RIG.state
    error = RIG.push(dx, dy, dvx, dvy)
    x, y, vx, vy = before[0] + dx, before[2] + dy, before[1] + dvx, before[3] + dvy
    allowed = (
        np.all(np.isfinite([dx, dy, dvx, dvy]))
        and abs(x) <= HALF[0]
        and abs(y) <= HALF[1]
        and np.hypot(vx, vy) <= MAX_BALL_SPEED
    )
    assert (error is None) == bool(allowed), error
    after = RIG.state
    assert np.all(np.isfinite(after))
    if error is not None:
        np.testing.assert_array_equal(after, before)


@settings(max_examples=300, deadline=None)
@given(ANY, ANY, ANY, ANY)
def test_a_placement_is_done_exactly_when_it_is_on_the_plate_and_below_the_speed_limit(x, y, vx, vy):
    error = RIG.place_ball(x, y, vx, vy)
    allowed = (
        np.all(np.isfinite([x, y, vx, vy])) and abs(x) <= HALF[0] and abs(y) <= HALF[1]
        and np.hypot(vx, vy) <= MAX_BALL_SPEED
    )
    assert (error is None) == bool(allowed), error
    assert np.all(np.isfinite(RIG.state))


def test_a_diverging_integration_silences_the_sensors_instead_of_publishing_nan():
    """12: a valve time constant below what the 5 ms step resolves made the simulator output NaN."""
    rig = make_rig(replace(PARAMS, valve_time_constant=1e-4))
    rig.command(np.array([6.0, 5.0]))
    samples = []
    for k in range(1, 11):
        samples += rig.advance_to(0.05 * k)
    assert rig.diverged and "diverged" in rig.diverged
    for sample in samples:
        if isinstance(sample, ImuSample):
            assert np.all(np.isfinite(sample.state)) and np.all(np.isfinite(sample.reading.gyro))
            assert np.all(np.isfinite(sample.reading.accel))
            assert np.all(np.abs(sample.state[8:10]) <= 2 * PARAMS.pressure_difference_limit)
        elif sample.reading.touching[0]:
            assert np.isfinite(sample.reading.x[0]) and np.isfinite(sample.reading.y[0])
    assert not rig.advance_to(0.6)  # silent from then on
    rig.set_params(PARAMS)
    assert rig.reset() is None and rig.diverged is None
    assert [s for s in rig.advance_to(0.7) if isinstance(s, TouchSample)]  # back after sim/reset


# The reference node: every transition, however short ---------------------------------------


@pytest.mark.parametrize("blend", [1e-3, 4e-3, 0.02])
def test_a_transition_too_short_to_follow_is_refused(blend):
    """Samples 5 ms apart saw a 1 ms blend from the centre onto the circle as two feasible points."""
    with pytest.raises(ValueError, match="needs more than the valves can give"):
        check_feasible(Transition(Center(), 3.0, Circle(0.0, 0.0, 0.1, 10.0), blend), FF, LIMITS)


def test_the_default_transition_stays_feasible_and_as_cheap_to_check():
    blend = Transition(Center(), 3.0, Circle(0.0, 0.0, 0.1, 10.0), 2.0)
    check_feasible(blend, FF, LIMITS)
    assert len(blend.check_times()) < 2 * (12.0 / 0.005)  # 5 ms samples, as before


def test_a_change_during_a_short_blend_checks_the_old_blend_finely_too():
    short = Transition(Center(), 0.0, Circle(0.0, 0.0, 0.1, 10.0), 0.001)
    again = Transition(short, 0.0, Center(), 2.0)  # switched back at once: the 1 ms blend is inside
    times = again.check_times()
    assert np.diff(times[times <= 0.001]).max() <= 0.001 / 100
    assert len(times) < 3 * 2.0 / 0.005  # and only there that finely
    with pytest.raises(ValueError):
        check_feasible(again, FF, LIMITS)


@settings(max_examples=40, deadline=None)
@given(st.floats(1e-4, 10.0), st.floats(0.02, 0.1), st.floats(3.0, 30.0))
def test_an_accepted_transition_is_feasible_at_every_instant(blend, radius, period):
    """Whatever check_feasible accepts, a dense independent sampling of the blend finds within the limits."""
    transition = Transition(Square(0.0, 0.0, 0.1, 12.0), 1.0, Circle(0.0, 0.0, radius, period), blend)
    try:
        check_feasible(transition, FF, LIMITS)
    except ValueError:
        return
    t = np.random.default_rng(0).uniform(0.0, blend, 4000)
    samples = transition.sample(t)
    angles = np.einsum("kij,mkj->mi", FF.state_gain, samples)[:, [4, 6]]
    voltages = np.einsum("kij,mkj->mi", FF.input_gain, samples)
    assert np.abs(angles).max() <= LIMITS.max_angle * 1.01
    assert np.abs(voltages).max() <= LIMITS.max_voltage * 1.01


# The controller's set-point limits, as a pure function ---------------------------------------


LIMITS_CONTROLLER = failsafe.ReferenceLimits(0.16, 0.125, 0.15, 6e5, -5.0, 5.0)


@given(st.lists(st.tuples(*[FINITE] * 8), min_size=1, max_size=9))
def test_reference_refusal_is_exactly_a_broken_limit(rows):
    a = np.array(rows)
    positions, angles, pressures, inputs = a[:, 0:2], a[:, 2:4], a[:, 4:6], a[:, 6:8]
    reason = failsafe.reference_refusal(a, LIMITS_CONTROLLER)
    within = (
        np.all(np.abs(positions[:, 0]) <= 0.16)
        and np.all(np.abs(positions[:, 1]) <= 0.125)
        and np.all(np.abs(angles) <= 0.15)
        and np.all(np.abs(pressures) <= 6e5)
        and np.all(np.abs(inputs) <= 5.0)
    )
    assert (reason is None) == bool(within), reason
