"""Experiment metrics from arrays (no ROS): settling, overshoot, tracking, effort, rates, faults.

The run is cut into phases at every experiment event (ball placed, pushed, a
parameter changed) and at every change of the reference trajectory. A phase whose
reference stands still is a *hold* (settling time, overshoot, steady-state error);
one whose reference moves is a *track* (RMS and maximum tracking error after a
transient). The ball position is the true state when it was recorded (simulation),
else the touchscreen measurement.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from pamplate_bringup.experiment_data import END_STOP_FIELDS, STATE_FIELDS, ExperimentData

#: Spread [m] of the reference position below which a phase counts as holding still.
HOLD_SPREAD = 1e-4


@dataclass(frozen=True)
class Options:
    settle_band: float = 0.005      # [m] the error must stay within this to count as settled
    steady_window: float = 2.0      # [s] steady-state error: mean over the end of a hold phase
    track_transient: float = 2.0    # [s] tracking error counted from this long after a phase starts
    deviation_window: float = 1.0   # [s] the initial deviation is the largest error this soon after a phase starts
    neutral_voltage: float = 5.0    # [V]


@dataclass(frozen=True)
class Phase:
    start: float
    end: float
    kind: str       # "hold" or "track"
    cause: str      # what started it: "start", an event, or "reference -> circle"
    trajectory: str


def settling_time(t: np.ndarray, error: np.ndarray, band: float) -> float:
    """Time from ``t[0]`` after which ``error`` stays within ``band``; NaN if it never does."""
    outside = np.flatnonzero(np.abs(error) > band)
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == len(t) - 1:
        return math.nan
    return float(t[last + 1] - t[0])


def overshoot(error: np.ndarray) -> tuple[float, float]:
    """(overshoot [m], as a fraction of the initial deviation) of a 2-D error (K, 2).

    The initial deviation is the largest error; the overshoot is how far the error
    afterwards goes past zero along that direction.
    """
    norms = np.linalg.norm(error, axis=1)
    peak = int(np.argmax(norms))
    if norms[peak] == 0:
        return 0.0, 0.0
    direction = error[peak] / norms[peak]
    along = error[peak:] @ direction
    past = max(0.0, float(-along.min()))
    return past, past / float(norms[peak])


def rate_statistics(t: np.ndarray) -> dict[str, float]:
    if len(t) < 2:
        return {"count": int(len(t))}
    period = np.diff(t)
    return {
        "count": int(len(t)),
        "rate_hz": float((len(t) - 1) / (t[-1] - t[0])) if t[-1] > t[0] else math.nan,
        "period_median_ms": float(np.median(period) * 1e3),
        "period_p99_ms": float(np.percentile(period, 99) * 1e3),
        "max_gap_ms": float(period.max() * 1e3),
    }


def ball_position(data: ExperimentData) -> tuple[str, np.ndarray, np.ndarray]:
    """(source topic, t (K,), xy (K, 2)) of the ball: true state if recorded, else touchscreen."""
    if "true" in data.series and len(data.series["true"]):
        s = data.series["true"]
        return "state/true", s.t, np.column_stack([s["x"], s["y"]])
    if "touch" in data.series and len(data.series["touch"]):
        s = data.series["touch"]
        keep = (s["touching"] > 0.5) & np.isfinite(s["x"]) & np.isfinite(s["y"])
        return "touchscreen", s.t[keep], np.column_stack([s["x"][keep], s["y"][keep]])
    raise ValueError("no ball position recorded (neither state/true nor touchscreen)")


def tracking_error(data: ExperimentData) -> tuple[np.ndarray, np.ndarray]:
    """(t, ball - reference (K, 2)) where both exist; the reference is interpolated."""
    _, t, xy = ball_position(data)
    ref = data.series.get("reference")
    if ref is None or len(ref) == 0:
        raise ValueError("no reference recorded")
    inside = (t >= ref.t[0]) & (t <= ref.t[-1])
    t = t[inside]
    reference = np.column_stack([np.interp(t, ref.t, ref["x"]), np.interp(t, ref.t, ref["y"])])
    return t, xy[inside] - reference


def phases(data: ExperimentData, t_end: float) -> list[Phase]:
    ref = data.series["reference"]
    cuts = [(0.0, "start")]
    cuts += [(e.t, e.message if e.message.startswith(e.name) else f"{e.name}: {e.message}") for e in data.events]
    cuts += [(t, f"reference -> {name}") for t, name in data.reference_names[1:]]
    cuts = sorted(c for c in cuts if c[0] < t_end)
    result = []
    for i, (start, cause) in enumerate(cuts):
        end = cuts[i + 1][0] if i + 1 < len(cuts) else t_end
        if end <= start:
            continue
        inside = (ref.t >= start) & (ref.t < end)
        points = np.column_stack([ref["x"][inside], ref["y"][inside]])
        spread = float(np.ptp(points, axis=0).max()) if len(points) else 0.0
        names = [n for t, n in data.reference_names if t <= max(start, ref.t[0])] or [data.reference_names[0][1]]
        result.append(Phase(start, end, "hold" if spread < HOLD_SPREAD else "track", cause, names[-1]))
    return result


def _hold_metrics(t: np.ndarray, error: np.ndarray, phase: Phase, options: Options) -> dict:
    norms = np.linalg.norm(error, axis=1)
    early = t <= phase.start + options.deviation_window
    steady = t >= phase.end - options.steady_window
    past, fraction = overshoot(error)
    settle = settling_time(np.concatenate([[phase.start], t]), np.concatenate([[norms[0]], norms]),
                           options.settle_band)
    return {
        "initial_deviation_m": float(norms[early].max()) if early.any() else float(norms[0]),
        "settling_time_s": settle,
        "settled": not math.isnan(settle),
        "overshoot_m": past,
        "overshoot_percent": 100.0 * fraction,
        "steady_state_error_m": float(norms[steady].mean()),
        "max_error_m": float(norms.max()),
    }


def _track_metrics(t: np.ndarray, error: np.ndarray, phase: Phase, options: Options) -> dict:
    counted = t >= phase.start + options.track_transient
    norms = np.linalg.norm(error[counted], axis=1)
    if norms.size == 0:
        return {"rms_error_m": math.nan, "max_error_m": math.nan, "counted_s": 0.0}
    return {
        "rms_error_m": float(np.sqrt(np.mean(norms**2))),
        "max_error_m": float(norms.max()),
        "counted_s": float(t[counted][-1] - t[counted][0]),
    }


def control_effort(data: ExperimentData, options: Options) -> dict:
    valve = data.series.get("valve")
    if valve is None or len(valve) < 2:
        return {}
    effort = {}
    for axis in ("x", "y"):
        off = valve[f"valve_{axis}"] - options.neutral_voltage
        effort[f"valve_{axis}"] = {
            "rms_from_neutral_V": float(np.sqrt(np.mean(off**2))),
            "max_from_neutral_V": float(np.abs(off).max()),
            "mean_abs_rate_V_per_s": float(np.mean(np.abs(np.diff(off) / np.diff(valve.t)))),
        }
    status = data.series.get("status")
    if status is not None and len(status):
        effort["saturated_fraction"] = {axis: float(status[f"saturated_{axis}"].mean()) for axis in ("x", "y")}
    return effort


def faults(data: ExperimentData) -> dict:
    result: dict = {"controller": {}, "modes": {}, "diagnostics": [], "controller_messages": []}
    status = data.series.get("status")
    if status is not None and len(status) > 1:
        dt = np.diff(status.t, append=status.t[-1] + np.median(np.diff(status.t)))
        bits = status["faults"].astype(np.int64)
        for bit, name in sorted(data.fault_names.items()):
            on = (bits & bit) != 0
            if on.any():
                result["controller"][name] = {"samples": int(on.sum()), "first_s": float(status.t[on][0]),
                                              "duration_s": float(dt[on].sum())}
        modes = status["mode"].astype(int)
        for value, name in sorted(data.mode_names.items()):
            result["modes"][name] = float(dt[modes == value].sum() / dt.sum())
    seen: dict[tuple[str, int, str], dict] = {}
    for note in data.diagnostics:
        if note.level == 0:
            continue
        key = (note.name, note.level, note.message)
        entry = seen.setdefault(key, {"name": note.name, "level": note.level, "message": note.message,
                                      "first_s": note.t, "count": 0})
        entry["count"] += 1
    result["diagnostics"] = list(seen.values())
    messages: dict[str, dict] = {}
    for note in data.status_messages:
        entry = messages.setdefault(note.message, {"message": note.message, "first_s": note.t, "times": 0})
        entry["times"] += 1
    result["controller_messages"] = list(messages.values())
    return result


def estimation_error(data: ExperimentData) -> dict[str, float]:
    """RMS of estimate - true per state, the true state interpolated at the estimate's stamps."""
    true, estimate = data.series.get("true"), data.series.get("estimate")
    if true is None or estimate is None or len(true) < 2 or len(estimate) < 2:
        return {}
    inside = (estimate.t >= true.t[0]) & (estimate.t <= true.t[-1])
    return {name: float(np.sqrt(np.mean((estimate[name][inside] - np.interp(estimate.t[inside], true.t,
                                                                                 true[name])) ** 2)))
            for name in STATE_FIELDS}


def end_stops(data: ExperimentData) -> dict:
    """Per axis, how the plate met its end stops (state/true's flags): separate contacts, time
    (flagged messages times the message period), first contact [s]; {} without state/true."""
    true = data.series.get("true")
    if true is None or len(true) < 2:
        return {}
    period = float(np.median(np.diff(true.t)))
    result = {}
    for axis, name in zip(("x", "y"), END_STOP_FIELDS, strict=True):
        flagged = true[name] > 0.5
        starts = flagged & ~np.concatenate([[False], flagged[:-1]])
        result[axis] = {"contacts": int(starts.sum()), "time_s": float(flagged.sum() * period),
                        "first_s": float(true.t[flagged][0]) if flagged.any() else None}
    return result


def metrics(data: ExperimentData, options: Options = Options()) -> dict:
    source, t_ball, _ = ball_position(data)
    t, error = tracking_error(data)
    # A run whose ball never touched (lost before the start) still gets its report.
    ends = [times[-1] for times in (t_ball, data.series["reference"].t) if len(times)]
    t_end = float(max(ends, default=0.0))
    phase_list = []
    for phase in phases(data, t_end):
        inside = (t >= phase.start) & (t < phase.end)
        entry = asdict(phase)
        entry["start_s"], entry["end_s"] = entry.pop("start"), entry.pop("end")
        if inside.sum() >= 2:
            compute = _hold_metrics if phase.kind == "hold" else _track_metrics
            entry.update(compute(t[inside], error[inside], phase, options))
        phase_list.append(entry)
    holds = [p for p in phase_list if p["kind"] == "hold" and "initial_deviation_m" in p]
    tracks = [p for p in phase_list if p["kind"] == "track" and p.get("counted_s", 0) > 0]
    settling = max(holds, key=lambda p: p["initial_deviation_m"]) if holds else {}
    tracking = {}
    if tracks:
        weights = np.array([p["counted_s"] for p in tracks])
        rms = np.array([p["rms_error_m"] for p in tracks])
        tracking = {"rms_error_m": float(np.sqrt(np.sum(weights * rms**2) / weights.sum())),
                    "max_error_m": float(max(p["max_error_m"] for p in tracks)),
                    "counted_s": float(weights.sum())}
    return {
        "position_source": source,
        "duration_s": t_end,
        "options": asdict(options),
        "settling": {k: settling[k] for k in ("start_s", "cause", "initial_deviation_m", "settling_time_s",
                                              "settled", "overshoot_m", "overshoot_percent",
                                              "steady_state_error_m")} if settling else {},
        "tracking": tracking,
        "control_effort": control_effort(data, options),
        "rates": {topic: rate_statistics(times) for topic, times in sorted(data.receive_times.items())},
        "faults": faults(data),
        "estimation_rms_error": estimation_error(data),
        "end_stops": end_stops(data),
        "plant": data.plant,
        "events": [{"t_s": e.t, "kind": e.name, "what": e.message} for e in data.events],
        "phases": phase_list,
    }
