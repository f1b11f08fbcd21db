"""Launch arguments that take effect, the launcher's override check, and env.sh's ament index.

``launch``/``launch_ros`` are not installable here: the launch file runs against stand-ins
that record each ``Node(...)``, and its parameters are handed to rcl exactly as launch_ros
does (a path as ``--params-file``, a dict as a temporary ``/**`` file), so that the test
sees the value each node would declare.
"""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
from pathlib import Path

import pytest
import rclpy
import yaml
from hypothesis import given
from hypothesis import strategies as st
from pamplate_bringup.launcher import unapplied_overrides
from ros_processes import CONFIG, ROOT, isolated_env
from test_launcher_graph import LAUNCH_FILE, _stub_launch_modules


def launched_nodes(monkeypatch, **arguments) -> list[dict]:
    calls = []
    for name, module in _stub_launch_modules(calls).items():
        monkeypatch.setitem(sys.modules, name, module)
    description = runpy.run_path(str(LAUNCH_FILE))["generate_launch_description"]()
    defaults = {c.args[0]: c.kwargs["default_value"] for c in description.args[0]
                if type(c).__name__ == "DeclareLaunchArgument"}
    opaque = next(c for c in description.args[0] if type(c).__name__ == "OpaqueFunction")
    actions = opaque.kwargs["function"]({**defaults, "config_dir": str(CONFIG), **arguments})
    return [a.kwargs for a in actions if type(a).__name__ == "Node"]


def declared(node_kwargs: dict, tmp_path: Path, name: str, default):
    """The value node ``node_kwargs`` gets for ``name`` (declared with ``default``), as rcl
    reads the parameters launch_ros hands it."""
    args = ["--ros-args"]
    if node_kwargs.get("namespace"):
        args += ["-r", f"__ns:=/{node_kwargs['namespace']}"]
    for index, entry in enumerate(node_kwargs["parameters"]):
        if isinstance(entry, dict):  # launch_ros writes a dict to a file keyed /**
            path = tmp_path / f"{node_kwargs['name']}-{index}.yaml"
            path.write_text(yaml.safe_dump({"/**": {"ros__parameters": entry}}))
            entry = path
        args += ["--params-file", str(entry)]
    context = rclpy.Context()
    rclpy.init(args=["launched", *args], context=context)
    try:
        node = rclpy.create_node(node_kwargs["name"], context=context)
        try:
            if node.has_parameter(name):  # use_sim_time: every node declares it
                return node.get_parameter(name).value
            return node.declare_parameter(name, default).value
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_the_reference_argument_takes_effect(monkeypatch, tmp_path):
    nodes = {n["name"]: n for n in launched_nodes(monkeypatch, mode="sim", reference="circle")}
    assert declared(nodes["reference"], tmp_path, "trajectory", "unset") == "circle"
    assert declared(nodes["controller"], tmp_path, "rate", 1.0) == 200.0  # its own YAML, untouched


def test_the_port_argument_takes_effect_in_a_namespace(monkeypatch, tmp_path):
    nodes = {n["name"]: n for n in launched_nodes(monkeypatch, mode="hardware", port="/dev/ttyUSB0",
                                                  namespace="rig1", reference="figure8")}
    assert {n["namespace"] for n in nodes.values()} == {"rig1"}
    assert declared(nodes["driver"], tmp_path, "serial.port", "unset") == "/dev/ttyUSB0"
    assert declared(nodes["driver"], tmp_path, "serial.baud", 1) == 250000
    assert declared(nodes["reference"], tmp_path, "trajectory", "unset") == "figure8"
    assert declared(nodes["controller"], tmp_path, "plant.ball_mass", 1.0) == 0.067  # plant.yaml applies too


def test_the_lockstep_argument_puts_the_graph_on_simulated_time(monkeypatch, tmp_path):
    nodes = {n["name"]: n for n in launched_nodes(monkeypatch, lockstep="true", record="/tmp/run/bag")}
    assert declared(nodes["simulator"], tmp_path, "lockstep", False) is True
    assert declared(nodes["simulator"], tmp_path, "lockstep_period", 1.0) == 1.0 / 200.0  # controller.yaml's rate
    for name in ("simulator", "controller"):
        assert declared(nodes[name], tmp_path, "realtime_priority", 7) == 0
    for name in ("controller", "reference", "recorder"):
        assert declared(nodes[name], tmp_path, "use_sim_time", False) is True
    assert declared(nodes["simulator"], tmp_path, "use_sim_time", True) is False  # it publishes /clock


def test_without_the_lockstep_argument_the_graph_runs_in_real_time(monkeypatch, tmp_path):
    nodes = {n["name"]: n for n in launched_nodes(monkeypatch)}
    assert declared(nodes["simulator"], tmp_path, "lockstep", True) is False
    assert declared(nodes["controller"], tmp_path, "realtime_priority", 7) == 50
    assert declared(nodes["controller"], tmp_path, "use_sim_time", True) is False


def test_the_lockstep_argument_needs_the_simulator(monkeypatch):
    with pytest.raises(ValueError, match="lockstep:=true needs mode:=sim"):
        launched_nodes(monkeypatch, lockstep="true", mode="hardware")


@given(expected=st.dictionaries(st.sampled_from("abcd"), st.one_of(st.integers(), st.floats(allow_nan=False),
                                                                     st.booleans(), st.text(max_size=3))),
       drop=st.sets(st.sampled_from("abcd")))
def test_an_override_that_did_not_take_effect_is_named(expected, drop):
    got = {k: (-1 if isinstance(v, float) else -1.5) if k in drop else v for k, v in expected.items()}
    problems = unapplied_overrides("sim", expected, got)
    assert [p.split("=")[0] for p in problems] == [f"sim:{k}" for k in expected if k in drop]
    for problem in problems:
        assert "did not take effect" in problem


def test_an_integer_parameter_given_a_real_number_names_the_fix():
    (problem,) = unapplied_overrides("simulator", {"seed": 3.0}, {"seed": -1})
    assert problem == ("simulator:seed=3.0 did not take effect (the node has -1); "
                       "it is an integer parameter: write seed=3")


def test_the_launcher_exits_2_when_a_set_override_cannot_apply(tmp_path):
    """A real number layered on the YAML's integer: rcl keeps the integer; the node says so."""
    result = subprocess.run([sys.executable, "-m", "pamplate_bringup.launcher", "--set", "simulator:seed=3.5",
                             "--set", "simulator:realtime_priority=0", "--set", "controller:realtime_priority=0",
                             "--startup-timeout", "240"],
                            env=isolated_env(), capture_output=True, text=True, timeout=400)
    output = result.stdout + result.stderr
    assert result.returncode == 2, output
    assert "seed: 3.5 (float) was dropped by rcl" in output
    assert "Traceback" not in output


def test_env_sh_puts_the_ros_packages_on_the_ament_index():
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AMENT_", "COLCON_", "VIRTUAL_ENV"))}
    env["PATH"] = ":".join(p for p in env["PATH"].split(":") if ".venv" not in p)
    script = ("source scripts/env.sh >/dev/null && python -c 'from ament_index_python.packages import "
              "get_package_share_directory as share; print(share(\"std_msgs\")); print(share(\"pamplate_msgs\"))'")
    result = subprocess.run(["bash", "-c", script], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    std_msgs, pamplate_msgs = result.stdout.split()
    assert (Path(std_msgs) / "msg" / "String.msg").is_file()
    assert (Path(pamplate_msgs) / "msg" / "Touchscreen.msg").is_file()
