"""ROS parameters ``plant.<field>`` for every PlantParams field (all nodes share them).

Defaults come from the installed ``share/pamplate_sim/config/plant.yaml`` (the same
file as ``config/plant.yaml``), so each physical value is written once.
"""

from __future__ import annotations

from collections.abc import Callable

from pamplate_runtime.parameters import declare_dataclass_parameters, installed_config, ros_parameters
from rclpy.node import Node

from pamplate_sim.parameter_ranges import PLANT
from pamplate_sim.plant import PlantParams

PLANT_YAML = "plant.yaml"


def declare_plant_parameters(node: Node, on_change: Callable[[PlantParams], None] | None = None) -> PlantParams:
    """Declare ``plant.*`` with descriptors and return the validated PlantParams.

    Raises ValueError naming the parameter when a value is bad or outside its range
    (:data:`pamplate_sim.parameter_ranges.PLANT`). A run-time change that
    would make the set invalid is refused with the reason; an accepted one is passed to
    ``on_change`` (optional).
    """
    defaults = ros_parameters(installed_config("pamplate_sim", PLANT_YAML), "/**")["plant"]
    return declare_dataclass_parameters(node, "plant", PlantParams, defaults, on_change, PLANT)
