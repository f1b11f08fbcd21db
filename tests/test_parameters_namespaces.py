"""Two rigs in two namespaces on one domain, each from its own copy of the shipped files.

The shipped files are keyed ``/**`` (plant.yaml) and ``/**/<node>``, so that they apply
to a node in any namespace; before, ``controller:`` applied to ``/controller`` only and
a namespaced node ran on its installed defaults without a word.
"""

from __future__ import annotations

import shutil

import pytest
import yaml
from pamplate_runtime.params_files import node_key
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from ros_processes import CONFIG, isolated_env, start, stop

NODES = {"simulator": "pamplate_sim", "controller": "pamplate_control", "reference": "pamplate_control"}
#: What each rig's files say differently (and, for the test's load, no real-time priority
#: and a simulator that holds still).
RIGS = {
    "rig1": {"plant.yaml": {"plant": {"ball_mass": 0.05}}, "reference.yaml": {"trajectory": "center"},
             "controller.yaml": {"rate": 100.0}, "simulator.yaml": {"seed": 11}},
    "rig2": {"plant.yaml": {"plant": {"ball_mass": 0.08}}, "reference.yaml": {"trajectory": "circle"},
             "controller.yaml": {"rate": 250.0}, "simulator.yaml": {"seed": 22}},
}
QUIET = {"controller.yaml": {"realtime_priority": 0}, "simulator.yaml": {"realtime_priority": 0, "paused": True}}


def expected(rig: str) -> dict[str, dict[str, object]]:
    """node -> parameter -> the value its rig's files give it."""
    files = RIGS[rig]
    mass = {"plant.ball_mass": files["plant.yaml"]["plant"]["ball_mass"]}
    return {"simulator": {"seed": files["simulator.yaml"]["seed"], **mass},
            "controller": {"rate": files["controller.yaml"]["rate"], **mass},
            "reference": {"trajectory": files["reference.yaml"]["trajectory"], **mass}}


def rig_files(directory, rig: str):
    """A copy of config/ with this rig's values written into the shipped files' sections."""
    shutil.copytree(CONFIG, directory)
    for name, values in RIGS[rig].items():
        path = directory / name
        document = yaml.safe_load(path.read_text())
        key = "/**" if name == "plant.yaml" else node_key(name.removesuffix(".yaml"))
        merge(document[key]["ros__parameters"], {**values, **QUIET.get(name, {})})
        path.write_text(yaml.safe_dump(document, sort_keys=False))
    return directory


def merge(tree: dict, values: dict) -> None:
    for key, value in values.items():
        if isinstance(value, dict):
            merge(tree[key], value)
        else:
            tree[key] = value


@pytest.fixture
def two_rigs(ros_node, tmp_path):
    env = isolated_env(ros_node.domain_id)
    processes = []
    try:
        for rig in RIGS:
            config = rig_files(tmp_path / rig, rig)
            for name, package in NODES.items():
                processes.append(start(package, name, "--ros-args", "-r", f"__ns:=/{rig}",
                                       "--params-file", str(config / "plant.yaml"),
                                       "--params-file", str(config / f"{name}.yaml"),
                                       env=env, log=tmp_path / f"{rig}-{name}.log"))
        yield tmp_path
    finally:
        for process in processes:
            stop(process)


def test_each_namespaced_node_runs_on_its_own_files(ros_node, two_rigs):
    for rig in RIGS:
        for name, values in expected(rig).items():
            client = AsyncParameterClient(ros_node, f"/{rig}/{name}")
            assert client.wait_for_services(180.0), (two_rigs / f"{rig}-{name}.log").read_text()
            future = client.get_parameters(list(values))
            waited = 0.0
            while not future.done() and waited < 30.0:
                ros_node.spin_for(0.05)
                waited += 0.05
            got = [parameter_value_to_python(v) for v in future.result().values]
            assert dict(zip(values, got, strict=True)) == values, (rig, name)
