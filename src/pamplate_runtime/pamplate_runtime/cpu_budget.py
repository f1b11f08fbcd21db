"""Whether a real-time process uses more CPU than a loop that keeps up can (no rclpy).

A SCHED_FIFO thread that never blocks keeps every normally scheduled process off its
core (RT throttling leaves them 5 %), and threads of the same priority on it as well:
signals go unhandled, a ``ros2 param get`` waits for minutes. A node whose loop keeps
up sleeps part of each period; one that cannot keep up never sleeps and runs into RT
throttling (95 % of each second). A process busier than ``share`` of a core for
``windows`` consecutive windows is overrunning, and had better give its priority up.
The share is not a machine's measured load: the simulator used 33-41 % of a core on one
VM and 63-75 % (86-89 % beside its graph) on one that runs the same code half as fast,
and was demoted there at the former 80 % while it kept up.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

#: [-] of one core: a loop still sleeping a tenth of the time keeps up.
SHARE = 0.9
WINDOW = 1.0  # [s]
WINDOWS = 3


def process_cpu_time() -> float:
    """[s] user + system time of every thread of this process."""
    times = os.times()
    return times.user + times.system


class CpuBudget:
    def __init__(
        self,
        share: float = SHARE,
        window: float = WINDOW,
        windows: int = WINDOWS,
        clock: Callable[[], float] = time.monotonic,
        cpu: Callable[[], float] = process_cpu_time,
    ) -> None:
        self.share, self.window, self.windows = share, window, windows
        self._clock, self._cpu = clock, cpu
        self._start = (clock(), cpu())
        self._over = 0

    def overrun(self) -> float | None:
        """Call often: the share of a core used in the last window once ``windows``
        windows in a row were above ``share``, else None."""
        wall0, cpu0 = self._start
        wall, cpu = self._clock(), self._cpu()
        if wall - wall0 < self.window:
            return None
        used = (cpu - cpu0) / (wall - wall0)
        self._start = (wall, cpu)
        self._over = self._over + 1 if used > self.share else 0
        return used if self._over >= self.windows else None
