"""Frozen configuration dataclasses built from YAML/ROS parameter mappings (no ROS).

Each field carries its unit and description as metadata (``doc``), which is what the
ROS parameter descriptors show; ``from_mapping`` converts and type-checks a mapping and
names the offending parameter ``<prefix>.<field>`` in every error.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

#: Parameters of a node's process (scheduling, CPU wake-up), not of what it computes:
#: declared and applied by pamplate_runtime.node_runtime, left out of the configs below.
NODE_PARAMETERS = ("realtime_priority", "cpu_wakeup_latency")


def doc(unit: str, description: str, read_only: bool = False) -> dict[str, Any]:
    """Field metadata; ``read_only`` parameters cannot change once the node runs."""
    return {"unit": unit, "description": description, "read_only": read_only}


def documented(unit: str, description: str):
    """A dataclass field carrying its unit and description (for parameter descriptors)."""
    return field(metadata=doc(unit, description))


def qualified(prefix: str, name: str) -> str:
    """The ROS parameter name of field ``name`` under ``prefix`` (empty: top level)."""
    return f"{prefix}.{name}" if prefix else name


def from_mapping(cls, prefix: str, values: Mapping[str, Any]):
    """Build the frozen config ``cls`` from a mapping; ValueError naming ``prefix.<field>``."""
    names = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ValueError(f"unknown parameter(s): {', '.join(qualified(prefix, n) for n in unknown)}")
    missing = sorted(set(names) - set(values))
    if missing:
        raise ValueError(f"missing parameter(s): {', '.join(qualified(prefix, n) for n in missing)}")
    converted = {}
    for name, value in values.items():
        kind = names[name].type
        where = qualified(prefix, name)
        if kind == "bool":
            if not isinstance(value, bool):
                raise ValueError(f"{where} must be true or false, got {value!r}")
            converted[name] = value
        elif kind == "int":
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{where} must be an integer, got {value!r}")
            converted[name] = int(value)
        elif kind == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ValueError(f"{where} must be a number, got {value!r}")
            converted[name] = float(value)
        else:  # a vector: tuple[float, float] per axis (x, y), tuple[float, float, float] x y z
            length = kind.count("float")
            numbers = isinstance(value, (list, tuple, np.ndarray)) and all(
                isinstance(v, (int, float, np.number)) and not isinstance(v, bool) for v in value)
            vector = np.asarray(value, dtype=float) if numbers else None
            if vector is None or vector.shape != (length,):
                raise ValueError(f"{where} must be a list of {length} numbers, got {value!r}")
            converted[name] = tuple(float(v) for v in vector)
    return cls(**converted)


def check_values(prefix: str, config: Any, positive: tuple[str, ...], non_negative: tuple[str, ...] = ()) -> None:
    """Every field finite, the named ones > 0 or >= 0; ValueError naming the parameter."""
    for f in fields(config):
        value = np.asarray(getattr(config, f.name), dtype=float)
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{qualified(prefix, f.name)} must be finite, got {getattr(config, f.name)}")
    for name in positive:
        if getattr(config, name) <= 0:
            raise ValueError(f"{qualified(prefix, name)} must be positive, got {getattr(config, name)}")
    for name in non_negative:
        if getattr(config, name) < 0:
            raise ValueError(f"{qualified(prefix, name)} must be >= 0, got {getattr(config, name)}")


@dataclass(frozen=True)
class Range:
    """Inclusive bounds of a parameter (each element of an array), in its unit."""

    low: float
    high: float

    def __post_init__(self) -> None:
        if not self.low <= self.high:
            raise ValueError(f"empty range {self.low} to {self.high}")

    def check(self, name: str, value: Any, unit: str = "") -> None:
        """ValueError naming ``name`` unless every element of ``value`` is within the bounds;
        TypeError if ``value`` is not a number or a list of numbers."""
        try:
            values = np.atleast_1d(np.asarray(value, dtype=float))
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be a number or a list of numbers, got {value!r}") from None
        if not np.all((values >= self.low) & (values <= self.high)):  # NaN fails too
            unit = f" {unit}" if unit and unit != "-" else ""
            raise ValueError(f"{name} must be within {self.low:g} to {self.high:g}{unit}, got {value!r}")


#: What each parameter type must be written as (the type comes from the default).
TYPE_HINTS = {
    bool: "true or false",
    int: "an integer (no decimal point)",
    float: "a real number, written with a decimal point (e.g. 100.0, not 100)",
    str: "a string (quoted if it looks like a number)",
    list: "a list of real numbers, each with a decimal point (e.g. [1.0, 0.5])",
}


def type_error(name: str, value: Any, default: Any) -> ValueError:
    """The error for ``value`` given to a parameter declared with ``default``: what it must be."""
    return ValueError(f"{name} must be {TYPE_HINTS[type(default)]}, got {value!r}")


def same_type(value: Any, default: Any) -> bool:
    """Whether ROS would take ``value`` for a parameter declared with ``default``."""
    if type(default) is list:
        return isinstance(value, (list, tuple)) and all(type(v) is float for v in value)
    return type(value) is type(default)
