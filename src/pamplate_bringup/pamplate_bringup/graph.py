"""The pamplate graph: which nodes run, with which YAML files, in which order.

One description for the Python launcher and the ``ros2 launch`` file, so both start
the same processes. No rclpy and no ``launch`` import here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import yaml
from pamplate_runtime.params_files import node_key

MODES = ("sim", "hardware")
#: The reference node's parameter that selects the trajectory (``--reference``).
TRAJECTORY_PARAMETER = "trajectory"
#: The driver's parameter naming the serial port (``--port``).
DRIVER_PORT_PARAMETER = "serial.port"
#: Parameters of every node (the ``/**`` section): the physical plant.
PLANT_CONFIG = "plant.yaml"
SIMULATOR = "simulator"
SIM_LOCKSTEP = "lockstep"
SIM_LOCKSTEP_PERIOD = "lockstep_period"
CONTROLLER_RATE = "rate"  # [Hz] the controller's parameter: the lock-step period is its inverse
USE_SIM_TIME = "use_sim_time"
REALTIME_PRIORITY = "realtime_priority"
MPC_TIME_BUDGET = "mpc.time_budget"
#: [s] In lock-step the simulator waits for each command, so a solve's wall time never
#: makes it late; the real-time budget (2 ms) would make the law's choice depend on the
#: machine's load (at load 13-20, 4373 of 5827 MPC periods fell back to LQR).
LOCKSTEP_SOLVE_BUDGET = 0.1


@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    name: str                   # node name, and the prefix of its log lines
    config: str | None          # its own YAML in the config directory
    stop_rank: int              # shut down in increasing rank: controller first, plant last
    parameters: Mapping[str, object] = field(default_factory=dict)  # overrides of the YAML
    plant: bool = True          # declares plant.* (plant.yaml); a node refuses parameters it does not declare

    def params_files(self, config_dir: Path) -> list[Path]:
        """plant.yaml (if it declares plant.*), then the node's own YAML (a later file wins)."""
        files = [Path(config_dir) / PLANT_CONFIG] if self.plant else []
        if self.config:
            files.append(Path(config_dir) / self.config)
        return files

    def overrides_file(self, overrides_dir: Path) -> Path | None:
        return Path(overrides_dir) / f"{self.name}.yaml" if self.parameters else None

    def overrides_yaml(self) -> str:
        """The overrides as a parameters file of this node (``a.b: v`` nested as ``a: {b: v}``).

        A file rather than ``-p``: rcl lets a node's section of an earlier --params-file
        win over a ``-p`` given after it. Keyed as the node's own YAML (``/**/<name>``), so
        that it applies in any namespace and wins over that file, given after it.
        """
        tree: dict = {}
        for name, value in self.parameters.items():
            *parents, leaf = name.split(".")
            branch = tree
            for part in parents:
                branch = branch.setdefault(part, {})
            branch[leaf] = value
        return yaml.safe_dump({node_key(self.name): {"ros__parameters": tree}}, sort_keys=False)

    def write_overrides(self, overrides_dir: Path) -> None:
        path = self.overrides_file(overrides_dir)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(self.overrides_yaml())

    def all_params_files(self, config_dir: Path, overrides_dir: Path) -> list[Path]:
        """The YAML files, then the overrides file (written by :meth:`write_overrides`)."""
        overrides = self.overrides_file(overrides_dir)
        return self.params_files(config_dir) + ([overrides] if overrides else [])

    def ros_arguments(self, config_dir: Path, overrides_dir: Path) -> list[str]:
        """What follows the executable, as ``ros2 run PKG EXE --ros-args ...`` takes it."""
        args = ["--ros-args"]
        for path in self.all_params_files(config_dir, overrides_dir):
            args += ["--params-file", str(path)]
        return args


def nodes(mode: str = "sim", *, record: Path | None = None, experiment_config: Path | None = None,
          port: str | None = None, parameters: Mapping[str, Mapping[str, object]] | None = None) -> list[NodeSpec]:
    """The graph in start order: recorder first (nothing is missed), the plant last.

    The controller is up and waiting (valves neutral) before the first sample arrives,
    so its start-up work (imports, gain design) never runs while a ball is balanced.

    ``parameters`` maps a node name to parameter overrides for it.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    overrides = {name: dict(values) for name, values in (parameters or {}).items()}
    if mode == "hardware" and port:
        overrides.setdefault("driver", {})[DRIVER_PORT_PARAMETER] = port
    if mode == "sim" and port:
        raise ValueError("a serial port only applies to --hardware")
    graph = []
    if record is not None:
        recorder = {"output": str(record)}
        if experiment_config is not None:
            recorder["experiment_config"] = str(experiment_config)
        overrides["recorder"] = {**recorder, **overrides.get("recorder", {})}
        graph.append(NodeSpec("pamplate_bringup", "recorder", "recorder", None, stop_rank=2, plant=False))
    graph.append(NodeSpec("pamplate_control", "reference", "reference", "reference.yaml", stop_rank=1))
    graph.append(NodeSpec("pamplate_control", "controller", "controller", "controller.yaml", stop_rank=0))
    if mode == "sim":
        graph.append(NodeSpec("pamplate_sim", "simulator", "simulator", "simulator.yaml", stop_rank=3))
    else:
        graph.append(NodeSpec("pamplate_driver", "driver", "driver", "driver.yaml", stop_rank=3, plant=False))
    names = {spec.name for spec in graph}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"parameters given for nodes not in the {mode} graph: {unknown} (nodes: {sorted(names)})")
    return [replace(s, parameters=overrides.get(s.name, {})) for s in graph]


def stop_order(graph: list[NodeSpec]) -> list[NodeSpec]:
    """Controller first (valves stop being commanded), the driver last (it leaves them neutral)."""
    return sorted(graph, key=lambda spec: spec.stop_rank)


def lockstep_parameters(parameters: dict, config_dir: Path, record: bool) -> dict:
    """``parameters`` with the simulator in lock-step at the controller's period, the others on /clock."""
    controller = parameters.get("controller", {})
    rate = controller.get(CONTROLLER_RATE, _yaml_parameter(config_dir / "controller.yaml", CONTROLLER_RATE))
    if not (isinstance(rate, (int, float)) and rate > 0):
        raise ValueError(f"lock-step: the controller's {CONTROLLER_RATE} must be > 0 Hz, got {rate!r}")
    parameters = {node: dict(values) for node, values in parameters.items()}
    parameters.setdefault(SIMULATOR, {}).update({SIM_LOCKSTEP: True, SIM_LOCKSTEP_PERIOD: 1.0 / rate})
    # Normal scheduling: under SCHED_FIFO the pair ran ahead of every other node on a busy
    # machine (the recorder lost half the messages, the launcher's clock lagged 2 s).
    for node in (SIMULATOR, "controller"):
        parameters.setdefault(node, {})[REALTIME_PRIORITY] = 0
    parameters["controller"].setdefault(MPC_TIME_BUDGET, LOCKSTEP_SOLVE_BUDGET)
    for node in ("reference", "controller", *(("recorder",) if record else ())):
        parameters.setdefault(node, {})[USE_SIM_TIME] = True
    return parameters


def _yaml_parameter(path: Path, name: str):
    """``name`` from the first section of a parameters file that sets it (None if none does)."""
    for section in yaml.safe_load(path.read_text()).values():
        values = section.get("ros__parameters", {})
        if name in values:
            return values[name]
    return None
