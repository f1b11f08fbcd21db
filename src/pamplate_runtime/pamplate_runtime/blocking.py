"""How long the calling thread slept inside a call: waiting for a lock or a sleep, not
for a CPU (no rclpy).

Wall time less the thread's CPU time less its run-queue wait (``/proc/thread-self/
schedstat``, second field, in ns): what is left is time the thread was not runnable.
Preemption and a busy machine add to the run-queue wait only, so the figure stays
honest under load; a DDS send lock held by a sleeping thread shows in it in full.
"""

from __future__ import annotations

import os
import time

SCHEDSTAT = "/proc/thread-self/schedstat"


def run_queue_wait_ns(fd: int) -> int:
    """[ns] the thread's total time runnable but waiting for a CPU (from an open schedstat)."""
    return int(os.pread(fd, 64, 0).split()[1])


class BlockedTime:
    """``start()`` / ``stop()`` around a call, in one thread; ``longest`` [s] since
    :meth:`take_window` and ``longest_ever`` [s]. The schedstat file is opened by the
    first ``start()``, in the thread measured."""

    def __init__(self) -> None:
        self._fd: int | None = None
        self._begin = (0, 0, 0)
        self.longest = 0.0
        self.longest_ever = 0.0

    def start(self) -> None:
        if self._fd is None:
            self._fd = os.open(SCHEDSTAT, os.O_RDONLY)
        self._begin = (time.monotonic_ns(), time.thread_time_ns(), run_queue_wait_ns(self._fd))

    def stop(self) -> None:
        wall, cpu, wait = self._begin
        blocked = (
            (time.monotonic_ns() - wall) - (time.thread_time_ns() - cpu) - (run_queue_wait_ns(self._fd) - wait)
        ) * 1e-9
        self.longest = max(self.longest, blocked)
        self.longest_ever = max(self.longest_ever, blocked)

    def take_window(self) -> float:
        """The longest since the last call, and start a new window."""
        longest, self.longest = self.longest, 0.0
        return longest
