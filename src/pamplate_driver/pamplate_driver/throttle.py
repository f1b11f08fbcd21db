"""Repeated warnings, at most one per key and period, saying how many were held back. No ROS."""

from __future__ import annotations

import time
from collections.abc import Callable


class Throttle:
    def __init__(self, period: float, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self.period_ns = round(period * 1e9)
        self._clock_ns = clock_ns
        self._state: dict[str, tuple[int, int]] = {}  # key -> (last said [ns], held back since)

    def __call__(self, key: str, text: str) -> str | None:
        """``text`` to log now (with the count held back since the last one), or None."""
        now = self._clock_ns()
        last, held = self._state.get(key, (None, 0))
        if last is not None and now - last < self.period_ns:
            self._state[key] = (last, held + 1)
            return None
        self._state[key] = (now, 0)
        return f"{text} ({held} more since the last message)" if held else text
