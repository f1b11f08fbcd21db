"""The law switched in a running controller process (``ros2 param set /controller law mpc``).

Simulator, controller and reference as processes on simulated time (as in
test_closed_loop_processes.py); the test uses the controller's parameter service as
``ros2 param set`` does and watches controller/status and state/true.
"""

import numpy as np
import pamplate_topics as topics
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from ros_processes import wait_for
from test_closed_loop_processes import graph  # noqa: F401 (the fixture)

from pamplate_msgs.msg import ControllerStatus
from pamplate_msgs.srv import PlaceBall


def set_controller(watch, name, value):
    """One parameter through /controller/set_parameters: (successful, reason)."""
    if isinstance(value, str):
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    else:
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    request = SetParameters.Request(parameters=[Parameter(name=name, value=v)])
    (result,) = watch.call(SetParameters, "/controller/set_parameters", request).results
    return result.successful, result.reason


def test_law_switches_at_run_time_keeping_the_ball_and_a_bad_design_is_refused(graph, ros_node):  # noqa: F811
    watch, _ = graph
    active = lambda: bool(watch.status) and watch.status[-1].mode == ControllerStatus.MODE_ACTIVE  # noqa: E731
    assert wait_for(active, 180, spin=ros_node.spin_for), "controller not active"  # start-up: 60 s at load 20
    # The controller holds the centre without set-points: the graph is up once they arrive too.
    assert wait_for(lambda: len(watch.references) > 0, 180, spin=ros_node.spin_for), "no set-points received"
    assert watch.status[-1].controller == "lqr"
    assert watch.call(PlaceBall, topics.SIM_PLACE_BALL[0], PlaceBall.Request(x=0.06, y=-0.04)).success
    watch.wait(3.0)
    assert watch.window(0.5)[1].max() < 0.005  # settled under LQR

    assert set_controller(watch, "law", "mpc") == (True, "")
    switched = len(watch.status)
    watch.wait(1.0)
    after = watch.status[switched:]
    assert after[-1].controller == "mpc"
    assert all(s.mode == ControllerStatus.MODE_ACTIVE for s in after)  # no estimator restart
    assert watch.window(1.0)[1].max() < 0.005  # the ball kept through the switch
    solved = [s for s in after if s.controller == "mpc" and not s.fell_back]
    assert solved and all(s.solve_time > 0 for s in solved)

    assert watch.call(PlaceBall, topics.SIM_PLACE_BALL[0], PlaceBall.Request(x=0.1, y=0.0)).success
    placed = len(watch.status)
    watch.wait(3.0)
    assert watch.window(0.5)[1].max() < 0.005  # settled under MPC
    bound = [s for s in watch.status[placed:] if s.constraint_active]
    assert bound  # the plate angle limit was met
    assert all(s.iterations > 0 for s in bound)  # and OSQP solved those periods (not the closed form)

    ok, reason = set_controller(watch, "mpc.edge_margin", 0.2)
    assert not ok and "mpc.edge_margin 0.2 m leaves no room on the plate" in reason
    ok, reason = set_controller(watch, "law", "pid")
    assert not ok and "law must be one of lqr, mpc" in reason
    watch.wait(0.2)
    assert watch.status[-1].controller == "mpc"  # the running law stays

    assert set_controller(watch, "law", "lqr") == (True, "")
    watch.wait(0.5)
    assert watch.status[-1].controller == "lqr"
    assert np.all(np.array([s.mode for s in watch.status[-50:]]) == ControllerStatus.MODE_ACTIVE)
