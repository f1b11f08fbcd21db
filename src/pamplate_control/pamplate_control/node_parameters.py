"""Declare a node's parameters from its installed YAML, with descriptors (rclpy wiring only)."""

from __future__ import annotations

import array
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory
from pamplate_runtime.config import Range
from pamplate_runtime.parameters import declare as declare_parameter
from rclpy.node import Node
from rclpy.parameter import Parameter

from pamplate_control.config import read_parameters


def installed_defaults(node_key: str, file_name: str) -> dict[str, Any]:
    """Flat defaults from ``share/pamplate_control/config/<file_name>``."""
    path = Path(get_package_share_directory("pamplate_control")) / "config" / file_name
    return read_parameters(path, node_key)


def declare(
    node: Node,
    defaults: dict[str, Any],
    describe: Callable[[str], tuple[str, str]],
    ranges: Mapping[str, Range],
    optional_arrays: tuple[str, ...] = (),
) -> None:
    """Declare every default, with its unit, description and range; the optional double
    arrays that the YAML leaves out are declared empty ("not given")."""
    for name, value in {**{n: [] for n in optional_arrays}, **defaults}.items():
        unit, text = describe(name)
        declare_parameter(node, name, value, text, unit, bounds=ranges.get(name))


def current(node: Node, names) -> dict[str, Any]:
    """Values of ``names`` as plain Python (arrays as lists; unset ones left out)."""
    out = {}
    for name in names:
        parameter = node.get_parameter_or(name, None)
        if parameter is None or parameter.type_ == Parameter.Type.NOT_SET:
            continue
        value = parameter.value
        out[name] = value.tolist() if isinstance(value, array.array) else value
    return out
