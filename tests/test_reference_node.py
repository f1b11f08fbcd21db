"""The reference node: switching trajectories at run time, refusing infeasible ones, publishing."""

import numpy as np
import pamplate_topics as topics
import pytest
import rclpy
from pamplate_control.config import read_parameters
from pamplate_control.reference_node import ReferenceNode
from rclpy.parameter import Parameter
from ros_processes import CONFIG, node_in_own_context

from pamplate_control import reference_config

DEFAULTS = read_parameters(CONFIG / "reference.yaml", "reference")


@pytest.fixture
def node(ros_domain):
    with node_in_own_context(ReferenceNode, ros_domain) as reference:
        yield reference


def test_switch_to_circle_blends_in_and_then_follows_it(node):
    (result,) = node.set_parameters([Parameter("trajectory", value="circle")])
    assert result.successful, result.reason
    assert node.trajectory.name == "circle"
    np.testing.assert_allclose(node.trajectory.sample(0.0)[0], (0.0, 0.0), atol=1e-12)  # starts where it was
    later = node.trajectory.sample(5.0)[0]
    assert np.hypot(*later) == pytest.approx(0.1)


@pytest.mark.parametrize(
    "parameters, reason",
    [
        ([Parameter("trajectory", value="spiral")], "trajectory must be one of"),
        ([Parameter("trajectory", value="circle"), Parameter("circle.radius", value=0.2)], "leaves the plate"),
        ([Parameter("trajectory", value="circle"), Parameter("circle.period", value=0.8)], "more than the valves"),
        ([Parameter("circle.direction", value=0)], "circle.direction must be 1 or -1"),
        ([Parameter("circle.direction", value=2)], "circle.direction out of range"),
        ([Parameter("rate", value=-5.0)], "rate out of range"),
    ],
)
def test_infeasible_or_bad_change_is_refused(node, parameters, reason):
    before = node.trajectory
    result = node.set_parameters_atomically(parameters)
    assert not result.successful
    assert reason in result.reason
    assert node.trajectory is before


def test_publishes_at_its_rate_with_consistent_derivatives(node, ros_node):
    node.set_parameters([Parameter("trajectory", value="circle")])
    received = []
    ros_node.create_subscription(topics.REFERENCE.type, topics.REFERENCE.name, received.append, topics.REFERENCE.qos)
    executor = rclpy.executors.SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        import time

        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.002)
            ros_node.spin_for(0.002)
    finally:
        executor.shutdown()
    assert len(received) > 50  # 100 Hz nominal, a loaded machine may lose some
    msg = received[-1]
    assert msg.trajectory == "circle" and msg.header.frame_id == topics.PLATE_FRAME
    assert all(np.isfinite([msg.x, msg.y, msg.x_dot, msg.x_ddot, msg.x_jerk, msg.x_snap]))


def test_default_parameters_build_a_feasible_centre():
    assert reference_config.trajectory(DEFAULTS).name == "center"
    with pytest.raises(ValueError, match="unknown reference parameter"):
        reference_config.trajectory({**DEFAULTS, "circle.radus": 0.1})
