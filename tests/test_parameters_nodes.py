"""What every node does with the parameters it is given, as real processes.

Start-up: a misspelt name, a wrong node key, an empty, missing, malformed or non-mapping
file, a value of the wrong type or out of its range: one line naming it, exit 2, no
traceback. Running: every parameter is readable and described (with its range) through
the rcl_interfaces services, as ``ros2 param dump`` / ``describe`` read them, and a
change out of range is refused naming the parameter.
"""

from __future__ import annotations

import subprocess

import pytest
import yaml
from pamplate_runtime.params_files import node_key
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_processes import CONFIG, executable, isolated_env, start, stop

PLANT = str(CONFIG / "plant.yaml")
NODES = {  # name: (package, its YAML, declares plant.*)
    "controller": ("pamplate_control", "controller.yaml", True),
    "reference": ("pamplate_control", "reference.yaml", True),
    "simulator": ("pamplate_sim", "simulator.yaml", True),
    "driver": ("pamplate_driver", "driver.yaml", False),
    "recorder": ("pamplate_bringup", None, False),
}


def shipped_files(name: str) -> list[str]:
    _, own, plant = NODES[name]
    return [*([PLANT] if plant else []), *([str(CONFIG / own)] if own else [])]


def params_file(tmp_path, name: str, document) -> str:
    path = tmp_path / f"{name}.yaml"
    path.write_text(document if isinstance(document, str) else yaml.safe_dump(document))
    return str(path)


def refusal(name: str, *ros_args: str, files=None, timeout: float = 180.0) -> str:
    """Run node ``name`` with the shipped files (or ``files``) and ``ros_args``; it must exit 2
    saying why in one line of its own and without a traceback. Returns that line."""
    args = ["--ros-args"]
    for path in shipped_files(name) if files is None else files:
        args += ["--params-file", path]
    result = subprocess.run([str(executable(NODES[name][0], name)), *args, *ros_args], env=isolated_env(),
                            capture_output=True, text=True, timeout=timeout)
    output = result.stdout + result.stderr
    assert result.returncode == 2, output
    assert "Traceback" not in output, output
    lines = [line for line in output.splitlines() if line.startswith(f"{name}: ")]
    assert len(lines) == 1, output
    return lines[0]


def section(name: str, parameters: dict) -> dict:
    return {node_key(name): {"ros__parameters": parameters}}


def test_a_missing_file_is_named_in_one_line(tmp_path):
    line = refusal("reference", files=[str(tmp_path / "nope.yaml")])
    assert line == f"reference: bad parameter: params file {tmp_path / 'nope.yaml'}: No such file or directory"


@pytest.mark.parametrize("text, words", [
    ("/**/reference: {ros__parameters: {rate: [}", "not valid YAML"),
    ("- rate\n- 100.0\n", "expected a mapping"),
    ("", "is empty"),
    ("/**/reference:\n  rate: 50.0\n", "must hold exactly 'ros__parameters:'"),
])
def test_a_file_that_is_no_parameters_file_is_named_in_one_line(tmp_path, text, words):
    path = params_file(tmp_path, "bad", text)
    assert words in refusal("reference", files=[PLANT, path])
    assert path in refusal("reference", files=[PLANT, path])


@pytest.mark.parametrize("name, document, words", [
    ("controller", section("controller", {"plant": {"bal_mass": 0.1}}),
     "unknown parameter 'plant.bal_mass' for node /controller; did you mean 'plant.ball_mass'?"),
    ("reference", section("reference", {"trajectroy": "circle"}),
     "unknown parameter 'trajectroy' for node /reference; did you mean 'trajectory'?"),
    ("simulator", section("simulator", {"imu": {"rat": 100.0}}), "did you mean 'imu.rate'?"),
    ("driver", section("driver", {"serial": {"prot": "/dev/ttyUSB0"}}), "did you mean 'serial.port'?"),
    ("recorder", section("recorder", {"chunk_perod": 1.0}), "did you mean 'chunk_period'?"),
    ("controller", {"contoller": {"ros__parameters": {"rate": 100.0}}},
     "key 'contoller' does not apply to node /controller; did you mean 'controller'"),
    ("reference", section("controller", {"rate": 100.0}), "has no section for node /reference"),
])
def test_a_misspelt_name_or_node_key_is_refused_naming_the_one_meant(tmp_path, name, document, words):
    line = refusal(name, files=[*shipped_files(name), params_file(tmp_path, "typo", document)])
    assert line.startswith(f"{name}: bad parameter: ") and words in line, line


def test_a_misspelt_override_is_refused_too():
    assert "unknown parameter 'circle.raduis'" in refusal("reference", "-p", "circle.raduis:=0.05")
    assert "unknown parameter 'plant.ball_mass'" in refusal("driver", files=[PLANT, str(CONFIG / "driver.yaml")])


def test_a_bare_node_key_under_a_namespace_is_refused(tmp_path):
    path = params_file(tmp_path, "old", {"reference": {"ros__parameters": {"rate": 50.0}}})
    line = refusal("reference", "-r", "__ns:=/rig1", files=[PLANT, str(CONFIG / "reference.yaml"), path])
    assert "key 'reference' does not apply to node /rig1/reference; did you mean '/**/reference'?" in line


@pytest.mark.parametrize("name, parameters, words", [
    ("controller", {"rate": 100}, "rate must be a real number, written with a decimal point"),
    ("simulator", {"seed": 1.5}, "seed: 1.5 (float) was dropped by rcl, which kept -1 (int) from another file: "
                                 "write an integer (no decimal point)"),
    ("simulator", {"real_time_factor": 2}, "real_time_factor must be a real number"),
    ("reference", {"trajectory": 3}, "trajectory must be a string"),
    ("controller", {"feedforward": 1}, "feedforward: 1 (int) was dropped by rcl, which kept True (bool) from "
                                       "another file: write true or false"),
    ("controller", {"failsafe": {"touchscreen_timeout": 5.0}},
     "failsafe.touchscreen_timeout must be within 0.001 to 0.4 s"),
    ("controller", {"failsafe": {"imu_timeout": 0.4}, "estimator": {"imu_delay": 0.05}},
     "failsafe.imu_timeout + estimator.imu_delay = 0.45 s must be at most 0.4095 s"),
    ("controller", {"lqr": {"r": [1.0, -1.0]}}, "lqr.r: R must be positive definite"),
    ("simulator", {"plant": {"valve_time_constant": 2e-3}},
     "plant.valve_time_constant (0.002 s) must be at least 2 x integration_step = 0.01 s"),
    ("simulator", {"plant": {"ball_mass": 1e300}}, "plant.ball_mass must be within 0.001 to 2 kg"),
    ("driver", {"serial": {"baud": 0}}, "serial.baud must be within 300 to 4e+06 bit/s"),
    ("driver", {"realtime_priority": 50.0}, "realtime_priority: 50.0 (float) was dropped by rcl"),
    ("driver", {"commands": {"max_age": 1}}, "commands.max_age must be a real number"),
    ("recorder", {"chunk_period": 0.0}, "chunk_period must be within 0.01 to 60 s"),
])
def test_a_value_of_the_wrong_type_or_range_is_refused_naming_it(tmp_path, name, parameters, words):
    line = refusal(name, files=[*shipped_files(name), params_file(tmp_path, "bad", section(name, parameters))])
    assert words in line, line


# Running nodes ---------------------------------------------------------------------

QUIET = {  # no real-time priority, and the simulator holds still
    "controller": {"realtime_priority": 0}, "simulator": {"realtime_priority": 0, "paused": True},
    "driver": {"realtime_priority": 0, "serial": {"port": "/dev/pamplate-no-such-port"}}, "reference": {},
    "recorder": {},
}


@pytest.fixture
def running(ros_node, tmp_path):
    """Every node, up, with its shipped files; yields name -> AsyncParameterClient."""
    env = isolated_env(ros_node.domain_id)
    processes = []
    try:
        for name in NODES:
            args = ["--ros-args"]
            for path in [*shipped_files(name), params_file(tmp_path, name, section(name, QUIET[name]))]:
                args += ["--params-file", path]
            if name == "recorder":
                args += ["-p", f"output:={tmp_path / 'bag'}"]
            processes.append(start(NODES[name][0], name, *args, env=env, log=tmp_path / f"{name}.log"))
        clients = {name: AsyncParameterClient(ros_node, name) for name in NODES}
        for name, client in clients.items():
            assert client.wait_for_services(120.0), (tmp_path / f"{name}.log").read_text()
        yield clients
    finally:
        for process in processes:
            stop(process)


def answer(ros_node, future, timeout: float = 30.0):
    end = 0.0
    while not future.done() and end < timeout:
        ros_node.spin_for(0.05)
        end += 0.05
    assert future.done(), "no answer"
    return future.result()


def test_every_parameter_is_readable_and_every_number_has_a_range(ros_node, running):
    for name, client in running.items():
        names = answer(ros_node, client.list_parameters()).result.names
        assert len(names) > 3, name
        values = answer(ros_node, client.get_parameters(names)).values
        assert len(values) == len(names), name  # rclpy answers nothing if one is unset
        unset = [n for n, v in zip(names, values, strict=True) if v.type == ParameterType.PARAMETER_NOT_SET]
        assert not unset, (name, unset)
        for descriptor in answer(ros_node, client.describe_parameters(names)).descriptors:
            if descriptor.type in (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER) \
                    and descriptor.name != "use_sim_time":
                assert descriptor.floating_point_range or descriptor.integer_range, (name, descriptor.name)
    weights = answer(ros_node, running["controller"].get_parameters(["lqr.q", "lqr.r"])).values
    assert [list(v.double_array_value) for v in weights] == [[], []]  # "not given": Bryson's rule


@pytest.mark.parametrize("name, parameter, value, words", [
    ("controller", "failsafe.imu_timeout", 30.0, "Parameter failsafe.imu_timeout out of range"),
    ("reference", "circle.radius", 1e300, "Parameter circle.radius out of range"),
    ("simulator", "plant.valve_time_constant", 5e-3, "must be at least 2 x integration_step"),
    ("driver", "commands.max_age", -1.0, "Parameter commands.max_age out of range"),
    ("controller", "lqr.q", [-1.0] + [1.0] * 9, "lqr.q: Q must be positive semidefinite"),
])
def test_a_run_time_change_out_of_range_is_refused_naming_it(ros_node, running, name, parameter, value, words):
    before = answer(ros_node, running[name].get_parameters([parameter])).values[0]
    result = answer(ros_node, running[name].set_parameters([Parameter(parameter, value=value)])).results[0]
    assert not result.successful and words in result.reason, result.reason
    assert answer(ros_node, running[name].get_parameters([parameter])).values[0] == before
