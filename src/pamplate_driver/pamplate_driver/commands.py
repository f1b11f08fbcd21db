"""Valve commands from ROS to the wire: checks, clamping and the host watchdog.

No ROS here. A command with a NaN/Inf voltage, a stamp older than ``max_age`` or
ahead of the host clock by more than the clock-skew allowance is refused by the rule
the simulator applies too (:func:`pamplate_runtime.stamps.check_command`); the valves
keep the previous, still fresh, command until the watchdog acts. One outside the valve
range is clamped. When no command has been accepted
for ``host_timeout`` the watchdog sends neutral once, before the firmware's own
watchdog (``firmware_timeout``) would.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pamplate_runtime.stamps import FUTURE, NON_FINITE, OLD, check_command

from pamplate_driver.protocol import Command

NEUTRAL_MV = 5000


def _meta(description: str, unit: str) -> dict[str, str]:
    return {"description": description, "unit": unit}


@dataclass(frozen=True)
class CommandConfig:
    """Parameters ``commands.*``."""

    host_timeout: float = field(metadata=_meta("send neutral when no valid command came for this long", "s"))
    firmware_timeout: float = field(metadata=_meta("the firmware's own command watchdog (20-1000 ms)", "s"))
    max_age: float = field(metadata=_meta("refuse commands whose header stamp is older than this", "s"))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> CommandConfig:
        for name in ("host_timeout", "firmware_timeout", "max_age"):
            value = values[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"commands.{name} must be a positive number of seconds, got {value!r}")
        config = cls(**{n: float(values[n]) for n in ("host_timeout", "firmware_timeout", "max_age")})
        if not 0.02 <= config.firmware_timeout <= 1.0:
            raise ValueError(f"commands.firmware_timeout must be within 0.02-1.0 s, got {config.firmware_timeout}")
        if config.host_timeout >= config.firmware_timeout:
            raise ValueError(
                f"commands.host_timeout ({config.host_timeout} s) must be shorter than commands.firmware_timeout "
                f"({config.firmware_timeout} s): the host sends neutral first"
            )
        return config


@dataclass
class CommandCounters:
    accepted: int = 0
    clamped: int = 0
    non_finite: int = 0
    stale: int = 0  # stamped longer ago than max_age
    future: int = 0  # stamped ahead of the host clock beyond the clock-skew allowance
    watchdog_neutral: int = 0  # times the host watchdog sent neutral


class CommandRefused(ValueError):
    """A ValveCommand that must not reach the valves; the message says why."""


class CommandGate:
    def __init__(self, config: CommandConfig, min_voltage: float, max_voltage: float) -> None:
        self.config = config
        self.min_voltage, self.max_voltage = min_voltage, max_voltage
        self.counters = CommandCounters()
        self._last_accepted_ns: int | None = None
        self._neutral_sent = True  # nothing to time out before the first command

    def accept(self, valve_x: float, valve_y: float, sequence: int, stamp_ns: int, now_ns: int) -> Command:
        """The wire command for a ValveCommand; CommandRefused if it must not be sent."""
        refusal = check_command(
            valve_x, valve_y, sequence, stamp_ns, now_ns, self.config.max_age, "commands.max_age"
        )
        if refusal is not None:
            counter = {NON_FINITE: "non_finite", OLD: "stale", FUTURE: "future"}[refusal.kind]
            setattr(self.counters, counter, getattr(self.counters, counter) + 1)
            raise CommandRefused(refusal.reason)
        clamped = [min(max(v, self.min_voltage), self.max_voltage) for v in (valve_x, valve_y)]
        if clamped != [valve_x, valve_y]:
            self.counters.clamped += 1
        self.counters.accepted += 1
        self._last_accepted_ns = now_ns
        self._neutral_sent = False
        return Command(*(round(v * 1000) for v in clamped), command_sequence=sequence & 0xFFFFFFFF)

    def watchdog(self, now_ns: int) -> Command | None:
        """Neutral, once, when the last accepted command is older than host_timeout."""
        if self._neutral_sent or (now_ns - self._last_accepted_ns) * 1e-9 < self.config.host_timeout:
            return None
        self._neutral_sent = True
        self.counters.watchdog_neutral += 1
        return neutral()


def neutral(sequence: int = 0) -> Command:
    return Command(NEUTRAL_MV, NEUTRAL_MV, command_sequence=sequence)
