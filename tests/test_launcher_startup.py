"""The launcher's start-up against stand-in nodes: what it waits for before t = 0, and how
it names a node that dies meanwhile. Each stand-in is a small rclpy process under the
node's name, doing what the real node did on a busy CI run."""

from __future__ import annotations

import sys
import time

import pytest
from pamplate_bringup.launcher import BadParameters, Launch
from pamplate_bringup.processes import Supervisor
from pamplate_bringup.scenario import Scenario
from ros_processes import CONFIG, isolated_env

from pamplate_bringup import graph


def launch_stand_in(tmp_path, monkeypatch, ros_domain, name: str, script: str, scenario: Scenario, out=sys.stdout,
                    parameters=None):
    """Launch running ``script`` (its first argument: a scratch path) as the node ``name``."""
    path = tmp_path / f"{name}_stand_in.py"
    path.write_text(script)
    spec = graph.NodeSpec("pamplate_bringup", name, name, None, stop_rank=0, parameters=parameters or {}, plant=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain))
    supervisor = Supervisor(out=out, log_dir=tmp_path)
    launch = Launch([spec], CONFIG, tmp_path, scenario, supervisor, isolated_env(ros_domain), startup_timeout=120.0)
    monkeypatch.setattr(launch, "commands", lambda: {name: [sys.executable, str(path), str(tmp_path / "scratch")]})
    return launch, supervisor


REFUSING_NODE = """
import sys, time, rclpy
rclpy.init()
node = rclpy.create_node("simulator", start_parameter_services=False)
time.sleep(2.0)  # on the graph, no parameter services: then it refuses its parameters
sys.exit(2)
"""


def test_a_node_that_refuses_its_parameters_after_joining_the_graph_is_a_bad_parameter(
        tmp_path, monkeypatch, ros_domain):
    """Not "offers no parameter services" once the deadline passed (a CI run: exit 1 for exit 2)."""
    launch, supervisor = launch_stand_in(tmp_path, monkeypatch, ros_domain, "simulator", REFUSING_NODE,
                                         Scenario(name=""), parameters={"seed": 3})
    try:
        with pytest.raises(BadParameters, match="node simulator died \\(exit code 2\\)"):
            launch.run()
    finally:
        supervisor.stop(["simulator"])


SLOW_CONTROLLER = """
import sys, time, rclpy, pamplate_topics
rclpy.init()
node = rclpy.create_node("controller")  # on the graph at once, as the real one while it designs
time.sleep(5.0)
status = pamplate_topics.CONTROLLER_STATUS
publisher = node.create_publisher(status.type, status.name, status.qos)
with open(sys.argv[1], "w") as scratch:
    scratch.write(repr(time.monotonic()))
message = status.type(mode=status.type.MODE_WAITING, message="waiting for the touchscreen")
try:
    while True:
        publisher.publish(message)
        time.sleep(0.05)
except KeyboardInterrupt:
    pass
"""


class TimedLines:
    """A Supervisor's ``out`` that keeps each write with its monotonic time."""

    def __init__(self):
        self.lines: list[tuple[float, str]] = []

    def write(self, text: str) -> None:
        self.lines.append((time.monotonic(), text))

    def flush(self) -> None:
        pass


def test_the_graph_is_up_only_once_the_controller_runs(tmp_path, monkeypatch, ros_domain):
    """A CI run beside two CPU hogs: the controller was on the graph 14 s before its design was
    done, the launcher said "graph is up" after 1 s, and the 6 s hardware run recorded no command."""
    out = TimedLines()
    launch, supervisor = launch_stand_in(tmp_path, monkeypatch, ros_domain, "controller", SLOW_CONTROLLER,
                                         Scenario(name="", mode="hardware", duration=0.5), out=out)
    try:
        launch.run()
    finally:
        supervisor.stop(["controller"])
    up = next(t for t, text in out.lines if "graph is up" in text)
    publishing = tmp_path / "scratch"
    assert publishing.exists() and up > float(publishing.read_text()), "up before the controller's first status"
