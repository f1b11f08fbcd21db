"""Fail-safe decisions: which faults hold the valves at neutral, and why.

No ROS here; the fault bits are those of pamplate_msgs/ControllerStatus (repeated as
plain integers so that this module stays importable without the message package).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from pamplate_runtime.stamps import clock_hint

if TYPE_CHECKING:
    from pamplate_sim.plant import PlantParams

MODE_WAITING = 0
MODE_ACTIVE = 1
MODE_FAILSAFE = 2

FAULT_TOUCHSCREEN_STALE = 1
FAULT_IMU_STALE = 2
FAULT_BALL_LIFTED = 4
FAULT_NON_FINITE = 8
FAULT_BALL_OFF_PLATE = 16
FAULT_CONFLICTING_PUBLISHERS = 32


@dataclass(frozen=True)
class FailsafeConfig:
    touchscreen_timeout: float = field(
        metadata={"unit": "s", "description": "oldest acceptable touchscreen sample; older: valves neutral"}
    )
    imu_timeout: float = field(
        metadata={"unit": "s", "description": "oldest acceptable IMU sample; older: valves neutral"}
    )
    warmup: float = field(
        metadata={"unit": "s", "description": "the estimator runs this long with neutral valves after a (re)start"}
    )
    reference_timeout: float = field(
        metadata={
            "unit": "s",
            "description": "a set-point older than this is held at its position, derivatives dropped",
        }
    )
    position_jump: float = field(
        metadata={
            "unit": "m",
            "description": "a touchscreen reading this far (and 10 sigma) from the estimate restarts the estimator",
        }
    )
    reference_edge_margin: float = field(
        metadata={"unit": "m", "description": "a set-point closer than this to a plate edge is refused"}
    )
    max_plate_angle: float = field(
        metadata={"unit": "rad", "description": "a set-point whose feedforward needs a larger plate angle is refused"}
    )

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"failsafe.{name} must be a positive number, got {value}")


@dataclass(frozen=True)
class SensorView:
    """What the controller knows about one sensor at decision time."""

    last_stamp: float | None  # [s] sample time of the newest accepted sample, None if none yet
    finite: bool  # the newest sample has only finite values
    refused: str | None = None  # why the latest sample was refused, if it came after the newest accepted one


def assess(
    now: float,
    config: FailsafeConfig,
    touchscreen: SensorView,
    imu: SensorView,
    touching: bool,
    reference_finite: bool,
    touch_needed: bool = True,
) -> tuple[int, list[str]]:
    """Fault bits and one human-readable reason per fault, before the estimate is used.
    ``touch_needed`` False (no ball on the plate): the touchscreen is not checked."""
    faults, reasons = 0, []
    sensors = [(imu, config.imu_timeout, FAULT_IMU_STALE, "IMU")]
    if touch_needed:
        sensors.insert(0, (touchscreen, config.touchscreen_timeout, FAULT_TOUCHSCREEN_STALE, "touchscreen"))
    for view, timeout, bit, label in sensors:
        refused = f" (last sample refused: {view.refused})" if view.refused else ""
        if view.last_stamp is None:
            faults |= bit
            reasons.append(f"no {label} data yet{refused}")
        elif now - view.last_stamp > timeout:
            faults |= bit
            age = now - view.last_stamp
            reasons.append(f"{label} data {age:.3f} s old (limit {timeout:.3f} s){clock_hint(age)}{refused}")
        elif not view.finite:
            faults |= FAULT_NON_FINITE
            reasons.append(f"non-finite {label} sample")
    if touch_needed and touchscreen.last_stamp is not None and not touching:
        faults |= FAULT_BALL_LIFTED
        reasons.append("ball not touching the screen")
    if not reference_finite:
        faults |= FAULT_NON_FINITE
        reasons.append("non-finite reference")
    return faults, reasons


def estimate_faults(estimate, half_width: float, half_length: float) -> tuple[int, list[str]]:
    """Faults found in the state estimate itself (non-finite, ball beyond the plate edge)."""
    if not all(math.isfinite(v) for v in estimate):
        return FAULT_NON_FINITE, ["non-finite state estimate"]
    x, y = estimate[0], estimate[2]
    if abs(x) > half_width or abs(y) > half_length:
        return FAULT_BALL_OFF_PLATE, [f"estimated ball at ({x:.3f}, {y:.3f}) m is off the plate"]
    return 0, []


def publisher_faults(counts: Mapping[str, int]) -> tuple[int, list[str]]:
    """``counts``: topic -> its publishers (valve_command: this controller's included); more
    than one is a fault (a second rig, or a bag replay, on the same domain)."""
    crowded = {topic: n for topic, n in counts.items() if n > 1}
    if not crowded:
        return 0, []
    listed = ", ".join(f"{n} on {topic}" for topic, n in sorted(crowded.items()))
    return FAULT_CONFLICTING_PUBLISHERS, [f"conflicting publishers ({listed}): a second rig on this ROS domain?"]


@dataclass(frozen=True)
class ReferenceLimits:
    """What a set-point may ask of the rig (derived from the plant and FailsafeConfig)."""

    half_width: float  # [m] largest |x| of the ball centre: plate half width minus the margin
    half_length: float  # [m] largest |y|
    max_angle: float  # [rad] largest plate angle the feedforward may need
    max_pressure_difference: float  # [Pa] largest |dp| (the supply limit)
    input_low: float  # [V off neutral] valve range
    input_high: float

    @classmethod
    def of(cls, params: PlantParams, config: FailsafeConfig) -> ReferenceLimits:
        """The limits of a controller designed on ``params``."""
        margin = config.reference_edge_margin
        return cls(
            params.plate_width / 2 - margin,
            params.plate_length / 2 - margin,
            config.max_plate_angle,
            params.pressure_difference_limit,
            params.valve_min_voltage - params.valve_neutral_voltage,
            params.valve_max_voltage - params.valve_neutral_voltage,
        )

    @cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) per column of :data:`REFERENCE_COLUMNS`."""
        symmetric = [self.half_width, self.half_length] + [self.max_angle] * 2 + [self.max_pressure_difference] * 2
        low = [-v for v in symmetric] + [self.input_low] * 2
        return np.array(low), np.array(symmetric + [self.input_high] * 2)


#: Columns of the values :func:`reference_refusal` checks: (what, unit, parameter that sets the limit).
REFERENCE_COLUMNS = (
    ("x", "m", "failsafe.reference_edge_margin"),
    ("y", "m", "failsafe.reference_edge_margin"),
    ("plate angle x", "rad", "failsafe.max_plate_angle"),
    ("plate angle y", "rad", "failsafe.max_plate_angle"),
    ("pressure difference x", "Pa", "plant.pressure_difference_limit"),
    ("pressure difference y", "Pa", "plant.pressure_difference_limit"),
    ("feedforward voltage off neutral x", "V", "the valve range"),
    ("feedforward voltage off neutral y", "V", "the valve range"),
)


def reference_refusal(values: np.ndarray, limits: ReferenceLimits) -> str | None:
    """Why a set-point is refused, or None. ``values`` (M, 8): the :data:`REFERENCE_COLUMNS`
    (ball position, plate angles, pressure differences, feedforward voltages) at M instants
    of the time it may be carried forward. One comparison when nothing is broken."""
    low, high = limits.bounds
    outside = (values < low) | (values > high)
    if not outside.any():
        return None
    column = int(np.argmax(outside.any(axis=0)))
    what, unit, limit = REFERENCE_COLUMNS[column]
    worst = values[np.argmax(np.abs(values[:, column])), column]
    return f"set-point {what} {worst:.4g} {unit} is outside [{low[column]:.4g}, {high[column]:.4g}] {unit} ({limit})"
