"""Declare a node's parameters from its installed YAML, with descriptors (rclpy wiring only)."""

from __future__ import annotations

import array
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException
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
    optional_arrays: tuple[str, ...] = (),
) -> None:
    """Declare every default (and the optional double arrays, unset unless overridden)."""
    for name, value in defaults.items():
        unit, text = describe(name)
        descriptor = ParameterDescriptor(name=name, description=f"{text} [{unit}]")
        if isinstance(value, list):
            value = [float(v) for v in value]
        try:
            node.declare_parameter(name, value, descriptor)
        except InvalidParameterTypeException as error:
            raise ValueError(
                f"{name}: wrong type ({error}); write floating-point values with a decimal point"
            ) from None
    for name in optional_arrays:
        if name not in defaults:
            unit, text = describe(name)
            descriptor = ParameterDescriptor(name=name, description=f"{text} [{unit}]")
            node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, descriptor)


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
