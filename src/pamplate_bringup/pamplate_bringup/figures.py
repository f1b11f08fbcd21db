"""Figures of an experiment (matplotlib, Agg backend): each written as PNG and PDF."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import yaml

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first

from pamplate_bringup.analysis import ball_position  # noqa: E402
from pamplate_bringup.experiment_data import STATE_FIELDS, ExperimentData  # noqa: E402

STATE_UNITS = {"x": "m", "x_dot": "m/s", "y": "m", "y_dot": "m/s", "theta_x": "rad", "theta_x_dot": "rad/s",
               "theta_y": "rad", "theta_y_dot": "rad/s", "dp_x": "Pa", "dp_y": "Pa"}


def _events(ax, data: ExperimentData) -> None:
    for event in data.events:
        ax.axvline(event.t, color="0.6", linestyle=":", linewidth=1)


def _save(fig, directory: Path, name: str) -> list[Path]:
    fig.tight_layout()
    paths = [directory / f"{name}.png", directory / f"{name}.pdf"]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths


def _path(ax, data: ExperimentData, plate: tuple[float, float] | None) -> None:
    source, _, xy = ball_position(data)
    ref = data.series["reference"]
    ax.plot(ref["x"] * 1e3, ref["y"] * 1e3, "--", color="tab:red", label="reference")
    ax.plot(xy[:, 0] * 1e3, xy[:, 1] * 1e3, color="tab:blue", linewidth=1, label=f"ball ({source})")
    if len(xy):  # the start marker; a ball that never touched has no path
        ax.plot(xy[0, 0] * 1e3, xy[0, 1] * 1e3, "o", color="tab:blue", markersize=4)
    if plate:
        w, l_ = plate[0] * 500, plate[1] * 500
        ax.plot([-w, w, w, -w, -w], [-l_, -l_, l_, l_, -l_], color="0.3", linewidth=1, label="plate edge")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title("Ball path on the plate")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")


def _positions(axes, data: ExperimentData) -> None:
    source, t, xy = ball_position(data)
    ref = data.series["reference"]
    for ax, column, axis in zip(axes, (0, 1), ("x", "y"), strict=True):
        ax.plot(ref.t, ref[axis] * 1e3, "--", color="tab:red", label=f"{axis} reference")
        ax.plot(t, xy[:, column] * 1e3, color="tab:blue", linewidth=1, label=f"{axis} ({source})")
        _events(ax, data)
        ax.set_ylabel(f"{axis} [mm]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time [s]")


def _velocities(axes, data: ExperimentData) -> None:
    for ax, axis in zip(axes, ("x", "y"), strict=True):
        for kind, style in (("true", "-"), ("estimate", "--")):
            s = data.series.get(kind)
            if s is not None and len(s):
                ax.plot(s.t, s[f"{axis}_dot"] * 1e3, style, linewidth=1, label=f"{axis}_dot ({kind})")
        ref = data.series["reference"]
        ax.plot(ref.t, ref[f"{axis}_dot"] * 1e3, ":", color="tab:red", label=f"{axis}_dot reference")
        _events(ax, data)
        ax.set_ylabel(f"{axis}_dot [mm/s]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time [s]")


def write_figures(data: ExperimentData, directory: Path, plate: tuple[float, float] | None = None,
                  limits: tuple[float, float, float] = (0.0, 5.0, 10.0)) -> list[Path]:
    """Every figure the data allows; returns the files written."""
    directory.mkdir(parents=True, exist_ok=True)
    written = []

    fig = plt.figure(figsize=(13, 7))
    grid = fig.add_gridspec(4, 2, width_ratios=(1, 1.4))
    _path(fig.add_subplot(grid[:, 0]), data, plate)
    _positions([fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])], data)
    _velocities([fig.add_subplot(grid[2, 1]), fig.add_subplot(grid[3, 1])], data)
    written += _save(fig, directory, "overview")

    fig, ax = plt.subplots(figsize=(6, 6))
    _path(ax, data, plate)
    written += _save(fig, directory, "path")

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(10, 6))
    _positions(axes, data)
    written += _save(fig, directory, "position")

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(10, 6))
    _velocities(axes, data)
    written += _save(fig, directory, "velocity")

    valve = data.series.get("valve")
    if valve is not None and len(valve):
        low, neutral, high = limits
        fig, ax = plt.subplots(figsize=(10, 4))
        ax.plot(valve.t, valve["valve_x"], linewidth=1, label="valve x")
        ax.plot(valve.t, valve["valve_y"], linewidth=1, label="valve y")
        ax.axhline(neutral, color="0.3", linestyle="--", linewidth=1, label="neutral")
        for limit in (low, high):
            ax.axhline(limit, color="tab:red", linestyle=":", linewidth=1)
        _events(ax, data)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("valve input [V]")
        ax.set_title("Valve commands (red: limits)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
        written += _save(fig, directory, "valves")

    true, estimate = data.series.get("true"), data.series.get("estimate")
    if true is not None and estimate is not None and len(true) and len(estimate):
        fig, axes = plt.subplots(5, 2, sharex=True, figsize=(12, 11))
        for ax, name in zip(axes.T.ravel(), _state_order(), strict=True):
            ax.plot(true.t, true[name], linewidth=1, label="true")
            ax.plot(estimate.t, estimate[name], "--", linewidth=1, label="estimate")
            ax.set_ylabel(f"{name} [{STATE_UNITS[name]}]")
            ax.grid(True, alpha=0.3)
        axes[0, 0].legend(loc="upper right", fontsize="small")
        for ax in axes[-1]:
            ax.set_xlabel("time [s]")
        fig.suptitle("Estimated against true state")
        written += _save(fig, directory, "estimate")
    return written


def _state_order() -> list[str]:
    """x-axis states in the left column, y-axis states in the right."""
    x = [n for n in STATE_FIELDS if n.startswith(("x", "theta_x", "dp_x"))]
    y = [n for n in STATE_FIELDS if n not in x]
    return x + y


def plate_size_from(config_text: str | None) -> tuple[float, float] | None:
    """(width, length) [m] from the experiment's stored plant.yaml, if it is there."""
    if not config_text:
        return None
    record = yaml.safe_load(config_text) or {}
    for node in (record.get("nodes") or {}).values():
        for path, text in (node.get("params_files") or {}).items():
            if path.endswith("plant.yaml"):
                plant = yaml.safe_load(text)["/**"]["ros__parameters"]["plant"]
                return float(plant["plate_width"]), float(plant["plate_length"])
    return None


def write_overlay(runs: dict[str, ExperimentData], directory: Path) -> list[Path]:
    """The same experiment under several controllers, overlaid: ball x and y against the
    reference, plate angle and valve x over time (``runs``: label -> data)."""
    directory.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(11, 10))
    first = next(iter(runs.values()))
    ref = first.series["reference"]
    for ax, axis in zip(axes[:2], ("x", "y"), strict=True):
        ax.plot(ref.t, ref[axis] * 1e3, "--", color="0.4", label="reference")
        ax.set_ylabel(f"{axis} [mm]")
    for label, data in runs.items():
        _, t, xy = ball_position(data)
        for ax, column in zip(axes[:2], (0, 1), strict=True):
            ax.plot(t, xy[:, column] * 1e3, linewidth=1, label=label)
        true = data.series.get("true")
        if true is not None and len(true):
            axes[2].plot(true.t, true["theta_x"], linewidth=1, label=f"{label} theta_x")
        valve = data.series.get("valve")
        if valve is not None and len(valve):
            axes[3].plot(valve.t, valve["valve_x"], linewidth=1, label=label)
    axes[2].set_ylabel("plate angle [rad]")
    axes[3].set_ylabel("valve x [V]")
    axes[3].set_xlabel("time [s]")
    _events(axes[0], first)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    fig.suptitle(" vs ".join(runs))
    return _save(fig, directory, "overlay")
