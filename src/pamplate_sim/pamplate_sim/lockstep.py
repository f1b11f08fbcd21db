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
without a controller (DDS discovery on a busy machine took 8-12 s). Nor does the first
boundary come before every node publishing valve commands subscribes to what the
simulator publishes at it (:func:`unheard`): sensor samples are best effort, and a
controller whose subscriptions the simulator had not yet discovered missed the first
ones, started its estimator a period later and went active at 0.11 s instead of 0.105 s
(a seeded run then differed from its repeat). Unless a controller
is on the graph already: then its answer was lost (published before this simulator's
subscription had matched its publisher: a volatile message is not kept for a reader that
joins later), and its timer, on ``/clock``, fires only when simulated time moves on. So
the simulator moves on one period, counted, as often as that happens.

The reference node is on ``/clock`` too, and publishes every few periods: once its
set-points have shown its period, a boundary at which one is due also waits for it,
for at most ``reference_wait`` (without this, a busy machine let its /clock lag until
the controller called the reference stale). Only that long: rclpy's EventsExecutor
fires a timer twice at one instant when a clock jump and its own re-check are both
queued (seen as two set-points with one stamp, then none at the next instant), and a
set-point skipped so never comes. A busy machine makes the run slower, not different.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

#: [s] a command stamp this much before the boundary still answers it (stamps are whole ns).
STAMP_TOLERANCE = 1e-6
#: What :meth:`LockStep.check` found.
STALL, NO_CONTROLLER, REFERENCE_LATE = "stall", "no controller", "reference late"
FIRST_ANSWER_LOST = "first answer lost"


def unheard(commanders: Iterable[str], subscribers: Mapping[str, Iterable[str]]) -> list[str]:
    """Before the first boundary: "<node> on <topic>" for every node publishing valve commands
    (``commanders``) not among the subscribers of a topic the simulator publishes there
    (``subscribers``: topic -> nodes, as the graph shows them), by topic; ["no valve command
    publisher"] without a node to answer."""
    commanders = sorted(set(commanders))
    if not commanders:
        return ["no valve command publisher"]
    return [f"{node} on {topic}" for topic in sorted(subscribers) for node in commanders
            if node not in set(subscribers[topic])]


@dataclass
class PeriodicStream:
    """Messages a node on ``/clock`` publishes from a timer: the next is due one period
    after the last. The period is the longer of the last two intervals: a timer whose
    period is no multiple of the lock-step's alternates between two, and waiting for the
    shorter would wait for a message not due yet."""

    last: float | None = None  # [s] stamp of the newest message
    intervals: tuple[float, ...] = ()  # [s] the last two between messages
    given_up: float | None = None  # [s] the wait for the message due by then ran out
    #: A publisher is on the graph: before the period is known, one is due at every instant
    #: after the last (else the first few arrive when the machine lets them, and a busy run's
    #: controller went active at 0.11 s without the set-point a quiet run's had).
    expected: bool = False

    def seen(self, stamp: float) -> None:
        if self.last is not None and stamp > self.last + STAMP_TOLERANCE:
            self.intervals = (*self.intervals[-1:], stamp - self.last)
        self.last = stamp if self.last is None else max(self.last, stamp)

    @property
    def period(self) -> float | None:
        return max(self.intervals) if self.intervals else None

    def due(self, t: float) -> bool:
        """A message stamped by ``t`` [s] has not arrived yet (never before the period is known,
        nor at an instant its wait was given up at)."""
        if self.given_up is not None and t <= self.given_up + STAMP_TOLERANCE:
            return False
        if self.period is None:
            return self.expected and (self.last is None or t > self.last + STAMP_TOLERANCE)
        return t >= self.last + self.period - STAMP_TOLERANCE

    def give_up(self, t: float) -> None:
        """Stop waiting at ``t`` [s] for the message due. Not a stamp: taken as one, a period
        learnt from a timer's double fire (two set-points 5 ms apart at start-up) went on
        being confirmed by every give-up, and the firmware rig waited in vain every other
        period (313 late set-points, 0.09 x real time)."""
        self.given_up = t


@dataclass
class LockStep:
    period: float  # [s] simulated: the controller's period (1 / its rate)
    timeout: float  # [s] wall: longest wait for the controller's answer
    reference_wait: float = 0.1  # [s] wall: longest wait for a set-point due
    index: int = 0  # boundaries reached: simulated time is index * period
    waiting_since: float | None = None  # [s] wall (monotonic) when the wait for `time` began
    stalls: int = 0  # waits that ran out
    answers: int = 0  # boundaries answered
    answered: bool = False  # the controller has answered the boundary waited at
    references_late: int = 0  # waits for a set-point that ran out
    first_answers_lost: int = 0  # waits before the first answer that ran out with a controller there
    reference: PeriodicStream = field(default_factory=PeriodicStream)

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
        self.answered = False
        return self.time

    def answer(self, stamp: float) -> bool:
        """A valve command stamped ``stamp`` [s] arrived: True if the wait is over."""
        if self.waiting and stamp >= self.time - STAMP_TOLERANCE and not self.answered:
            self.answered = True
            self.answers += 1
        return self._over()

    def reference_seen(self, stamp: float) -> bool:
        """A set-point stamped ``stamp`` [s] arrived: True if the wait is over."""
        self.reference.seen(stamp)
        return self._over()

    @property
    def reference_due_at(self) -> float | None:
        """[s] stamp of the set-point due next (before its period is known: the boundary)."""
        period = self.reference.period
        return self.time if period is None else self.reference.last + period

    def _over(self) -> bool:
        if not (self.waiting and self.answered) or self.reference.due(self.time):
            return False
        self.waiting_since = None
        return True

    def check(self, wall: float, controller_on_graph: bool) -> str | None:
        """What the wait has come to at ``wall``: None (go on waiting), :data:`STALL` or
        :data:`REFERENCE_LATE` (given up, counted: the caller goes on) or, before the first
        answer, :data:`FIRST_ANSWER_LOST` if ``controller_on_graph`` (given up, counted) else
        :data:`NO_CONTROLLER` (the wait starts again)."""
        if not self.waiting:
            return None
        if self.answered and wall - self.waiting_since >= self.reference_wait:
            self.waiting_since = None
            self.references_late += 1
            return REFERENCE_LATE
        if wall - self.waiting_since < self.timeout:
            return None
        if self.answers == 0 and not controller_on_graph:
            self.waiting_since = wall
            return NO_CONTROLLER
        if self.answers == 0:
            self.waiting_since = None
            self.first_answers_lost += 1
            return FIRST_ANSWER_LOST
        self.waiting_since = None
        self.stalls += 1
        return STALL

    def restart_wait(self, wall: float) -> None:
        """After a pause: the controller gets a full ``timeout`` again."""
        if self.waiting:
            self.waiting_since = wall
