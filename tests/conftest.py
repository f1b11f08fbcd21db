"""Shared fixtures: an rclpy context for in-test nodes, isolated to loopback."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

sys.path.insert(0, str(Path(__file__).parent))

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))

# No per-example time limit: hypothesis's 200 ms deadline is a wall-clock check, and at
# load 65-80 on the 2 cores it failed examples that take 20 ms idle (speed is bench/'s).
settings.register_profile("pamplate", deadline=None)
settings.load_profile("pamplate")


@pytest.fixture(autouse=True)
def _release_test_domains():
    """The domains a test took are free again once its processes are stopped."""
    from ros_processes import held_domains, release_domains_since

    mark = held_domains()
    yield
    release_domains_since(mark)


@pytest.fixture
def ros_domain():
    """A fresh ROS domain id for one test's graph of processes."""
    from ros_processes import next_domain

    return next_domain()


@pytest.fixture
def ros_node(ros_domain):
    """An rclpy node in its own context on ``ros_domain``; spin with ``ros_node.spin_for(s)``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node("pamplate_test_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin_for(seconds: float) -> None:
        import time

        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    node.spin_for = spin_for
    node.domain_id = ros_domain
    try:
        yield node
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
