"""An experiment as arrays, built from messages of the pamplate topic contract (no ROS).

:class:`ExperimentBuilder` takes messages one by one, whatever produced them (a bag
deserialized with rosbags, or rclpy messages received live: both have the same
fields), so a bag and a live run give the same arrays. Times are seconds since
``t0`` (ns); data series use their header stamps, rates the receive times.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
from pamplate_sim.randomize import PLANT_STATUS

STATE_FIELDS = ("x", "x_dot", "y", "y_dot", "theta_x", "theta_x_dot", "theta_y", "theta_y_dot", "dp_x", "dp_y")
#: PlateState's end-stop flags (state/true; a bag recorded before they existed reads false).
END_STOP_FIELDS = ("at_end_stop_x", "at_end_stop_y")


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass
class Series:
    """Samples at times ``t`` [s]; ``values`` (K, n) with named columns."""

    t: np.ndarray
    values: np.ndarray
    columns: tuple[str, ...]

    def __getitem__(self, column: str) -> np.ndarray:
        return self.values[:, self.columns.index(column)]

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class Note:
    """A discrete happening: an experiment event, a diagnostic, a status message."""

    t: float
    name: str
    message: str
    level: int = 0


@dataclass
class ExperimentData:
    t0: int                                       # [ns] time origin (the first message received)
    series: dict[str, Series]                     # true, estimate, touch, imu, reference, valve, status
    receive_times: dict[str, np.ndarray]          # topic -> [s] when each message was received
    reference_names: list[tuple[float, str]]      # (t, trajectory) where the trajectory name changes
    events: list[Note] = field(default_factory=list)
    diagnostics: list[Note] = field(default_factory=list)
    status_messages: list[Note] = field(default_factory=list)
    #: ControllerStatus constants as the recorded message type defines them.
    fault_names: dict[int, str] = field(default_factory=dict)
    mode_names: dict[int, str] = field(default_factory=dict)
    #: The simulator's "simulated plant" status: {"name": ..., "values": {key: value}}; None if not recorded.
    plant: dict | None = None


def _constants(msg_type, prefix: str) -> dict[int, str]:
    return {getattr(msg_type, n): n.removeprefix(prefix).lower() for n in dir(msg_type) if n.startswith(prefix)}


_COLUMNS = {
    "true": STATE_FIELDS + END_STOP_FIELDS,
    "estimate": STATE_FIELDS,
    "touch": ("x", "y", "touching"),
    "imu": ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"),
    "reference": ("x", "y", "x_dot", "y_dot", "x_ddot", "y_ddot"),
    "valve": ("valve_x", "valve_y"),
    "status": ("mode", "faults", "saturated_x", "saturated_y"),
}
EVENTS = "experiment/event"
#: The launcher's event when the graph is up: the experiment's t = 0.
START_EVENT = "start"
#: The launcher's event before it stops the nodes: the experiment's end (what follows
#: is shut-down, e.g. the ball rolling off a plate whose controller stopped first).
STOP_EVENT = "stop"
#: Topic name (as recorded, namespace stripped) -> series it feeds.
TOPIC_SERIES = {
    "state/true": "true",
    "state/estimate": "estimate",
    "touchscreen": "touch",
    "imu": "imu",
    "reference": "reference",
    "valve_command": "valve",
    "controller/status": "status",
}


def relative_name(topic: str) -> str:
    """``/rig2/state/true`` -> ``state/true``; absolute topics (``/diagnostics``) stay."""
    if topic == "/diagnostics":
        return topic
    for name in (*TOPIC_SERIES, EVENTS):
        if topic == name or topic.endswith("/" + name):
            return name
    return topic


def _row(kind: str, msg) -> list[float]:
    if kind == "true":
        return [getattr(msg, f) for f in STATE_FIELDS] + [float(getattr(msg, f, False)) for f in END_STOP_FIELDS]
    if kind == "estimate":
        return [getattr(msg, f) for f in STATE_FIELDS]
    if kind == "touch":
        return [msg.x, msg.y, float(msg.touching)]
    if kind == "imu":
        g, a = msg.angular_velocity, msg.linear_acceleration
        return [g.x, g.y, g.z, a.x, a.y, a.z]
    if kind == "reference":
        return [msg.x, msg.y, msg.x_dot, msg.y_dot, msg.x_ddot, msg.y_ddot]
    if kind == "valve":
        return [msg.valve_x, msg.valve_y]
    return [msg.mode, msg.faults, float(msg.saturated_x), float(msg.saturated_y)]


class ExperimentBuilder:
    def __init__(self):
        self._t0: int | None = None
        self._rows: dict[str, list[tuple[int, list[float]]]] = defaultdict(list)
        self._received: dict[str, list[int]] = defaultdict(list)
        self._names: list[tuple[int, str]] = []
        self._events: list[tuple[int, str, str, int]] = []
        self._diagnostics: list[tuple[int, str, str, int]] = []
        self._status: list[tuple[int, str, str, int]] = []
        self._status_type = None
        self._plants: list[tuple[int, dict]] = []

    def add(self, topic: str, msg, received_ns: int) -> None:
        name = relative_name(topic)
        self._t0 = received_ns if self._t0 is None else min(self._t0, received_ns)
        self._received[name].append(received_ns)
        kind = TOPIC_SERIES.get(name)
        if kind is not None:
            stamp = stamp_ns(msg.header.stamp)
            self._rows[kind].append((stamp, _row(kind, msg)))
            if kind == "reference" and (not self._names or self._names[-1][1] != msg.trajectory):
                self._names.append((stamp, msg.trajectory))
            if kind == "status":
                self._status_type = type(msg)
            if kind == "status" and msg.message and (not self._status or self._status[-1][2] != msg.message):
                self._status.append((stamp, msg.controller, msg.message, int(msg.mode)))
        elif name in ("/diagnostics", EVENTS):
            stamp = stamp_ns(msg.header.stamp)
            target = self._events if name == EVENTS else self._diagnostics
            for status in msg.status:
                level = int.from_bytes(status.level, "little") if isinstance(status.level, bytes) else int(status.level)
                target.append((stamp, status.name, status.message, level))
                if name != EVENTS and status.name.endswith(PLANT_STATUS):
                    self._plants.append((stamp, {"name": status.message,
                                                 "values": {kv.key: kv.value for kv in status.values}}))

    def build(self) -> ExperimentData:
        """The arrays, between the launcher's ``start`` (t = 0) and ``stop`` events where
        there are any."""
        if self._t0 is None:
            raise ValueError("no messages")
        starts = [t for t, name, _, _ in self._events if name == START_EVENT]
        t0 = min(starts) if starts else self._t0
        stops = [t for t, name, _, _ in self._events if name == STOP_EVENT and t >= t0]
        t_end = min(stops) if stops else np.iinfo(np.int64).max

        def seconds(ns) -> np.ndarray:
            return (np.asarray(ns, dtype=np.int64) - t0) / 1e9

        def inside(t) -> bool:
            return t0 <= t <= t_end

        series = {}
        for kind, rows in self._rows.items():
            rows = sorted((r for r in rows if inside(r[0])), key=lambda r: r[0])
            if rows:
                series[kind] = Series(seconds([r[0] for r in rows]), np.array([r[1] for r in rows], dtype=float),
                                      _COLUMNS[kind])

        def notes(items) -> list[Note]:
            return [Note(float(seconds(t)), n, m, lv) for t, n, m, lv in sorted(items, key=lambda i: i[0])
                    if inside(t) and n not in (START_EVENT, STOP_EVENT)]

        # The plant of the run: the first named within it, else the last before it.
        plants = sorted(self._plants, key=lambda p: p[0])
        plant = next((p for t, p in plants if inside(t)), None) or next(
            (p for t, p in reversed(plants) if t < t0), None)
        names = [(max(t, t0), n) for i, (t, n) in enumerate(self._names)
                 if t >= t0 or i + 1 == len(self._names) or self._names[i + 1][0] > t0]
        return ExperimentData(
            t0=t0, series=series,
            receive_times={k: np.sort(seconds([t for t in v if inside(t)])) for k, v in self._received.items()},
            reference_names=[(float(seconds(t)), n) for t, n in names],
            events=notes(self._events), diagnostics=notes(self._diagnostics),
            status_messages=notes(self._status),
            fault_names=_constants(self._status_type, "FAULT_") if self._status_type else {},
            mode_names=_constants(self._status_type, "MODE_") if self._status_type else {},
            plant=plant)
