"""Compute time and period statistics of a periodic callback (no ROS)."""

from __future__ import annotations

from collections import deque

import numpy as np


class LoopTiming:
    """The last ``window`` callbacks: their durations, the CPU time they used (the
    duration less any preemption) and the intervals between their starts."""

    def __init__(self, window: int = 2000):
        self.durations: deque[float] = deque(maxlen=window)
        self.cpu_times: deque[float] = deque(maxlen=window)
        self.periods: deque[float] = deque(maxlen=window)
        self._last_start: float | None = None

    def record(self, start: float, end: float, cpu_time: float) -> None:
        """One callback: ``start`` and ``end`` on a monotonic clock, ``cpu_time`` the
        thread's CPU time it took [s]."""
        if self._last_start is not None:
            self.periods.append(start - self._last_start)
        self._last_start = start
        self.durations.append(end - start)
        self.cpu_times.append(cpu_time)

    def restart(self) -> None:
        """Forget the last start (the period changed)."""
        self._last_start = None

    def summary(self) -> dict[str, float]:
        """Median, 99th percentile and maximum of each, in seconds (NaN when empty)."""
        out = {}
        for label, values in (("compute", self.durations), ("cpu", self.cpu_times), ("period", self.periods)):
            data = np.array(values) if values else np.array([np.nan])
            out[f"{label}_median"] = float(np.median(data))
            out[f"{label}_p99"] = float(np.percentile(data, 99))
            out[f"{label}_max"] = float(np.max(data))
        return out
