"""The reference node's settings, from flat ROS-style parameters (no ROS here)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from pamplate_sim.plant import PlantParams

from pamplate_control import parameter_ranges
from pamplate_control.feedforward import Feedforward
from pamplate_control.trajectories import (
    Center,
    Circle,
    FeasibilityLimits,
    Figure8,
    Square,
    Trajectory,
    check_feasible,
)

#: name -> (unit, description) of every parameter of config/reference.yaml.
PARAMETERS = {
    "rate": ("Hz", "set-points published per second"),
    "trajectory": ("-", "center, circle, figure8 or square; switch at run time with a smooth transition"),
    "center_x": ("m", "centre of every trajectory (the set-point of 'center'), plate x"),
    "center_y": ("m", "centre of every trajectory, plate y"),
    "transition_time": ("s", "blend time from the old trajectory to a new one"),
    "circle.radius": ("m", "circle radius"),
    "circle.period": ("s", "time per revolution"),
    "circle.direction": ("-", "1 counter-clockwise, -1 clockwise (seen from above)"),
    "figure8.amplitude_x": ("m", "half width of the figure eight along x"),
    "figure8.amplitude_y": ("m", "half height along y (y runs at twice the frequency)"),
    "figure8.period": ("s", "time per figure eight"),
    "square.side": ("m", "side of the square (corners visited rest to rest)"),
    "square.period": ("s", "time per lap (four legs)"),
    "limits.edge_margin": ("m", "closest the ball centre may come to a plate edge"),
    "limits.max_plate_angle": ("rad", "largest plate angle a trajectory may need (muscle stroke)"),
    "limits.max_voltage": ("V", "largest feedforward valve voltage off neutral (the rest is left for feedback)"),
    "limits.max_pressure_fraction": ("-", "largest |dp| a trajectory may need, as a fraction of the supply limit"),
}

TRAJECTORIES = ("center", "circle", "figure8", "square")


def describe(name: str) -> tuple[str, str]:
    return PARAMETERS[name]


def _number(values: Mapping[str, Any], name: str) -> float:
    value = values[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def check_names(values: Mapping[str, Any]) -> None:
    unknown = sorted(set(values) - set(PARAMETERS))
    missing = sorted(set(PARAMETERS) - set(values))
    if unknown:
        raise ValueError(f"unknown reference parameter(s): {', '.join(unknown)}")
    if missing:
        raise ValueError(f"missing reference parameter(s): {', '.join(missing)}")


def rate(values: Mapping[str, Any]) -> float:
    r = _number(values, "rate")
    if r <= 0:
        raise ValueError(f"rate must be positive, got {r}")
    return r


def trajectory(values: Mapping[str, Any]) -> Trajectory:
    """The trajectory the parameters select; ValueError naming the parameter at fault.

    Every shape is built, so a bad value is refused even for a trajectory not selected.
    """
    check_names(values)
    parameter_ranges.check(parameter_ranges.REFERENCE, values, describe)
    kind = values["trajectory"]
    if kind not in TRAJECTORIES:
        raise ValueError(f"trajectory must be one of {', '.join(TRAJECTORIES)}, got {kind!r}")
    x, y = _number(values, "center_x"), _number(values, "center_y")
    direction = values["circle.direction"]
    if isinstance(direction, bool) or direction not in (1, -1):
        raise ValueError(f"circle.direction must be 1 or -1, got {direction!r}")
    builders = {
        "center": lambda: Center(x, y),
        "circle": lambda: Circle(x, y, _number(values, "circle.radius"), _number(values, "circle.period"), direction),
        "figure8": lambda: Figure8(
            x, y, *(_number(values, f"figure8.{k}") for k in ("amplitude_x", "amplitude_y", "period"))
        ),
        "square": lambda: Square(x, y, _number(values, "square.side"), _number(values, "square.period")),
    }
    shapes = {}
    for name, build in builders.items():
        try:
            shapes[name] = build()
        except ValueError as error:
            message = str(error)
            raise ValueError(message if message.startswith(name) else f"{name}.{message}") from None
    return shapes[kind]


def transition_time(values: Mapping[str, Any]) -> float:
    t = _number(values, "transition_time")
    if t <= 0:
        raise ValueError(f"transition_time must be positive, got {t}")
    return t


def limits(values: Mapping[str, Any], params: PlantParams) -> FeasibilityLimits:
    margin = _number(values, "limits.edge_margin")
    fraction = _number(values, "limits.max_pressure_fraction")
    if margin < 0 or margin >= min(params.plate_width, params.plate_length) / 2:
        raise ValueError(f"limits.edge_margin must be in [0, half the plate), got {margin}")
    if not 0 < fraction <= 1:
        raise ValueError(f"limits.max_pressure_fraction must be in (0, 1], got {fraction}")
    angle, voltage = _number(values, "limits.max_plate_angle"), _number(values, "limits.max_voltage")
    if angle <= 0 or voltage <= 0:
        raise ValueError("limits.max_plate_angle and limits.max_voltage must be positive")
    return FeasibilityLimits(
        half_width=params.plate_width / 2 - margin,
        half_length=params.plate_length / 2 - margin,
        max_angle=angle,
        max_pressure_difference=fraction * params.pressure_difference_limit,
        max_voltage=min(voltage, *params.voltage_span),
    )


def checked(
    candidate: Trajectory, feedforward: Feedforward, values: Mapping[str, Any], params: PlantParams
) -> Trajectory:
    """``candidate`` if it is feasible on this rig, else ValueError with the reason."""
    check_feasible(candidate, feedforward, limits(values, params))
    return candidate
