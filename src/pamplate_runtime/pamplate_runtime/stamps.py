"""Message stamps against the receiver's clock: one rule for every stamped input (no ROS).

A stamp (builtin_interfaces/Time: int32 sec, uint32 nanosec) becomes integer
nanoseconds here, never through ``rclpy.time.Time.from_msg`` (which raises on a
negative second). It is then checked in both directions: stamped longer ago than the
receiver's limit, or ahead of the receiver's clock by more than :data:`CLOCK_SKEW`,
and it is refused with a reason. Zero and negative stamps are just very old.

The valve-command rule (:func:`check_command`) is the one the hardware driver and the
simulator both apply, so a command one of them refuses the other refuses too.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

#: [s] how far ahead of the receiver's clock a stamp may be. It covers the order in which
#: a simulator publishing /clock sends a sample and the clock tick of its instant (at most
#: one 5 ms sample period apart at the receiver) and the offset of NTP-synchronised
#: machines (about 1 ms on a LAN); a stamp further ahead would keep data "fresh" that is not.
CLOCK_SKEW = 0.010
#: [s] a stamp this far from the receiver's clock is no delay and no skew: the sender and
#: the receiver read different clocks (simulated time against wall time).
CLOCK_MISMATCH = 3600.0

OLD, FUTURE, NON_FINITE = "old", "future", "non-finite"
USE_SIM_TIME_HINT = (
    "the clocks differ by far more than any delay or skew: use_sim_time is probably wrong "
    "(true on every node when the simulator publishes /clock, i.e. real_time_factor != 1; "
    "false on the rig and with real_time_factor 1)"
)


@dataclass(frozen=True)
class Refusal:
    kind: str  # OLD, FUTURE or NON_FINITE
    reason: str  # one line for a log or a status message


def to_ns(stamp) -> int:
    """A builtin_interfaces/Time (any ``sec``, ``nanosec``) as integer nanoseconds; never raises."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def to_seconds(stamp) -> float:
    return to_ns(stamp) * 1e-9


def clock_hint(offset: float) -> str:
    """What to add to a message about a stamp ``offset`` seconds from the receiver's clock."""
    return f"; {USE_SIM_TIME_HINT}" if abs(offset) > CLOCK_MISMATCH else ""


def check_age(
    what: str, age: float, max_age: float, limit: str = "limit", skew: float = CLOCK_SKEW
) -> Refusal | None:
    """None if ``age`` (receiver's now - stamp, seconds) is at most ``max_age`` and at least
    ``-skew``; else the refusal, naming ``limit`` (the parameter that sets ``max_age``)."""
    if not age <= max_age:  # NaN too
        kind, text = OLD, f"{what} is stamped {age:.3f} s before this node's clock ({limit} {max_age:g} s)"
    elif age < -skew:
        kind, text = FUTURE, f"{what} is stamped {-age:.3f} s ahead of this node's clock (allowed skew {skew:g} s)"
    else:
        return None
    return Refusal(kind, text + clock_hint(age))


def check_stamp(what: str, stamp_ns: int, now_ns: int, max_age: float, limit: str = "limit") -> Refusal | None:
    """:func:`check_age` of a stamp and a clock reading in integer nanoseconds."""
    return check_age(what, (now_ns - stamp_ns) * 1e-9, max_age, limit)


def check_command(
    valve_x: float, valve_y: float, sequence: int, stamp_ns: int, now_ns: int, max_age: float, limit: str
) -> Refusal | None:
    """The valve-command acceptance rule of the driver and the simulator: None to accept."""
    if not (math.isfinite(valve_x) and math.isfinite(valve_y)):
        return Refusal(NON_FINITE, f"valve command {sequence} is not finite ({valve_x}, {valve_y})")
    return check_stamp(f"valve command {sequence}", stamp_ns, now_ns, max_age, limit)


@dataclass
class Refusals:
    """Refusals counted by kind, and the latest one (for diagnostics)."""

    counts: Counter = field(default_factory=Counter)
    last: Refusal | None = None

    def add(self, refusal: Refusal) -> Refusal:
        self.counts[refusal.kind] += 1
        self.last = refusal
        return refusal

    @property
    def total(self) -> int:
        return sum(self.counts.values())
