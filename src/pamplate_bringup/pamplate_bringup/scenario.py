"""Experiment scenarios: what runs, for how long, and what happens when (YAML, no ROS).

A scenario (config/experiments.yaml) names the graph mode, the duration, parameter
overrides per node, and timed events relative to the moment the graph is up:

    scenarios:
      demo:
        description: ball placed off centre, stabilized, then the circle
        duration: 30.0
        parameters: {reference: {trajectory: center}}
        events:
          - {at: 0.5, place_ball: {x: 0.08, y: -0.06}}
          - {at: 10.0, set_parameters: {node: reference, parameters: {trajectory: circle}}}
          - {at: 22.0, push: {dvx: 0.2}}
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from pamplate_bringup.graph import MODES

#: Event kind -> the arguments it takes (all optional, default 0) or None for free-form.
EVENT_ARGUMENTS = {
    "place_ball": ("x", "y", "vx", "vy"),
    "push": ("dx", "dy", "dvx", "dvy"),
    "reset": (),
    "set_parameters": None,
}
#: Events that only the simulator can carry out.
SIM_ONLY = {"place_ball", "push", "reset"}


class ScenarioError(ValueError):
    """A scenario file or entry that cannot run, with the path of the bad value."""


@dataclass(frozen=True)
class Event:
    at: float                   # [s] after the graph is up
    kind: str                   # one of EVENT_ARGUMENTS
    arguments: Mapping[str, object]

    def describe(self) -> str:
        args = ", ".join(f"{k}={v}" for k, v in self.arguments.items())
        return f"{self.kind}({args})"


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str = ""
    mode: str = "sim"
    duration: float | None = None   # [s] after the graph is up; None: until Ctrl-C
    parameters: Mapping[str, Mapping[str, object]] = field(default_factory=dict)
    events: tuple[Event, ...] = ()


def _number(value, where: str, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(f"{where}: must be a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise ScenarioError(f"{where}: must be >= {minimum}, got {value!r}")
    return float(value)


def _mapping(value, where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: must be a mapping, got {value!r}")
    return dict(value)


def _event(entry, where: str) -> Event:
    entry = _mapping(entry, where)
    if "at" not in entry:
        raise ScenarioError(f"{where}: missing 'at' (seconds after the graph is up)")
    at = _number(entry.pop("at"), f"{where}.at", minimum=0.0)
    if len(entry) != 1:
        raise ScenarioError(f"{where}: needs exactly one event kind of {sorted(EVENT_ARGUMENTS)}, got {sorted(entry)}")
    kind, arguments = next(iter(entry.items()))
    if kind not in EVENT_ARGUMENTS:
        raise ScenarioError(f"{where}: unknown event {kind!r}; known: {sorted(EVENT_ARGUMENTS)}")
    arguments = _mapping(arguments, f"{where}.{kind}")
    allowed = EVENT_ARGUMENTS[kind]
    if allowed is None:
        node = arguments.get("node")
        if not isinstance(node, str) or not node:
            raise ScenarioError(f"{where}.{kind}.node: must name a node")
        if not _mapping(arguments.get("parameters"), f"{where}.{kind}.parameters"):
            raise ScenarioError(f"{where}.{kind}.parameters: must set at least one parameter")
        if set(arguments) != {"node", "parameters"}:
            raise ScenarioError(f"{where}.{kind}: takes 'node' and 'parameters', got {sorted(arguments)}")
    else:
        extra = sorted(set(arguments) - set(allowed))
        if extra:
            raise ScenarioError(f"{where}.{kind}: unknown argument(s) {extra}; takes {list(allowed)}")
        arguments = {k: _number(arguments.get(k, 0.0), f"{where}.{kind}.{k}") for k in allowed}
    return Event(at, kind, arguments)


def parse_scenario(name: str, entry, defaults: Mapping | None = None) -> Scenario:
    where = f"scenarios.{name}"
    entry = {**_mapping(defaults, "defaults"), **_mapping(entry, where)}
    known = {"description", "mode", "duration", "parameters", "events"}
    unknown = sorted(set(entry) - known)
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    mode = entry.get("mode", "sim")
    if mode not in MODES:
        raise ScenarioError(f"{where}.mode: must be one of {MODES}, got {mode!r}")
    duration = entry.get("duration")
    if duration is not None:
        duration = _number(duration, f"{where}.duration")
        if duration <= 0:
            raise ScenarioError(f"{where}.duration: must be > 0 s, got {duration}")
    parameters = {node: _mapping(values, f"{where}.parameters.{node}")
                  for node, values in _mapping(entry.get("parameters"), f"{where}.parameters").items()}
    raw_events = entry.get("events") or []
    if not isinstance(raw_events, list):
        raise ScenarioError(f"{where}.events: must be a list")
    events = tuple(sorted((_event(e, f"{where}.events[{i}]") for i, e in enumerate(raw_events)),
                          key=lambda e: e.at))
    if mode == "hardware":
        sim_only = [e.kind for e in events if e.kind in SIM_ONLY]
        if sim_only:
            raise ScenarioError(f"{where}: {sim_only} need the simulator, the scenario runs on the hardware")
    if duration is not None and events and events[-1].at >= duration:
        raise ScenarioError(f"{where}: event at {events[-1].at} s is not before the end ({duration} s)")
    return Scenario(name, str(entry.get("description", "")), mode, duration, parameters, events)


def load_scenarios(path: Path) -> dict[str, Scenario]:
    """Every scenario of an experiments file, in file order."""
    try:
        document = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as error:
        raise ScenarioError(f"{path}: not valid YAML: {error}") from None
    document = _mapping(document, str(path))
    scenarios = _mapping(document.get("scenarios"), f"{path}: scenarios")
    if not scenarios:
        raise ScenarioError(f"{path}: no scenarios")
    defaults = document.get("defaults")
    try:
        return {str(name): parse_scenario(str(name), entry, defaults) for name, entry in scenarios.items()}
    except ScenarioError as error:
        raise ScenarioError(f"{path}: {error}") from None
