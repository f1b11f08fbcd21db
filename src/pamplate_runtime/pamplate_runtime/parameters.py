"""Declare a frozen dataclass's fields as ROS parameters ``<prefix>.<field>``.

Shared by the plant parameters (every node) and the simulator's sensor models: the
descriptor's description and unit come from the field metadata, defaults from the
installed YAML, validation from the dataclass's ``from_mapping`` (a ValueError that
names the parameter), for start-up values and for run-time ``ros2 param set`` alike.
"""

from __future__ import annotations

import array
from collections.abc import Callable, Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

import yaml
from ament_index_python.packages import get_package_share_directory
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter

from pamplate_runtime.config import qualified

T = TypeVar("T")

_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    str: ParameterType.PARAMETER_STRING,
    list: ParameterType.PARAMETER_DOUBLE_ARRAY,
}


def installed_config(package: str, name: str) -> Path:
    """``share/<package>/config/<name>``: the installed copy of ``config/<name>``."""
    return Path(get_package_share_directory(package)) / "config" / name


def ros_parameters(path: Path, node_key: str) -> dict[str, Any]:
    """The ``<node_key>: ros__parameters:`` mapping of a ROS parameters file."""
    with open(path) as stream:
        document = yaml.safe_load(stream)
    try:
        return dict(document[node_key]["ros__parameters"])
    except (KeyError, TypeError):
        raise ValueError(f"{path}: expected '{node_key}: ros__parameters:'") from None


def declare_dataclass_parameters(
    node: Node, prefix: str, cls: type[T], defaults: Mapping[str, Any], on_change: Callable[[T], None] | None = None
) -> T:
    """Declare ``prefix.<field>`` (``<field>`` if prefix is empty) for every field of ``cls``.

    Returns ``cls.from_mapping`` of the values. Raises ValueError naming the parameter
    when a value is missing, of the wrong type or invalid. A later change is refused
    (with the reason) unless the whole set stays valid; ``on_change`` receives the new
    value after an accepted change. Fields whose metadata says ``read_only`` are
    declared read-only.
    """
    parameter_of = {qualified(prefix, f.name): f for f in fields(cls)}
    missing = [name for name, f in parameter_of.items() if f.name not in defaults]
    if missing:
        raise ValueError(f"no default for {', '.join(missing)} in the installed YAML")
    for name, f in parameter_of.items():
        default = defaults[f.name]
        if f.type == "float" and type(default) is int:  # "0" in the YAML for a real-valued field
            default = float(default)
        kind = _TYPES.get(type(default))
        if kind is None:
            raise ValueError(f"{name}: unsupported default {default!r} in the installed YAML")
        descriptor = ParameterDescriptor(
            name=name,
            type=kind,
            description=f"{f.metadata.get('description', f.name)} [{f.metadata.get('unit', '')}]",
            read_only=bool(f.metadata.get("read_only", False)),
        )
        value = [float(v) for v in default] if kind == ParameterType.PARAMETER_DOUBLE_ARRAY else default
        try:
            node.declare_parameter(name, value, descriptor)
        except InvalidParameterTypeException as error:
            raise ValueError(f"{name}: wrong type ({error}); write real numbers with a decimal point") from None

    def current(changed: list[Parameter] = ()) -> dict[str, Any]:
        values = {f.name: _plain(node.get_parameter(name).value) for name, f in parameter_of.items()}
        values.update({parameter_of[p.name].name: _plain(p.value) for p in changed if p.name in parameter_of})
        return values

    result = cls.from_mapping(current())

    def validate(changed: list[Parameter]) -> SetParametersResult:
        if not any(p.name in parameter_of for p in changed):
            return SetParametersResult(successful=True)
        try:
            cls.from_mapping(current(changed))
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def apply(changed: list[Parameter]) -> None:
        if on_change is not None and any(p.name in parameter_of for p in changed):
            on_change(cls.from_mapping(current()))

    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(apply)
    return result


def _plain(value: Any) -> Any:
    """ROS array values (array.array) as lists, so dataclasses see plain Python types."""
    return value.tolist() if isinstance(value, array.array) else value
