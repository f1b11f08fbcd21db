"""The closed loop as real processes: simulator, controller and reference nodes over ROS topics.

Each runs as its own process, started like ``ros2 run``; the test only watches
(state/true, reference, controller/status) and uses the simulator's services and the
reference node's parameter service, as a user would. The graph runs in lock-step on
simulated time (the simulator advances each control period once the controller has
answered it; the nodes use_sim_time), so that a machine shared with other jobs makes
the run slower, never different: waits and windows below are in simulated seconds,
and the wall-clock timeouts only catch a graph that hangs. The real-time timing is
measured by bench/bench_control.py.
"""

import numpy as np
import pamplate_topics as topics
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from ros_processes import STARTUP, call_service, isolated_env, lockstep_timeout, start, stop, wait_for

from pamplate_msgs.msg import ControllerStatus
from pamplate_msgs.srv import PlaceBall, PushBall

SIM_TIME = ("--ros-args", "-p", "use_sim_time:=true")


def seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


class Watcher:
    def __init__(self, node):
        self.node = node
        self.states, self.references, self.status = [], [], []
        node.create_subscription(topics.STATE_TRUE.type, topics.STATE_TRUE.name, self._state, topics.STATE_TRUE.qos)
        node.create_subscription(topics.REFERENCE.type, topics.REFERENCE.name, self._reference, topics.REFERENCE.qos)
        node.create_subscription(
            topics.CONTROLLER_STATUS.type,
            topics.CONTROLLER_STATUS.name,
            self.status.append,
            topics.CONTROLLER_STATUS.qos,
        )

    def _state(self, msg):
        self.states.append((seconds(msg.header.stamp), msg.x, msg.y))

    def _reference(self, msg):
        self.references.append((seconds(msg.header.stamp), msg.x, msg.y))

    def wait(self, simulated):
        """Spin until ``simulated`` seconds of simulated time have passed (per state/true)."""
        start = self.states[-1][0]
        timeout = lockstep_timeout(simulated, startup=30.0)
        assert wait_for(lambda: self.states[-1][0] >= start + simulated, timeout, spin=self.node.spin_for)

    def window(self, seconds_back):
        """True ball positions of the last ``seconds_back`` and the reference at the same instants."""
        states = np.array(self.states)
        states = states[states[:, 0] >= states[-1, 0] - seconds_back]
        ref = np.array(self.references)
        x = np.interp(states[:, 0], ref[:, 0], ref[:, 1])
        y = np.interp(states[:, 0], ref[:, 0], ref[:, 2])
        return states, np.hypot(states[:, 1] - x, states[:, 2] - y)

    def call(self, service_type, name, request, timeout=10.0):
        return call_service(self.node, service_type, name, request, timeout)


@pytest.fixture
def graph(ros_node, tmp_path):
    env = isolated_env(ros_node.domain_id)
    logs = {name: tmp_path / f"{name}.log" for name in ("simulator", "controller", "reference")}
    processes = [
        start(
            "pamplate_sim",
            "simulator",
            "--ros-args",
            "-p",
            "seed:=7",
            "-p",
            "lockstep:=true",
            "-p",
            "realtime_priority:=0",
            env=env,
            log=logs["simulator"],
        ),
        start("pamplate_control", "controller", *SIM_TIME, "-p", "realtime_priority:=0", env=env,
              log=logs["controller"]),
        start("pamplate_control", "reference", *SIM_TIME, env=env, log=logs["reference"]),
    ]
    try:
        yield Watcher(ros_node), logs
    finally:
        codes = [stop(p) for p in processes]
        assert codes == [0, 0, 0], "\n".join(f"{k}:\n{v.read_text()}" for k, v in logs.items())


def test_stabilizes_rejects_a_push_and_follows_the_circle(graph, ros_node):
    watch, logs = graph

    def active():
        return bool(watch.status) and watch.status[-1].mode == ControllerStatus.MODE_ACTIVE

    last = lambda: watch.status[-1] if watch.status else "no status received"  # noqa: E731
    assert wait_for(active, STARTUP, spin=ros_node.spin_for), f"controller not active: {last()}"
    # The controller holds the centre without set-points: the graph is up once they arrive too.
    assert wait_for(lambda: len(watch.references) > 0, STARTUP, spin=ros_node.spin_for), "no set-points received"

    placed = watch.call(PlaceBall, topics.SIM_PLACE_BALL[0], PlaceBall.Request(x=0.08, y=-0.05))
    assert placed.success, placed.message
    watch.wait(4.0)
    states, error = watch.window(1.0)
    assert error.max() < 0.005, f"not settled at the centre: {error.max():.4f} m"

    pushed = watch.call(PushBall, topics.SIM_PUSH[0], PushBall.Request(dvx=0.15, dvy=-0.1))
    assert pushed.success, pushed.message
    watch.wait(0.3)
    _, error = watch.window(0.3)
    assert error.max() > 0.01  # the push did move the ball
    watch.wait(4.0)
    _, error = watch.window(1.0)
    assert error.max() < 0.005, f"push not rejected: {error.max():.4f} m"

    circle = Parameter(
        name="trajectory", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="circle")
    )
    result = watch.call(SetParameters, "/reference/set_parameters", SetParameters.Request(parameters=[circle]))
    assert result.results[0].successful, result.results[0].reason
    watch.wait(12.0)  # 2 s transition, then more than one 10 s lap
    states, error = watch.window(8.0)
    rms = np.sqrt(np.mean(error**2))
    assert rms < 0.008, f"circle RMS error {rms:.4f} m"
    radius = np.hypot(states[:, 1], states[:, 2])
    assert np.all(np.abs(radius - 0.1) < 0.015)
    angle = np.unwrap(np.arctan2(states[:, 2], states[:, 1]))
    assert angle[-1] - angle[0] > np.pi  # it goes round, counter-clockwise
    assert all(s.mode == ControllerStatus.MODE_ACTIVE for s in watch.status[-100:])
