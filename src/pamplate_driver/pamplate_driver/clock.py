"""Firmware microseconds to host time.

The Mega's micros() wraps every 71.6 min and runs off its own oscillator. Each
reading is unwrapped against the previous one; the offset to host time is the
smallest (host receive time - firmware time) seen in a sliding window: the frame
that met the least serial/USB delay is the best estimate, and the window lets the
offset follow the oscillator's drift. A better frame lowers the offset gradually
(at most ``slew`` of the firmware time elapsed), so stamps never run backwards.
:meth:`FirmwareClock.discontinuity` tells a reading that cannot belong to the mapped
run of the firmware (it restarted, its HELLO lost): time going back, or a sample
mapped to after its own arrival. No ROS here.
"""

from __future__ import annotations

from collections import deque

_WRAP = 1 << 32
_HALF = 1 << 31


#: [ns] how far the mapping may place a sample after its arrival before the firmware time
#: counts as jumped: as long as the offset window, so that a stretch of delayed frames (a
#: host at load 30 delayed them by more than 0.25 s, measured: false restarts) is no restart.
#: Only a restart after more than 2^31 us of uptime needs this sign; STATUS uptime going
#: back finds it within 0.1 s as well.
AHEAD_TOLERANCE_NS = 2_000_000_000


class FirmwareClock:
    def __init__(self, window_ns: int = 2_000_000_000, slew: float = 0.1) -> None:
        self.window_ns = window_ns
        self.slew = slew
        self.reset()

    def discontinuity(self, raw_us: int, host_ns: int) -> str | None:
        """Why a reading ``raw_us`` arriving at ``host_ns`` is not from the firmware run mapped so
        far (it restarted), or None. Call before :meth:`observe`."""
        if self._offset_ns is None:
            return None
        delta_us = (raw_us - self._last_us + _HALF) % _WRAP - _HALF
        if delta_us < 0:
            return f"firmware time went back {-delta_us / 1e6:.3f} s"
        ahead_ns = (self._last_us + delta_us) * 1000 + self._offset_ns - host_ns
        if ahead_ns > AHEAD_TOLERANCE_NS:
            return f"firmware time {ahead_ns / 1e9:.3f} s ahead of the sample's arrival"
        return None

    def reset(self) -> None:
        """Forget everything (the firmware restarted: its clock starts again at 0)."""
        self._last_us: int | None = None
        self._offsets: deque[tuple[int, int]] = deque()  # (host_ns, offset_ns), offsets increasing
        self._offset_ns: int | None = None
        self._observed_us = 0

    def unwrap(self, raw_us: int) -> int:
        """A u32 micros() reading as a monotonic microsecond count."""
        if self._last_us is None:
            self._last_us = raw_us
            return raw_us
        delta = (raw_us - self._last_us + _HALF) % _WRAP - _HALF
        self._last_us += delta
        return self._last_us

    def observe(self, raw_us: int, host_ns: int) -> None:
        """A frame whose latest sample was taken at ``raw_us`` arrived at ``host_ns``."""
        firmware_us = self.unwrap(raw_us)
        offset = host_ns - firmware_us * 1000
        while self._offsets and self._offsets[-1][1] >= offset:
            self._offsets.pop()
        self._offsets.append((host_ns, offset))
        while self._offsets[0][0] < host_ns - self.window_ns:
            self._offsets.popleft()
        best = self._offsets[0][1]
        if self._offset_ns is None or best >= self._offset_ns:
            self._offset_ns = best
        else:
            elapsed_ns = max(firmware_us - self._observed_us, 0) * 1000
            self._offset_ns = max(best, self._offset_ns - round(self.slew * elapsed_ns))
        self._observed_us = firmware_us

    def to_host_ns(self, raw_us: int) -> int:
        """Host time [ns] of a firmware reading (call observe first)."""
        return self.unwrap(raw_us) * 1000 + self._offset_ns
