"""Compute time and period statistics of a periodic callback (no ROS)."""

from __future__ import annotations

from collections import deque

import numpy as np


class LoopTiming:
    """The last ``window`` callbacks: their durations and the intervals between their starts."""

    def __init__(self, window: int = 2000):
        self.durations: deque[float] = deque(maxlen=window)
        self.periods: deque[float] = deque(maxlen=window)
        self._last_start: float | None = None

    def record(self, start: float, end: float) -> None:
        """One callback, ``start`` and ``end`` on a monotonic clock [s]."""
        if self._last_start is not None:
            self.periods.append(start - self._last_start)
        self._last_start = start
        self.durations.append(end - start)

    def restart(self) -> None:
        """Forget the last start (the period changed)."""
        self._last_start = None

    def summary(self) -> dict[str, float]:
        """Median, 99th percentile and maximum of both, in seconds (NaN when empty)."""
        out = {}
        for label, values in (("compute", self.durations), ("period", self.periods)):
            data = np.array(values) if values else np.array([np.nan])
            out[f"{label}_median"] = float(np.median(data))
            out[f"{label}_p99"] = float(np.percentile(data, 99))
            out[f"{label}_max"] = float(np.max(data))
        return out
