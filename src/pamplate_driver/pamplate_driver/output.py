"""What goes to the device next, and when: a bounded, newest-wins output path. No ROS, no I/O.

Bytes handed to the OS cannot be recalled: ``tcflush`` on a pty leaves what the
other side's line discipline already holds (4 KB, measured), and a USB adapter holds
its own. So the age of a command at the valves is bounded *before* the write:

- one command slot, newest wins: a command not yet written when a newer one comes is
  superseded (counted), never queued behind it;
- a command older than ``max_age`` when its turn comes is dropped (counted);
- at most ``MAX_IN_FLIGHT`` commands written and not yet echoed by the device (SENSOR
  ``command_sequence``), and none while the oldest of them is half ``max_age`` old: a
  device that reads slowly or stops gets no more than that, whatever the burst; the
  rest waits in the slot (and expires there);
- when the oldest unechoed command reaches ``max_age`` one neutral follows it, so what
  a stalled device finds on resuming ends in a safe command, not a stale one.

Control frames (CONFIG, HELLO_REQUEST) go first, through a short FIFO that drops its
oldest when full. The writer thread (link.py) asks :meth:`OutputPath.take` what to
write and tells :meth:`OutputPath.written` what the OS took.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from pamplate_driver.commands import neutral
from pamplate_driver.protocol import Command, Frame

#: Commands written and not yet echoed by the device: 60 bytes, what the firmware's 64-byte
#: receive buffer holds; 20 ms of commands at 200 Hz (an echo normally comes 5-10 ms after the write).
MAX_IN_FLIGHT = 4
#: Control frames waiting to be written (CONFIG and HELLO_REQUEST come one at a time).
CONTROL_DEPTH = 4


@dataclass
class OutputCounters:
    superseded: int = 0  # replaced in the slot by a newer command before it was written
    expired: int = 0  # older than max_age when its turn came: not written
    held: int = 0  # commands that had to wait: MAX_IN_FLIGHT unechoed (the device not reading)
    stale_neutral: int = 0  # neutrals written behind unechoed commands that reached max_age
    short_writes: int = 0  # the OS took only part of a frame (its buffer full)
    control_dropped: int = 0
    last_age_ns: int = 0  # age of the last command when it was written
    max_age_ns: int = 0
    last_echo_ns: int = 0  # from the write of a command to the SENSOR frame echoing it
    max_echo_ns: int = 0


@dataclass(frozen=True)
class _Written:
    sequence: int
    stamp_ns: int
    written_ns: int


class OutputPath:
    def __init__(self, max_age_ns: int) -> None:
        self.max_age_ns = max_age_ns
        self.counters = OutputCounters()
        self._slot: tuple[Command, int] | None = None  # (frame, stamp_ns)
        self._slot_held = False
        self._control: deque[Frame] = deque()
        self._in_flight: deque[_Written] = deque()
        self._neutral_pending = False  # a stale-neutral is due behind the unechoed commands
        self._neutral_written = False  # ... and was written: only one per stall

    def reset(self) -> None:
        """A new connection: nothing is in flight, nothing waits."""
        self._slot = None
        self._control.clear()
        self._in_flight.clear()
        self._neutral_pending = self._neutral_written = False

    def offer(self, frame: Command, stamp_ns: int) -> None:
        """A command to write; it replaces one not written yet."""
        if self._slot is not None:
            self.counters.superseded += 1
        self._slot, self._slot_held = (frame, stamp_ns), False

    def control(self, frame: Frame) -> None:
        if len(self._control) >= CONTROL_DEPTH:
            self._control.popleft()
            self.counters.control_dropped += 1
        self._control.append(frame)

    def echoed(self, command_sequence: int, now_ns: int) -> bool:
        """A SENSOR frame says the device applied ``command_sequence``: it and all before it arrived.

        True when a command waits in the slot (the writer has something to do)."""
        for k, entry in enumerate(self._in_flight):
            # Received before it was written, the echo is of an earlier frame: the stale neutral
            # carries sequence 0, which a device echoes until it applies its first command.
            if entry.sequence == command_sequence and now_ns >= entry.written_ns:
                echo = now_ns - entry.written_ns
                self.counters.last_echo_ns = echo
                self.counters.max_echo_ns = max(self.counters.max_echo_ns, echo)
                for _ in range(k + 1):
                    self._in_flight.popleft()
                if not self._in_flight:
                    self._neutral_written = False
                break
        return self._slot is not None

    def take(self, now_ns: int) -> tuple[Frame, int | None] | None:
        """The next frame to write and its stamp (None for control frames), or None."""
        if self._control:
            return self._control[0], None
        if self._in_flight and not self._neutral_written and now_ns - self._in_flight[0].stamp_ns >= self.max_age_ns:
            self._neutral_pending = True
        if self._neutral_pending:
            return neutral(), now_ns
        if self._slot is None:
            return None
        frame, stamp_ns = self._slot
        if now_ns - stamp_ns > self.max_age_ns:
            self._slot = None
            self.counters.expired += 1
            return None
        if len(self._in_flight) >= MAX_IN_FLIGHT or (
                self._in_flight and 2 * (now_ns - self._in_flight[0].stamp_ns) >= self.max_age_ns):
            self.counters.held += not self._slot_held
            self._slot_held = True
            return None
        return frame, stamp_ns

    def written(self, frame: Frame, stamp_ns: int | None, now_ns: int) -> None:
        """``frame`` (from :meth:`take`) is in the OS's hands."""
        if stamp_ns is None:
            self._control.popleft()
            return
        if self._neutral_pending:
            self._neutral_pending = False
            self._neutral_written = True
            self.counters.stale_neutral += 1
        else:
            self._slot = None
        age = now_ns - stamp_ns
        self.counters.last_age_ns = age
        self.counters.max_age_ns = max(self.counters.max_age_ns, age)
        self._in_flight.append(_Written(frame.command_sequence, stamp_ns, now_ns))

    def wake_after_ns(self, now_ns: int) -> int | None:
        """How long the writer may sleep before something falls due (None: until woken)."""
        deadlines = []
        if self._in_flight and not self._neutral_written:
            deadlines.append(self._in_flight[0].stamp_ns + self.max_age_ns)
        if self._slot is not None:
            deadlines.append(self._slot[1] + self.max_age_ns)
        return max(min(deadlines) - now_ns, 0) if deadlines else None
