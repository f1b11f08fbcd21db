"""Stamp guards without ROS: the one stamp rule, the shared valve-command rule of the driver
and the simulator, and the controller's checks of samples and set-points against its clock."""

import copy
import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from pamplate_control.config import build_loop, load_controller_config
from pamplate_control.control_loop import ControlLoop
from pamplate_driver.commands import CommandConfig, CommandGate, CommandRefused
from pamplate_runtime.config import NODE_PARAMETERS
from pamplate_runtime.params_files import node_key
from pamplate_sim.plant import load_plant_params
from pamplate_sim.rig import SimulatedRig, SimulatorConfig
from pamplate_sim.sensors import load_sensor_configs
from ros_processes import CONFIG

from pamplate_control import failsafe
from pamplate_runtime import stamps

PARAMS = load_plant_params(CONFIG / "plant.yaml")
CONTROLLER = load_controller_config(CONFIG / "controller.yaml")
BASE = build_loop(PARAMS, CONTROLLER)  # designing one takes seconds on a busy machine: copied below


def fresh_loop(params=PARAMS, **failsafe_changes) -> ControlLoop:
    """A new loop (its own estimator and law) with the default design and these failsafe.* values."""
    base = copy.deepcopy(BASE)
    config = replace(CONTROLLER.failsafe, **failsafe_changes)
    return ControlLoop(params, base.law, base.estimator, base.feedforward, config)

PERIOD = CONTROLLER.period
INT32 = st.integers(-(2**31), 2**31 - 1)
UINT32 = st.integers(0, 2**32 - 1)
NS = st.integers(-(2**62), 2**62)
AGES = st.floats(allow_nan=True, allow_infinity=True)


def simulator_config(**changes) -> SimulatorConfig:
    values = yaml.safe_load((CONFIG / "simulator.yaml").read_text())[node_key("simulator")]["ros__parameters"]
    own = {k: v for k, v in values.items() if k not in ("touchscreen", "imu", *NODE_PARAMETERS)}
    return SimulatorConfig.from_mapping({**own, **changes})


def make_rig(**changes) -> SimulatedRig:
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    return SimulatedRig(PARAMS, touch, imu, simulator_config(**changes), np.random.default_rng(3))


# The rule -----------------------------------------------------------------------------


@given(INT32, UINT32)
def test_any_stamp_converts_without_raising(sec, nanosec):
    ns = stamps.to_ns(SimpleNamespace(sec=sec, nanosec=nanosec))
    assert ns == sec * 1_000_000_000 + nanosec
    assert stamps.to_seconds(SimpleNamespace(sec=sec, nanosec=nanosec)) == pytest.approx(ns * 1e-9)


@given(AGES, st.floats(1e-6, 1e3))
def test_an_age_is_accepted_exactly_within_the_limit_and_the_skew(age, max_age):
    refusal = stamps.check_age("sample", age, max_age, "x.max_age")
    accepted = -stamps.CLOCK_SKEW <= age <= max_age  # False for NaN
    assert (refusal is None) == accepted
    if refusal is not None:
        assert refusal.kind == (stamps.FUTURE if age < -stamps.CLOCK_SKEW else stamps.OLD)
        assert "sample is stamped" in refusal.reason
        assert ("use_sim_time" in refusal.reason) == (abs(age) > stamps.CLOCK_MISMATCH)
        if refusal.kind == stamps.OLD:
            assert "x.max_age" in refusal.reason


def test_zero_and_negative_stamps_are_old_not_errors():
    now = 1_797_333_809 * 10**9
    for sec in (0, -1, -(2**31)):
        refusal = stamps.check_stamp("command", stamps.to_ns(SimpleNamespace(sec=sec, nanosec=0)), now, 0.1)
        assert refusal.kind == stamps.OLD and "use_sim_time" in refusal.reason


# One valve-command rule for the driver and the simulator -------------------------------


SHARED_RIG = make_rig(command_max_age=0.1)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
    NS,
    st.integers(-(10**9), 10**9),
)
def test_the_driver_and_the_simulator_accept_exactly_the_same_commands(valve_x, valve_y, now_ns, offset_ns):
    """Same stamps, same clock reading, same max_age: the same verdict, for any input."""
    gate = CommandGate(CommandConfig(host_timeout=0.05, firmware_timeout=0.1, max_age=0.1), 0.0, 10.0)
    rig = SHARED_RIG
    try:
        gate.accept(valve_x, valve_y, 7, now_ns - offset_ns, now_ns)
        driver_refused = None
    except CommandRefused as refused:
        driver_refused = str(refused)
    simulator_refused = rig.receive(valve_x, valve_y, 7, now_ns - offset_ns, now_ns)
    assert (driver_refused is None) == (simulator_refused is None)
    if simulator_refused is not None:
        assert driver_refused.split(" (")[0] == simulator_refused.reason.split(" (")[0]
    else:
        assert rig.applied_input.tolist() == [valve_x, valve_y]


def test_the_simulator_refuses_what_it_used_to_apply():
    rig = make_rig()
    now = 50 * 10**9
    assert rig.receive(7.0, 7.0, 1, now - 10**9, now).kind == stamps.OLD  # 1 s old
    assert rig.receive(7.0, 7.0, 2, now + 50_000_000, now).kind == stamps.FUTURE  # 50 ms ahead
    assert rig.receive(7.0, 7.0, 3, -5 * 10**9, now).kind == stamps.OLD  # a negative stamp
    assert rig.applied_input.tolist() == [PARAMS.valve_neutral_voltage] * 2
    assert rig.refusals.counts == {stamps.OLD: 2, stamps.FUTURE: 1}
    assert rig.receive(7.0, 7.0, 4, now - 5_000_000, now) is None
    assert rig.applied_input.tolist() == [7.0, 7.0]


# The controller: samples ----------------------------------------------------------------


class Feed:
    """A control loop fed level-plate samples of a ball at rest, stamped ``lead`` s ahead of its clock."""

    def __init__(self, t=1000.0):
        self.loop = fresh_loop()
        self.t = t

    def samples(self, lead=0.0, touch=True, imu=True):
        if touch:
            self.loop.touchscreen(self.t + lead - 0.002, self.t + lead - 0.001, True, 0.01, -0.01)
        if imu:
            self.loop.imu(self.t + lead - 0.001, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))

    def run(self, seconds, lead=0.0, touch=True, imu=True):
        commands = []
        for _ in range(round(seconds / PERIOD)):
            self.t += PERIOD
            if touch or imu:
                self.samples(lead, touch, imu)
            commands.append(self.loop.step(self.t))
        return commands


def active_feed() -> Feed:
    feed = Feed()
    last = feed.run(0.3)[-1]
    assert last.mode == failsafe.MODE_ACTIVE, last.message
    return feed


def test_two_future_samples_do_not_keep_the_controller_active():
    feed = Feed()
    feed.samples(lead=30.0)
    feed.samples(lead=30.0)
    commands = feed.run(1.0, touch=False, imu=False)
    assert all(c.mode != failsafe.MODE_ACTIVE for c in commands)
    np.testing.assert_array_equal(commands[-1].voltage, PARAMS.valve_neutral_voltage)
    assert "no touchscreen data yet" in commands[-1].message and "ahead of this node's clock" in commands[-1].message
    assert feed.loop.refusals["touchscreen"].counts[stamps.FUTURE] == 2
    assert feed.loop.refusals["imu"].counts[stamps.FUTURE] == 2


def test_future_samples_beside_fresh_ones_do_not_extend_their_life():
    feed = active_feed()
    feed.samples(lead=5.0)  # a rogue's samples, then the sensors stop
    commands = feed.run(CONTROLLER.failsafe.touchscreen_timeout + 0.05, touch=False, imu=False)
    assert commands[-1].mode == failsafe.MODE_FAILSAFE
    assert commands[-1].faults & failsafe.FAULT_TOUCHSCREEN_STALE


def test_samples_within_the_skew_allowance_are_taken():
    feed = Feed()
    command = feed.run(0.3, lead=0.9 * stamps.CLOCK_SKEW)[-1]
    assert command.mode == failsafe.MODE_ACTIVE, command.message
    assert not feed.loop.refusals["touchscreen"].counts


def test_old_samples_are_refused_and_do_not_push_the_newest_stamp_back():
    feed = active_feed()
    feed.loop.touchscreen(feed.t - 10.0, feed.t - 10.0, True, 0.01, -0.01)  # a replayed sample
    command = feed.run(PERIOD)[-1]
    assert command.mode == failsafe.MODE_ACTIVE, command.message
    assert feed.loop.refusals["touchscreen"].counts[stamps.OLD] == 1


def test_a_sample_received_twice_is_fused_once():
    """A lock-step simulator repeats its first samples for a controller that joined late."""
    once, twice = Feed(), Feed()
    for period in range(round(0.2 / PERIOD)):
        for feed in (once, twice):
            feed.t += PERIOD
            feed.samples()
        twice.samples()
        if period:
            twice.loop.imu(twice.t - PERIOD - 0.001, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))  # the one before, again
        command, repeated = once.loop.step(once.t), twice.loop.step(twice.t)
    assert command.estimate[0] == pytest.approx(0.01, abs=1e-3)  # x: the samples were fused
    np.testing.assert_array_equal(repeated.estimate, command.estimate)
    assert not twice.loop.refusals["touchscreen"].counts and not twice.loop.refusals["imu"].counts


def test_a_periods_samples_are_fused_in_stamp_order_however_they_arrive():
    """Measured on a busy lock-step start: the first sample was lost, the next one came, then the
    simulator's repeat of both; ``taken`` must not drop the first as older than the next."""
    in_order, shuffled = Feed(), Feed()
    for _ in range(round(0.1 / PERIOD)):
        in_order.t += PERIOD
        shuffled.t += PERIOD
        first, second = ((t, (0.1 * math.sin(90 * t), 0.0, 0.0), (0.0, 0.0, 9.81)) for t in
                          (in_order.t - 0.004, in_order.t - 0.001))
        for sample in (first, second):
            in_order.loop.imu(*sample)
        for sample in (second, first, second):
            shuffled.loop.imu(*sample)
        in_order.loop.touchscreen(in_order.t - 0.002, in_order.t - 0.001, True, 0.01, -0.01)
        shuffled.loop.touchscreen(shuffled.t - 0.002, shuffled.t - 0.001, True, 0.01, -0.01)
        expected, command = in_order.loop.step(in_order.t), shuffled.loop.step(shuffled.t)
    assert expected.estimate is not None and np.any(expected.estimate[4:8] != 0.0)  # the gyro was fused
    np.testing.assert_array_equal(command.estimate, expected.estimate)


@pytest.mark.parametrize("offset, sim_time_on", [(-1_797_333_809.0, "controller"), (1_797_333_809.0, "sensors")])
def test_clocks_that_differ_by_decades_name_use_sim_time(offset, sim_time_on):
    """13.10: a controller on wall time against simulated stamps (and the reverse)."""
    feed = Feed(t=1_797_333_909.0 if offset < 0 else 100.0)
    command = feed.run(0.3, lead=offset)[-1]
    assert command.mode == failsafe.MODE_WAITING
    assert "use_sim_time is probably wrong" in command.message, command.message


# The controller: set-points ---------------------------------------------------------------


def reference(x=0.0, y=0.0, vx=0.0, vy=0.0, ax=0.0, ay=0.0):
    d = np.zeros((5, 2))
    d[0], d[1], d[2] = (x, y), (vx, vy), (ax, ay)
    return d


def test_a_future_stamped_reference_with_a_velocity_is_refused():
    """12: a reference at 5 cm, moving at 1 m/s, stamped 10 s ahead drove the ball off the plate."""
    feed = active_feed()
    feed.loop.reference(feed.t + 10.0, reference(0.05, 0.0, 1.0))
    command = feed.run(1.0)[-1]
    # Still the centre (within what the offset-free estimate shifts it by, < 1 um here).
    assert abs(command.reference_state[0]) < 1e-6 and abs(command.reference_state[1]) < 1e-6
    assert feed.loop.refusals["reference"].counts == {stamps.FUTURE: 1}


def test_a_reference_stamped_long_ago_is_refused():
    feed = active_feed()
    feed.loop.reference(feed.t - 3.0, reference(0.05))
    feed.run(PERIOD)
    assert feed.loop.refusals["reference"].counts == {stamps.OLD: 1}


@pytest.mark.parametrize(
    "bad, words",
    [
        (reference(0.17), "set-point x 0.17 m"),  # 1 cm from the 0.18 m edge: inside the 2 cm margin
        (reference(0.0, -0.14), "set-point y -0.14 m"),
        (reference(0.05, 0.0, 1.0), "set-point x"),  # carried forward it leaves the plate
        (reference(0.0, 0.0, 0.0, 0.0, 3.0), "plate angle"),  # 3 m/s^2 needs about 0.43 rad
    ],
)
def test_set_points_off_the_plate_or_beyond_the_actuators_are_refused(bad, words):
    feed = active_feed()
    feed.loop.reference(feed.t, reference(0.02, 0.01))
    feed.loop.reference(feed.t, bad)
    command = feed.run(PERIOD)[-1]
    assert command.mode == failsafe.MODE_ACTIVE
    assert command.reference_state[0] == pytest.approx(0.02) and command.reference_state[2] == pytest.approx(0.01)
    refusals = feed.loop.refusals["reference"]
    assert refusals.total == 1 and words in refusals.last.reason, refusals.last


def test_a_feedforward_voltage_beyond_the_valve_range_is_refused():
    """On this plant the angle and pressure limits come first (a snap needing 5 V needs 2 rad
    and 6 bar): lift them."""
    loop = fresh_loop(replace(PARAMS, pressure_difference_limit=1e7), max_plate_angle=10.0, reference_timeout=0.01)
    snap = np.zeros((5, 2))
    snap[4, 0] = 9000.0  # [m/s^4]: -0.6 mV per m/s^4 of feedforward, beyond the valve's -5 V
    loop.reference(100.0, snap)
    loop.step(100.0)
    assert "feedforward voltage off neutral" in loop.refusals["reference"].last.reason


def test_the_reference_margin_must_leave_a_plate():
    with pytest.raises(ValueError, match="failsafe.reference_edge_margin"):
        fresh_loop(reference_edge_margin=0.2)


SHARED_LOOP = fresh_loop()


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-0.3, 0.3),
    st.floats(-0.3, 0.3),
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
    st.floats(-5.0, 5.0),
    st.floats(-5.0, 5.0),
)
def test_any_accepted_set_point_stays_within_the_limits_while_it_is_used(x, y, vx, vy, ax, ay):
    loop = SHARED_LOOP  # no sensor data: only the set-point is taken or refused, at a later time each
    now = loop._last_step + 10.0 if loop._last_step is not None else 100.0
    refused = loop.refusals["reference"].total
    loop.reference(now, reference(x, y, vx, vy, ax, ay))
    loop.step(now)
    if loop.refusals["reference"].total > refused:
        return
    limits = loop.reference_limits
    for h in np.linspace(0.0, CONTROLLER.failsafe.reference_timeout, 41):
        d = loop._reference_at(now + h)
        x_ref, u_ff = loop.feedforward.reference(d)
        assert abs(d[0, 0]) <= limits.half_width + 1e-3 and abs(d[0, 1]) <= limits.half_length + 1e-3
        assert np.abs(x_ref[[4, 6]]).max() <= limits.max_angle * 1.01
        assert limits.input_low * 1.01 <= u_ff.min() and u_ff.max() <= limits.input_high * 1.01


# Conflicting publishers -------------------------------------------------------------------


@given(st.dictionaries(st.sampled_from(["reference", "touchscreen", "imu", "valve_command"]), st.integers(0, 5)))
def test_more_than_one_publisher_on_any_topic_is_a_fault_naming_it(counts):
    faults, reasons = failsafe.publisher_faults(counts)
    crowded = [topic for topic, n in counts.items() if n > 1]
    assert bool(faults) == bool(crowded)
    if crowded:
        assert faults == failsafe.FAULT_CONFLICTING_PUBLISHERS
        assert all(topic in reasons[0] for topic in crowded)


def test_a_second_rig_holds_the_valves_neutral_until_it_leaves():
    feed = active_feed()
    feed.loop.set_publisher_counts({"touchscreen": 2, "imu": 1, "reference": 1, "valve_command": 1})
    command = feed.run(PERIOD)[-1]
    assert command.mode == failsafe.MODE_FAILSAFE and command.faults & failsafe.FAULT_CONFLICTING_PUBLISHERS
    assert "2 on touchscreen" in command.message
    np.testing.assert_array_equal(command.voltage, PARAMS.valve_neutral_voltage)
    feed.loop.set_publisher_counts({"touchscreen": 1, "imu": 1, "reference": 1, "valve_command": 1})
    assert feed.run(0.3)[-1].mode == failsafe.MODE_ACTIVE


def test_refusal_counts_by_kind():
    refusals = stamps.Refusals()
    refusals.add(stamps.Refusal(stamps.OLD, "a"))
    refusals.add(stamps.Refusal(stamps.OLD, "b"))
    refusals.add(stamps.Refusal(stamps.FUTURE, "c"))
    assert refusals.counts == {stamps.OLD: 2, stamps.FUTURE: 1} and refusals.total == 3 and refusals.last.reason == "c"
