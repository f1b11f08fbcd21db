"""Declare ROS parameters with descriptors (unit, range) and check what a node is given.

``declare_dataclass_parameters`` declares a frozen dataclass's fields as ``<prefix>.<field>``.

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
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from pamplate_runtime.config import Range, qualified, same_type, type_error
from pamplate_runtime.params_files import (
    check_known,
    check_layering,
    check_sections,
    params_file_paths,
    read_params_file,
)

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


def declare(node: Node, name: str, default: Any, description: str, unit: str = "", *, read_only: bool = False,
            bounds: Range | None = None) -> Any:
    """Declare ``name`` with a descriptor: ``description [unit]``, ``bounds`` as its range (a
    scalar's), ``read_only``. The value given in a file or override must have the type of
    ``default`` and lie within ``bounds``, else a ValueError that names the parameter and
    says what it must be. A list default is a double array; ``[]`` means "not given"
    (rclpy answers nothing for a parameter without a value). Returns the value.
    """
    if type(default) is list:
        default = [float(v) for v in default]
    given = node._parameter_overrides.get(name)  # what the files and -p said, for our own message
    if given is not None:
        value = _plain(given.value)
        if not same_type(value, default):
            raise type_error(name, value, default)
        if bounds is not None:
            bounds.check(name, value, unit)
    descriptor = ParameterDescriptor(name=name, type=_TYPES[type(default)], read_only=read_only,
                                     description=f"{description} [{unit}]" if unit else description)
    if bounds is not None and type(default) is float:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(bounds.low), to_value=bounds.high)]
    elif bounds is not None and type(default) is int:
        descriptor.integer_range = [IntegerRange(from_value=int(bounds.low), to_value=int(bounds.high), step=1)]
    if default == []:  # rclpy would take [] for a byte array
        node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, descriptor)
        if given is None:
            node.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])])
    else:
        node.declare_parameter(name, default, descriptor)
    return _plain(node.get_parameter(name).value)


def declare_dataclass_parameters(
    node: Node,
    prefix: str,
    cls: type[T],
    defaults: Mapping[str, Any],
    on_change: Callable[[T], None] | None = None,
    ranges: Mapping[str, Range] | None = None,
) -> T:
    """Declare ``prefix.<field>`` (``<field>`` if prefix is empty) for every field of ``cls``.

    Returns ``cls.from_mapping`` of the values. Raises ValueError naming the parameter
    when a value is missing, of the wrong type, outside its range (``ranges``, by
    parameter name) or invalid. A later change is refused (with the reason) unless the
    whole set stays valid; ``on_change`` receives the new value after an accepted
    change. Fields whose metadata says ``read_only`` are declared read-only.
    """
    ranges = ranges or {}
    parameter_of = {qualified(prefix, f.name): f for f in fields(cls)}
    missing = [name for name, f in parameter_of.items() if f.name not in defaults]
    if missing:
        raise ValueError(f"no default for {', '.join(missing)} in the installed YAML")
    for name, f in parameter_of.items():
        default = defaults[f.name]
        if f.type == "float" and type(default) is int:  # "0" in the YAML for a real-valued field
            default = float(default)
        if type(default) not in _TYPES:
            raise ValueError(f"{name}: unsupported default {default!r} in the installed YAML")
        declare(node, name, default, f.metadata.get("description", f.name), f.metadata.get("unit", ""),
                read_only=bool(f.metadata.get("read_only", False)), bounds=ranges.get(name))

    def current(changed: list[Parameter] = ()) -> dict[str, Any]:
        values = {f.name: _plain(node.get_parameter(name).value) for name, f in parameter_of.items()}
        values.update({parameter_of[p.name].name: _plain(p.value) for p in changed if p.name in parameter_of})
        return values

    result = cls.from_mapping(current())

    def validate(changed: list[Parameter]) -> SetParametersResult:
        mine = [p for p in changed if p.name in parameter_of]
        if not mine:
            return SetParametersResult(successful=True)
        try:
            for p in mine:
                if p.name in ranges:
                    ranges[p.name].check(p.name, _plain(p.value), parameter_of[p.name].metadata.get("unit", ""))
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


def refuse_unless(node: Node, names: tuple[str, ...], check: Callable[[Mapping[str, Any]], None]) -> None:
    """A rule across parameters (``check`` of their values raises ValueError): checked now,
    so that start-up stops, and on every change of one of ``names``, refused with the reason."""

    def values(changed: list[Parameter] = ()) -> dict[str, Any]:
        out = {name: _plain(node.get_parameter(name).value) for name in names}
        out.update({p.name: _plain(p.value) for p in changed if p.name in out})
        return out

    check(values())

    def validate(changed: list[Parameter]) -> SetParametersResult:
        if not any(p.name in names for p in changed):
            return SetParametersResult(successful=True)
        try:
            check(values(changed))
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(validate)


def check_given_parameters(node: Node, argv: list[str]) -> None:
    """Refuse what rcl would ignore: a params file without a section for this node (or with a
    key meant for it that does not apply), any parameter given that the node never
    declared (a misspelt name, said with the nearest valid one), and a value rcl dropped
    because an earlier file gave the parameter another type. ValueError in one line."""
    name = node.get_fully_qualified_name()
    files = {path: read_params_file(path) for path in params_file_paths(argv)}
    check_sections(files, name)
    check_known(set(node._parameter_overrides), set(node._parameters), name)
    check_layering(files, name, {n: _plain(p.value) for n, p in node._parameter_overrides.items()})


def _plain(value: Any) -> Any:
    """ROS array values (array.array) as lists, so dataclasses see plain Python types."""
    return value.tolist() if isinstance(value, array.array) else value
