"""Ball reference trajectories with their time derivatives up to the snap.

No ROS here. Every trajectory gives, for a time t [s] since it started, an array
(ORDER+1, 2): rows are the position [m] and its derivatives up to the fourth, columns
x and y. ``t`` may be an array of shape (M,), giving (M, ORDER+1, 2). The derivatives
are exact (analytic or Bernstein polynomials), so the controller's feedforward sees a
smooth snap. :func:`check_feasible` refuses a trajectory that leaves the plate or
needs more plate angle, pressure or valve voltage than the rig has.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BPoly

from pamplate_control.feedforward import ORDER, Feedforward

DERIVATIVES = ORDER + 1


def _smoothstep() -> list[BPoly]:
    """0 -> 1 on [0, 1] with derivatives 1..ORDER zero at both ends, and its derivatives."""
    rest = [0.0] * ORDER
    step = BPoly.from_derivatives([0.0, 1.0], [[0.0, *rest], [1.0, *rest]])
    return [step.derivative(k) if k else step for k in range(DERIVATIVES)]


_STEP = _smoothstep()


def _step(t: np.ndarray, duration: float) -> np.ndarray:
    """The smooth step over ``duration`` and its time derivatives: shape (DERIVATIVES, M)."""
    tau = np.clip(t / duration, 0.0, 1.0)
    inside = (t > 0.0) & (t < duration)
    out = np.array([_STEP[k](tau) / duration**k for k in range(DERIVATIVES)])
    out[1:] *= inside
    return out


def _sinusoid(t: np.ndarray, amplitude: float, omega: float, phase: float) -> np.ndarray:
    """amplitude sin(omega t + phase) and its derivatives: shape (M, DERIVATIVES)."""
    k = np.arange(DERIVATIVES)
    return amplitude * omega**k * np.sin(omega * t[:, None] + phase + k * math.pi / 2)


#: [s] longest time between the samples :func:`check_feasible` takes.
CHECK_STEP = 0.005
#: Samples per shortest feature (:meth:`Trajectory.finest`: a period, a leg, a blend) that
#: :func:`check_feasible` takes at least: a 1 ms blend is checked every 5 us, not skipped
#: between two 5 ms samples.
CHECKS_PER_FEATURE = 200


class Trajectory:
    """Base: ``name``, ``duration`` to check (one period), ``sample(t)``."""

    name = ""
    duration = 0.0

    def finest(self) -> float:
        """[s] the shortest time over which the set-point changes shape; inf for a constant one."""
        return math.inf

    def check_times(self, start: float = 0.0, span: float | None = None) -> np.ndarray:
        """Times over [start, start + span] (default: one period) fine enough for :func:`check_feasible`."""
        span = self.duration if span is None else span
        step = min(CHECK_STEP, self.finest() / CHECKS_PER_FEATURE)
        return np.arange(start, start + max(span, step) + step, step)

    def sample(self, t):
        times = np.atleast_1d(np.asarray(t, dtype=float))
        out = self._sample(times)
        return out[0] if np.ndim(t) == 0 else out

    def _sample(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class Center(Trajectory):
    """Hold the ball at a point (default the plate centre)."""

    x: float = 0.0
    y: float = 0.0
    name = "center"

    def _sample(self, t):
        out = np.zeros((t.size, DERIVATIVES, 2))
        out[:, 0] = (self.x, self.y)
        return out


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be positive, got {value}")


@dataclass(frozen=True)
class Circle(Trajectory):
    """Circle about (x, y) starting at angle 0 (the +x side), counter-clockwise if direction is +1."""

    x: float
    y: float
    radius: float
    period: float
    direction: int = 1
    name = "circle"

    def __post_init__(self):
        _positive("radius", self.radius)
        _positive("period", self.period)
        if self.direction not in (1, -1):
            raise ValueError(f"direction must be 1 (counter-clockwise) or -1, got {self.direction}")

    @property
    def duration(self):
        return self.period

    def finest(self):
        return self.period

    def _sample(self, t):
        omega = self.direction * 2 * math.pi / self.period
        out = np.stack([_sinusoid(t, self.radius, omega, math.pi / 2), _sinusoid(t, self.radius, omega, 0.0)], -1)
        out[:, 0] += (self.x, self.y)
        return out


@dataclass(frozen=True)
class Figure8(Trajectory):
    """Lissajous 1:2 about (x, y): x = a_x sin(w t), y = a_y sin(2 w t), w = 2 pi / period."""

    x: float
    y: float
    amplitude_x: float
    amplitude_y: float
    period: float
    name = "figure8"

    def __post_init__(self):
        _positive("amplitude_x", self.amplitude_x)
        _positive("amplitude_y", self.amplitude_y)
        _positive("period", self.period)

    @property
    def duration(self):
        return self.period

    def finest(self):
        return self.period / 2  # y runs at twice the frequency

    def _sample(self, t):
        omega = 2 * math.pi / self.period
        out = np.stack([_sinusoid(t, self.amplitude_x, omega, 0.0), _sinusoid(t, self.amplitude_y, 2 * omega, 0.0)], -1)
        out[:, 0] += (self.x, self.y)
        return out


class Waypoints(Trajectory):
    """Visit points in turn, rest to rest with a smooth step per leg, and loop back to the first."""

    name = "waypoints"

    def __init__(self, points: Sequence[Sequence[float]], leg_time: float):
        self.points = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(self.points) < 2:
            raise ValueError("waypoints need at least two points")
        if not np.all(np.isfinite(self.points)):
            raise ValueError("waypoints must be finite")
        _positive("leg time", leg_time)
        self.leg_time = leg_time

    @property
    def duration(self):
        return self.leg_time * len(self.points)

    def finest(self):
        return self.leg_time

    def _sample(self, t):
        leg_count = len(self.points)
        legs = np.floor(t / self.leg_time).astype(int)
        start = self.points[legs % leg_count]
        delta = self.points[(legs + 1) % leg_count] - start
        step = _step(t - legs * self.leg_time, self.leg_time)  # (DERIVATIVES, M)
        out = step.T[:, :, None] * delta[:, None, :]
        out[:, 0] += start
        return out


class Square(Waypoints):
    """Square of side ``side`` about (x, y), corners visited counter-clockwise in ``period``."""

    name = "square"

    def __init__(self, x: float, y: float, side: float, period: float):
        _positive("side", side)
        _positive("period", period)
        h = side / 2
        super().__init__([(x + h, y - h), (x + h, y + h), (x - h, y + h), (x - h, y - h)], period / 4)


class Transition(Trajectory):
    """Blend from ``old`` to ``new`` with a smooth step of ``duration``, then ``new``.

    Both keep running on their own clocks (``old`` from ``old_offset``), so the blend
    (1 - s) old + s new has every derivative continuous (Leibniz rule).
    """

    def __init__(self, old: Trajectory, old_offset: float, new: Trajectory, duration: float):
        _positive("transition time", duration)
        self.old, self.old_offset, self.new = old, old_offset, new
        self.blend_time = duration
        self.name = new.name

    @property
    def duration(self):
        return self.blend_time + self.new.duration

    def finest(self):
        return min(self.blend_time, self.old.finest(), self.new.finest())

    def check_times(self, start=0.0, span=None):
        """During the blend: its smooth step's times and those of ``old`` and ``new`` (each as
        fine as its own features, so a short blend still inside ``old`` is found); then ``new``'s."""
        span = self.duration if span is None else span
        end, parts = start + span, []
        if start < self.blend_time:
            stop = min(end, self.blend_time)
            step = min(CHECK_STEP, self.blend_time / CHECKS_PER_FEATURE)
            parts += [
                np.linspace(start, stop, math.ceil((stop - start) / step) + 1),
                self.old.check_times(self.old_offset + start, stop - start) - self.old_offset,
                self.new.check_times(start, stop - start),
            ]
        if end > self.blend_time:
            begin = max(start, self.blend_time)
            parts.append(self.new.check_times(begin, end - begin))
        return np.unique(np.concatenate(parts))

    def _sample(self, t):
        new = self.new.sample(t)
        blending = t < self.blend_time
        if not np.any(blending):
            return new
        old = self.old.sample(self.old_offset + t)
        s = _step(t, self.blend_time)  # (DERIVATIVES, M)
        diff = new - old
        out = old.copy()
        for n in range(DERIVATIVES):
            for k in range(n + 1):
                out[:, n] += math.comb(n, k) * s[k][:, None] * diff[:, n - k]
        return np.where(blending[:, None, None], out, new)


@dataclass(frozen=True)
class FeasibilityLimits:
    half_width: float  # [m] largest |x| the ball centre may reach (plate edge minus margin)
    half_length: float  # [m] largest |y|
    max_angle: float  # [rad] largest plate angle the muscles can give
    max_pressure_difference: float  # [Pa] largest |dp| the supply can give
    max_voltage: float  # [V] largest feedforward voltage off neutral (headroom left for feedback)


def check_feasible(trajectory: Trajectory, feedforward: Feedforward, limits: FeasibilityLimits) -> None:
    """ValueError naming the first limit the trajectory breaks, sampled at its
    :meth:`~Trajectory.check_times` (every 5 ms, and 200 times per shortest feature)."""
    samples = trajectory.sample(trajectory.check_times())
    if not np.all(np.isfinite(samples)):
        raise ValueError(f"{trajectory.name}: non-finite set-point")
    position = samples[:, 0]
    for axis, half in ((0, limits.half_width), (1, limits.half_length)):
        worst = np.abs(position[:, axis]).max()
        if worst > half:
            raise ValueError(
                f"{trajectory.name} leaves the plate: |{'xy'[axis]}| reaches {worst:.3f} m, allowed {half:.3f} m"
            )
    states = np.einsum("kij,mkj->mi", feedforward.state_gain, samples)
    inputs = np.einsum("kij,mkj->mi", feedforward.input_gain, samples)
    for label, values, limit, unit in (
        ("plate angle", states[:, [4, 6]], limits.max_angle, "rad"),
        ("pressure difference", states[:, [8, 9]], limits.max_pressure_difference, "Pa"),
        ("valve voltage off neutral", inputs, limits.max_voltage, "V"),
    ):
        worst = np.abs(values).max()
        if worst > limit:
            raise ValueError(
                f"{trajectory.name} needs more than the valves can give: {label} {worst:.4g} {unit}, "
                f"allowed {limit:.4g} {unit}"
            )
