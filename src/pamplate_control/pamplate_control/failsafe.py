"""Fail-safe decisions: which faults hold the valves at neutral, and why.

No ROS here; the fault bits are those of pamplate_msgs/ControllerStatus (repeated as
plain integers so that this module stays importable without the message package).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

MODE_WAITING = 0
MODE_ACTIVE = 1
MODE_FAILSAFE = 2

FAULT_TOUCHSCREEN_STALE = 1
FAULT_IMU_STALE = 2
FAULT_BALL_LIFTED = 4
FAULT_NON_FINITE = 8
FAULT_BALL_OFF_PLATE = 16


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

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"failsafe.{name} must be a positive number, got {value}")


@dataclass(frozen=True)
class SensorView:
    """What the controller knows about one sensor at decision time."""

    last_stamp: float | None  # [s] sample time of the newest sample, None if never received
    finite: bool  # the newest sample has only finite values


def assess(
    now: float,
    config: FailsafeConfig,
    touchscreen: SensorView,
    imu: SensorView,
    touching: bool,
    reference_finite: bool,
) -> tuple[int, list[str]]:
    """Fault bits and one human-readable reason per fault, before the estimate is used."""
    faults, reasons = 0, []
    for view, timeout, bit, label in (
        (touchscreen, config.touchscreen_timeout, FAULT_TOUCHSCREEN_STALE, "touchscreen"),
        (imu, config.imu_timeout, FAULT_IMU_STALE, "IMU"),
    ):
        if view.last_stamp is None:
            faults |= bit
            reasons.append(f"no {label} data yet")
        elif now - view.last_stamp > timeout:
            faults |= bit
            reasons.append(f"{label} data {now - view.last_stamp:.3f} s old (limit {timeout:.3f} s)")
        elif not view.finite:
            faults |= FAULT_NON_FINITE
            reasons.append(f"non-finite {label} sample")
    if touchscreen.last_stamp is not None and not touching:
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
