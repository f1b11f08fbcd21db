"""The controller node's parameters: run-time changes validated by designing first; bad start-up values."""

import subprocess

import numpy as np
import pamplate_topics as topics
import pytest
from pamplate_control.controller_node import DIAGNOSTICS_PERIOD, ControllerNode
from rclpy.parameter import Parameter
from ros_processes import executable, isolated_env, node_in_own_context, wait_for


@pytest.fixture
def node(ros_domain):
    with node_in_own_context(ControllerNode, ros_domain) as controller:
        yield controller


@pytest.mark.parametrize(
    "parameter, reason",
    [
        (Parameter("bryson.voltage", value=-1.0), "Parameter bryson.voltage out of range"),
        (Parameter("lqr.r", value=[-1.0, 1.0]), "R must be positive definite"),
        (Parameter("lqr.q", value=[1.0] * 9), "lqr.q needs 10 diagonal or 100"),
        (Parameter("rate", value=0.0), "Parameter rate out of range"),
        (Parameter("estimator.gyro_rate", value=0.0), "Parameter estimator.gyro_rate out of range"),
    ],
)
def test_bad_change_is_refused_with_the_reason_and_the_gains_stay(node, parameter, reason):
    gain = node.loop.design.gain.copy()
    (result,) = node.set_parameters([parameter])
    assert not result.successful
    assert reason in result.reason
    np.testing.assert_array_equal(node.loop.design.gain, gain)


def test_accepted_change_recomputes_the_gains(node):
    gain = node.loop.design.gain.copy()
    (result,) = node.set_parameters([Parameter("bryson.position", value=0.02)])
    assert result.successful, result.reason
    assert np.abs(node.loop.design.gain[0, 0]) > 1.2 * np.abs(gain[0, 0])  # tighter position weight
    # R = 400 (0.05 V): 16x the default's 25, which outweighs the 4x position weight
    (result,) = node.set_parameters([Parameter("lqr.r", value=[400.0, 400.0])])
    assert result.successful, result.reason
    assert np.abs(node.loop.design.gain).max() < np.abs(gain).max()


def test_rate_change_redesigns_for_the_new_period(node):
    (result,) = node.set_parameters([Parameter("rate", value=100.0)])
    assert result.successful, result.reason
    assert node.loop.design.period == pytest.approx(0.01)
    assert node._timer.timer_period_ns == 10_000_000  # the timer follows the new rate


def test_diagnostics_come_from_a_tick_after_its_command_once_a_period(node, ros_node):
    """A timer of their own, due together with a tick, sometimes ran first and made it late."""
    assert [t.timer_period_ns for t in node.timers] == [5_000_000]  # the control timer only
    received = []
    ros_node.create_subscription(
        topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name, received.append, topics.DIAGNOSTICS.qos
    )
    assert wait_for(lambda: node._diagnostics.get_subscription_count() > 0, 30)

    def sent_counts() -> list[str]:
        ros_node.spin_for(0.5)  # the controller itself is not spun: only these ticks run
        return [{kv.key: kv.value for kv in m.status[0].values}["commands sent"] for m in received]

    node._tick()
    node._tick()
    assert sent_counts() == ["1"]  # after the first tick's command, not before
    node._diagnostics_due -= DIAGNOSTICS_PERIOD  # one period later
    node._tick()
    assert sent_counts() == ["1", "3"]


def test_bad_start_up_value_stops_the_node_naming_it(ros_domain):
    result = subprocess.run(
        [str(executable("pamplate_control", "controller")), "--ros-args", "-p", "failsafe.imu_timeout:=-0.1"],
        capture_output=True,
        text=True,
        env=isolated_env(ros_domain),
        timeout=60,
    )
    assert result.returncode != 0
    assert "failsafe.imu_timeout" in result.stderr + result.stdout
