"""Lock-step with the controller (no ROS): simulated time moves one control period at a
time, and only once the controller has answered the period it was given.

The simulator integrates to the boundary k * period, publishes the samples due by then
and ``/clock`` at it, and waits. The controller's timer (on ``/clock``, use_sim_time)
fires at that instant and stamps its valve command with it: a command stamped at or
after the boundary is the answer, and the simulator goes on to the next one. A
controller that does not answer within ``timeout`` wall seconds is a stall: the
simulator goes on without it (the held command runs out, the valves go neutral) and
counts it, so that a dead controller is said, never waited for forever. Before the
controller's first answer, though, the wait goes on: simulated time does not start
without a controller (DDS discovery on a busy machine took 8-12 s). A busy machine
makes the run slower, not different.
"""

from __future__ import annotations

from dataclasses import dataclass

#: [s] a command stamp this much before the boundary still answers it (stamps are whole ns).
STAMP_TOLERANCE = 1e-6
#: What :meth:`LockStep.check` found.
STALL, NO_CONTROLLER = "stall", "no controller"


@dataclass
class LockStep:
    period: float  # [s] simulated: the controller's period (1 / its rate)
    timeout: float  # [s] wall: longest wait for the controller's answer
    index: int = 0  # boundaries reached: simulated time is index * period
    waiting_since: float | None = None  # [s] wall (monotonic) when the wait for `time` began
    stalls: int = 0  # waits that ran out
    answers: int = 0  # boundaries answered

    def __post_init__(self) -> None:
        if not (self.period > 0 and self.timeout > 0):
            raise ValueError(f"period and timeout must be > 0 s, got {self.period}, {self.timeout}")

    @property
    def time(self) -> float:
        """[s] the boundary reached last (simulated)."""
        return self.index * self.period

    @property
    def waiting(self) -> bool:
        return self.waiting_since is not None

    def next_boundary(self, wall: float) -> float:
        """Go on: the next boundary [s], which the controller must answer from ``wall`` on."""
        if self.waiting:
            raise RuntimeError(f"t = {self.time:.3f} s is not answered yet")
        self.index += 1
        self.waiting_since = wall
        return self.time

    def answer(self, stamp: float) -> bool:
        """A valve command stamped ``stamp`` [s] arrived: True if it answers the wait."""
        if not self.waiting or stamp < self.time - STAMP_TOLERANCE:
            return False
        self.waiting_since = None
        self.answers += 1
        return True

    def check(self, wall: float) -> str | None:
        """What the wait has come to at ``wall``: None (go on waiting), :data:`STALL` (given
        up, counted: the caller goes on) or, before the first answer, :data:`NO_CONTROLLER`
        (the wait starts again)."""
        if not self.waiting or wall - self.waiting_since < self.timeout:
            return None
        if self.answers == 0:
            self.waiting_since = wall
            return NO_CONTROLLER
        self.waiting_since = None
        self.stalls += 1
        return STALL

    def restart_wait(self, wall: float) -> None:
        """After a pause: the controller gets a full ``timeout`` again."""
        if self.waiting:
            self.waiting_since = wall
