"""When the firmware rig may advance simulated time (no ROS): the pacing of
tests/firmware_rig.py, which runs the firmware in simavr and the plant model in steps of
1 ms, publishes ``/clock`` after each, and bridges UART0 to a pty the driver node opens.

Three waits make a run on simulated time the same however loaded the machine is:

- **delivery**: before ``/clock`` moves on, the driver has published every SENSOR frame
  the rig wrote to the pty (its touchscreen message, matched by the raw counts), so a
  controller that fires at the new time has the samples taken before it;
- **the controller's answer**: its timer fires every ``period`` on ``/clock``; at a tick
  where its next valve command is due, the rig waits until the command stamped then has
  reached the firmware's receive line as a COMMAND frame (the ValveCommand's sequence
  read back from the pty), the counterpart of pamplate_sim.lockstep for a simulator;
- **the reference's set-point**, due by its own period, for at most ``reference_wait``
  (as the simulator's lock-step, for the same rclpy double-fire reason).

The controller's and the reference's periods are learnt from their stamps
(:class:`pamplate_sim.lockstep.PeriodicStream`): until the controller has answered twice
nothing is due and the rig runs free (the caller paces it at real time), so a graph that
starts up is not waited for. A wait that runs out of wall time is counted and given up:
a stall, a late set-point, a late delivery.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from pamplate_sim.lockstep import PeriodicStream

#: What :meth:`Pacing.blocked` waits for.
DELIVERY, CONTROLLER, REFERENCE = "delivery", "controller", "reference"


@dataclass
class Pacing:
    timeout: float  # [s] wall: longest wait for the controller's command
    reference_wait: float = 0.1  # [s] wall: longest wait for a set-point due
    delivery_wait: float = 2.0  # [s] wall: longest wait for the driver to publish a sample
    controller: PeriodicStream = field(default_factory=PeriodicStream)  # commands that reached the wire
    reference: PeriodicStream = field(default_factory=PeriodicStream)
    stalls: int = 0
    references_late: int = 0
    deliveries_late: int = 0
    answers: int = 0
    unanswered: int = 0  # periods time went on from without their command on the wire (stalls among them)
    _commands: dict[int, float] = field(default_factory=dict)  # ValveCommand sequence -> stamp [s], not on the wire yet
    _on_wire: set[int] = field(default_factory=set)  # COMMAND sequences read before their ValveCommand arrived
    _pending: deque[tuple[int, int, int]] = field(default_factory=deque)  # SENSOR frames written, not yet published
    _synced: bool = False  # the driver has published a sample: from then on each frame written is awaited

    # What happened --------------------------------------------------------------------

    def written(self, x_raw: int, y_raw: int, pressure_raw: int) -> None:
        """A SENSOR frame went to the pty."""
        if self._synced:
            self._pending.append((x_raw, y_raw, pressure_raw))

    def published(self, x_raw: int, y_raw: int, pressure_raw: int) -> None:
        """The driver's touchscreen message with these raw counts arrived (frames before it were lost)."""
        self._synced = True
        key = (x_raw, y_raw, pressure_raw)
        if key in self._pending:
            while self._pending.popleft() != key:
                pass

    def command_published(self, stamp: float, sequence: int) -> None:
        """The controller's ValveCommand stamped ``stamp`` [s] arrived."""
        if sequence in self._on_wire:
            self._on_wire.discard(sequence)
            self._answered(stamp)
        else:
            self._commands[sequence] = stamp

    def command_on_wire(self, sequence: int) -> None:
        """A COMMAND frame with ``command_sequence`` came from the pty."""
        stamp = self._commands.pop(sequence, None)
        if stamp is None:  # the frame beat the topic (or a driver neutral, never matched)
            self._on_wire = {*list(self._on_wire)[-100:], sequence}
            return
        self._answered(stamp)
        for older in [s for s, t in self._commands.items() if t <= stamp]:
            del self._commands[older]  # superseded in the driver's slot: never on the wire

    def reference_published(self, stamp: float) -> None:
        self.reference.seen(stamp)

    def _answered(self, stamp: float) -> None:
        self.answers += 1
        self.controller.seen(stamp)

    # Decisions ---------------------------------------------------------------------

    @property
    def lockstep(self) -> bool:
        """The controller's period is known: from now on each of its periods is waited for."""
        return self.controller.period is not None

    def blocked(self, t: float) -> str | None:
        """What time ``t`` [s] (the tick reached) still waits for before the next step."""
        if self.controller.due(t):
            return CONTROLLER
        if self.reference.due(t):
            return REFERENCE
        return None

    def going_on(self, t: float) -> None:
        """Time goes on from ``t`` [s]: counted if the controller's command due then has not come."""
        self.unanswered += self.controller.due(t)

    @property
    def undelivered(self) -> int:
        """SENSOR frames written that the driver has not published yet."""
        return len(self._pending)

    def give_up(self, what: str, t: float) -> None:
        """A wait ran out of wall time: counted, and time goes on without it."""
        if what == CONTROLLER:
            self.stalls += 1
            self.unanswered += 1
            self.controller.seen(t)
        elif what == REFERENCE:
            self.references_late += 1
            self.reference.give_up(t)
        else:
            self.deliveries_late += 1
            self._pending.clear()

    def limit(self, what: str) -> float:
        """[s] wall: how long ``what`` is waited for."""
        return {CONTROLLER: self.timeout, REFERENCE: self.reference_wait, DELIVERY: self.delivery_wait}[what]


def balance(distances: np.ndarray, step: float, tail: float, inside: float = 0.005) -> dict[str, float]:
    """How well the ball was balanced: ``distances`` [m] from the set-point every ``step`` [s]
    from the start, judged over the whole run and its last ``tail`` seconds."""
    d = np.asarray(distances)
    outside = np.nonzero(d > inside)[0]
    last = d[-max(1, int(round(tail / step))):]
    return {
        "largest distance from the centre [mm]": 1000 * float(d.max()),
        f"settling to {1000 * inside:g} mm (last time outside) [s]": (outside[-1] + 1) * step if outside.size else 0.0,
        f"distance over the last {tail:g} s, RMS [mm]": 1000 * float(np.sqrt(np.mean(last ** 2))),
        f"distance over the last {tail:g} s, max [mm]": 1000 * float(last.max()),
        "distance at the end [mm]": 1000 * float(d[-1]),
    }
