"""The graph description shared by the launcher and the ``ros2 launch`` file, and scenarios."""

from __future__ import annotations

import runpy
import sys
import types
from pathlib import Path

import pytest
import yaml
from pamplate_bringup.launcher import build_scenario, parser
from pamplate_bringup.scenario import ScenarioError, load_scenarios, parse_scenario
from pamplate_runtime.params_files import node_key
from ros_processes import CONFIG, share

from pamplate_bringup import graph

LAUNCH_FILE = Path(__file__).resolve().parents[1] / "src/pamplate_bringup/launch/pamplate.launch.py"


def test_sim_graph_order_and_files(tmp_path):
    nodes = graph.nodes("sim", record=Path("/tmp/x/bag"))
    assert [n.name for n in nodes] == ["recorder", "reference", "controller", "simulator"]
    assert [n.name for n in graph.stop_order(nodes)] == ["controller", "reference", "recorder", "simulator"]
    sim = nodes[-1]
    assert (sim.package, sim.executable) == ("pamplate_sim", "simulator")
    assert sim.ros_arguments(CONFIG, tmp_path) == ["--ros-args", "--params-file", str(CONFIG / "plant.yaml"),
                                                   "--params-file", str(CONFIG / "simulator.yaml")]
    recorder = nodes[0]
    assert recorder.ros_arguments(CONFIG, tmp_path) == ["--ros-args", "--params-file", str(tmp_path / "recorder.yaml")]
    assert yaml.safe_load(recorder.overrides_yaml()) == {"/**/recorder": {"ros__parameters": {"output": "/tmp/x/bag"}}}


def test_hardware_graph_stops_the_driver_last(tmp_path):
    nodes = graph.nodes("hardware", port="/dev/ttyACM0")
    assert [n.name for n in nodes] == ["reference", "controller", "driver"]
    assert graph.stop_order(nodes)[-1].name == "driver"
    driver = yaml.safe_load(nodes[-1].overrides_yaml())[node_key("driver")]["ros__parameters"]
    assert driver == {"serial": {"port": "/dev/ttyACM0"}}


def test_every_config_file_the_graph_names_exists_and_is_installed():
    for mode in graph.MODES:
        for spec in graph.nodes(mode, record=Path("bag")):
            for path in spec.params_files(CONFIG):
                assert path.is_file(), path
                assert (share("pamplate_bringup") / "config" / path.name).is_file()
                if spec.config:
                    assert node_key(spec.name) in yaml.safe_load((CONFIG / spec.config).read_text())


def test_overrides_win_over_the_node_yaml_as_rcl_reads_them(tmp_path):
    """The overrides file, last on the command line, beats config/driver.yaml (a ``-p`` would not)."""
    import rclpy

    overrides = {"serial.port": "/tmp/ttyTEST", "serial.baud": 115200, "commands.max_age": 0.25,
                 "note": "1.5", "flags": [0.5, 1.0]}
    (spec,) = [s for s in graph.nodes("hardware", parameters={"driver": overrides}) if s.name == "driver"]
    spec.write_overrides(tmp_path)
    context = rclpy.Context()
    rclpy.init(args=["driver", *spec.ros_arguments(CONFIG, tmp_path)], context=context)
    try:
        node = rclpy.create_node("driver", context=context)
        unset = {"serial.port": "unset", "serial.baud": 1, "commands.max_age": 1.0, "note": "", "flags": [0.0]}
        for name, value in overrides.items():
            assert node.declare_parameter(name, unset[name]).value == value, name
        assert node.declare_parameter("serial.reconnect_period", 9.0).value == yaml.safe_load(
            (CONFIG / "driver.yaml").read_text())[node_key("driver")]["ros__parameters"]["serial"]["reconnect_period"]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_bad_graph_requests_are_refused():
    with pytest.raises(ValueError, match="mode"):
        graph.nodes("hover")
    with pytest.raises(ValueError, match="port"):
        graph.nodes("sim", port="/dev/ttyACM0")
    with pytest.raises(ValueError, match="contoller"):
        graph.nodes("sim", parameters={"contoller": {"rate": 100.0}})


def _stub_launch_modules(calls):
    """Minimal stand-ins for ``launch`` / ``launch_ros`` that record what the file builds."""
    class Recorded:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs
            calls.append(self)

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    modules = {name: types.ModuleType(name) for name in (
        "launch", "launch.actions", "launch.event_handlers", "launch.events", "launch.substitutions",
        "launch_ros", "launch_ros.actions")}
    modules["launch"].LaunchDescription = type("LaunchDescription", (Recorded,), {})
    for name in ("DeclareLaunchArgument", "EmitEvent", "OpaqueFunction", "RegisterEventHandler"):
        setattr(modules["launch.actions"], name, type(name, (Recorded,), {}))
    modules["launch.event_handlers"].OnProcessExit = type("OnProcessExit", (Recorded,), {})
    modules["launch.events"].Shutdown = type("Shutdown", (Recorded,), {})
    modules["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    modules["launch_ros.actions"].Node = type("Node", (Recorded,), {})
    return modules


@pytest.mark.parametrize("mode, record", [("sim", "/tmp/run/bag"), ("hardware", "")])
def test_launch_file_starts_what_the_graph_says(monkeypatch, mode, record):
    calls = []
    for name, module in _stub_launch_modules(calls).items():
        monkeypatch.setitem(sys.modules, name, module)
    description = runpy.run_path(str(LAUNCH_FILE))["generate_launch_description"]()
    arguments = {c.args[0]: c.kwargs["default_value"] for c in description.args[0]
                 if type(c).__name__ == "DeclareLaunchArgument"}
    assert set(arguments) == {"mode", "port", "reference", "record", "config_dir", "namespace", "lockstep"}
    opaque = next(c for c in description.args[0] if type(c).__name__ == "OpaqueFunction")
    context = {**arguments, "mode": mode, "record": record, "reference": "circle", "config_dir": str(CONFIG)}
    actions = opaque.kwargs["function"](context)
    started = [a.kwargs for a in actions if type(a).__name__ == "Node"]
    expected = graph.nodes(mode, record=Path(record) if record else None,
                           parameters={"reference": {graph.TRAJECTORY_PARAMETER: "circle"}})
    assert [(n["package"], n["executable"], n["name"]) for n in started] == \
        [(s.package, s.executable, s.name) for s in expected]
    for kwargs, spec in zip(started, expected, strict=True):
        *files, last = kwargs["parameters"]
        assert files == [str(p) for p in spec.params_files(CONFIG)] or not spec.parameters
        if spec.parameters:  # the overrides: a file keyed like the node's own YAML, after it
            assert yaml.safe_load(Path(last).read_text()) == yaml.safe_load(spec.overrides_yaml())
    assert sum(type(a).__name__ == "RegisterEventHandler" for a in actions) == len(expected)


def test_the_shipped_scenarios_parse():
    scenarios = load_scenarios(CONFIG / "experiments.yaml")
    demo = scenarios["demo"]
    assert demo.mode == "sim" and demo.duration > demo.events[-1].at
    assert [e.kind for e in demo.events] == ["place_ball", "set_parameters"]
    assert demo.events[0].arguments == {"x": 0.08, "y": -0.06, "vx": 0.0, "vy": 0.0}
    for scenario in scenarios.values():  # every node a scenario configures is in its graph
        graph.nodes(scenario.mode, parameters=scenario.parameters)


@pytest.mark.parametrize("entry, message", [
    ({"duration": -1}, "duration: must be > 0"),
    ({"duration": "long"}, "duration: must be a finite number"),
    ({"mode": "hover"}, "mode: must be one of"),
    ({"events": [{"place_ball": {"x": 0.1}}]}, r"events\[0\]: missing 'at'"),
    ({"events": [{"at": 1.0, "teleport": {}}]}, "unknown event 'teleport'"),
    ({"events": [{"at": 1.0, "push": {"dz": 1}}]}, r"push: unknown argument\(s\) \['dz'\]"),
    ({"events": [{"at": 1.0, "push": {"dx": float("nan")}}]}, "push.dx: must be a finite number"),
    ({"events": [{"at": 1.0, "set_parameters": {"node": "reference"}}]}, "parameters: must set"),
    ({"duration": 5.0, "events": [{"at": 6.0, "reset": {}}]}, "not before the end"),
    ({"mode": "hardware", "events": [{"at": 1.0, "push": {}}]}, "need the simulator"),
    ({"colour": "red"}, r"unknown key\(s\) \['colour'\]"),
])
def test_bad_scenarios_are_refused_naming_the_value(entry, message):
    with pytest.raises(ScenarioError, match=message):
        parse_scenario("bad", entry)


def test_bad_experiments_file_names_the_file(tmp_path):
    path = tmp_path / "e.yaml"
    path.write_text("scenarios: {a: {duration: 0}}")
    with pytest.raises(ScenarioError, match=f"{path}: scenarios.a.duration"):
        load_scenarios(path)
    path.write_text("scenarios: [oops")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenarios(path)


def test_command_line_overrides_the_scenario():
    args = parser().parse_args(["--scenario", "demo", "--duration", "5", "--reference", "figure8",
                                "--set", "controller:rate=100.0", "--set", "simulator:seed=3"])
    scenario = build_scenario(args, CONFIG)
    assert scenario.duration == 5.0
    assert scenario.parameters["reference"] == {"trajectory": "figure8"}
    assert scenario.parameters["controller"] == {"rate": 100.0}
    assert scenario.parameters["simulator"] == {"seed": 3}
    with pytest.raises(SystemExit):
        parser().parse_args(["--set", "no-colon"])


def test_lockstep_puts_the_simulator_in_step_with_the_controller_and_the_rest_on_sim_time():
    scenario = build_scenario(parser().parse_args(["--lockstep", "--record", "--set", "controller:rate=100.0"]), CONFIG)
    assert scenario.parameters["simulator"] == {"lockstep": True, "lockstep_period": 0.01, "realtime_priority": 0}
    assert scenario.parameters["controller"]["realtime_priority"] == 0
    for node in ("reference", "controller", "recorder"):
        assert scenario.parameters[node]["use_sim_time"] is True, node
    rate = yaml.safe_load((CONFIG / "controller.yaml").read_text())[node_key("controller")]["ros__parameters"]["rate"]
    default = build_scenario(parser().parse_args(["--lockstep"]), CONFIG)
    assert default.parameters["simulator"]["lockstep_period"] == pytest.approx(1.0 / rate)
    assert "recorder" not in default.parameters  # not recording: no recorder in the graph
    graph.nodes("sim", parameters=default.parameters)  # every node it configures is in the graph
    with pytest.raises(ScenarioError, match="needs the simulator"):
        build_scenario(parser().parse_args(["--lockstep", "--hardware"]), CONFIG)


def test_lockstep_lets_the_mpc_solve_finish_unless_told_otherwise():
    # On simulated time a wall-clock budget would make the law depend on the machine's load.
    default = build_scenario(parser().parse_args(["--lockstep"]), CONFIG)
    assert default.parameters["controller"]["mpc.time_budget"] == graph.LOCKSTEP_SOLVE_BUDGET
    told = build_scenario(parser().parse_args(["--lockstep", "--set", "controller:mpc.time_budget=0.003"]), CONFIG)
    assert told.parameters["controller"]["mpc.time_budget"] == 0.003
    real_time = build_scenario(parser().parse_args([]), CONFIG)
    assert "mpc.time_budget" not in real_time.parameters.get("controller", {})


def test_a_scenario_runs_on_a_randomised_plant_by_flag_or_by_its_own_key():
    scenario = build_scenario(parser().parse_args(["--scenario", "demo", "--randomize-plant", "7"]), CONFIG)
    assert scenario.parameters["simulator"] == {"randomize_seed": 7}
    assert scenario.parameters["reference"] == {"trajectory": "center"}  # the demo's own, kept
    demo = build_scenario(parser().parse_args(["--scenario", "demo"]), CONFIG)
    assert "simulator" not in demo.parameters  # the demo: the simulator's default plant (randomize_seed -1)
    shipped = load_scenarios(CONFIG / "experiments.yaml")["random_plant"]
    assert shipped.parameters["simulator"] == {"randomize_seed": 7}
    simulator = yaml.safe_load((CONFIG / "simulator.yaml").read_text())[node_key("simulator")]["ros__parameters"]
    assert simulator["randomize_seed"] == -1
    for argv in (["--randomize-plant", "3", "--hardware"], ["--randomize-plant", "-1"]):
        with pytest.raises(ScenarioError, match="--randomize-plant needs the simulator"):
            build_scenario(parser().parse_args(argv), CONFIG)
