"""``ros2 launch pamplate_bringup pamplate.launch.py``: the graph for users of ROS 2 from apt.

The same nodes, YAML files and order as the Python launcher (``ros2 run
pamplate_bringup launch``), both taken from pamplate_bringup.graph. The launcher
adds what ``ros2 launch`` cannot do here: scenarios, the shutdown order (controller
first, driver last), the report.

    ros2 launch pamplate_bringup pamplate.launch.py mode:=sim reference:=circle record:=/tmp/run1/bag
    ros2 launch pamplate_bringup pamplate.launch.py mode:=hardware port:=/dev/ttyUSB0 namespace:=rig1
    ros2 launch pamplate_bringup pamplate.launch.py lockstep:=true   # simulated time, as launch --lockstep

The overrides (``reference:=``, ``port:=``, ``record:=``) go to each node in a parameters
file keyed like its own YAML (``/**/<node>``) and given after it, so they win over it (a
``parameters=[{...}]`` dict would be keyed ``/**``, which a node's own section beats).
"""

import tempfile
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from pamplate_bringup import graph


def _nodes(context):
    def arg(name):
        return LaunchConfiguration(name).perform(context)

    config_dir = Path(arg("config_dir") or Path(get_package_share_directory("pamplate_bringup")) / "config")
    parameters = {"reference": {graph.TRAJECTORY_PARAMETER: arg("reference")}} if arg("reference") else {}
    if arg("lockstep") == "true":
        if arg("mode") != "sim":
            raise ValueError("lockstep:=true needs mode:=sim (the rig runs in real time)")
        parameters = graph.lockstep_parameters(parameters, config_dir, record=bool(arg("record")))
    specs = graph.nodes(arg("mode"), record=Path(arg("record")) if arg("record") else None,
                        port=arg("port") or None, parameters=parameters)
    overrides_dir = Path(tempfile.mkdtemp(prefix="pamplate-launch-"))
    actions = []
    for spec in specs:
        spec.write_overrides(overrides_dir)
        node = Node(package=spec.package, executable=spec.executable, name=spec.name, output="screen",
                    namespace=arg("namespace") or None,
                    parameters=[str(p) for p in spec.all_params_files(config_dir, overrides_dir)])
        actions.append(node)
        # Like the Python launcher: one node gone ends the whole graph.
        actions.append(RegisterEventHandler(OnProcessExit(target_action=node, on_exit=[
            EmitEvent(event=Shutdown(reason=f"{spec.name} exited"))])))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="sim", choices=list(graph.MODES),
                              description="sim: simulator; hardware: Arduino driver"),
        DeclareLaunchArgument("port", default_value="", description="serial port of the Arduino (hardware)"),
        DeclareLaunchArgument("reference", default_value="", description="trajectory: center, circle, figure8, ..."),
        DeclareLaunchArgument("record", default_value="", description="bag directory to record to (empty: none)"),
        DeclareLaunchArgument("config_dir", default_value="", description="YAML directory (default: installed)"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of every node, e.g. rig1"),
        DeclareLaunchArgument("lockstep", default_value="false", choices=["true", "false"],
                              description="simulated time in lock-step with the controller (mode:=sim): the "
                                          "simulator advances one control period once the controller answered it"),
        OpaqueFunction(function=_nodes),
    ])
