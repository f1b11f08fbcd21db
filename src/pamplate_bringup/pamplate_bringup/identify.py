"""``identify``: the plant's parameters from bags of identification experiments (no ROS).

    identify runs/<time>-identify_ball/bag [more bags] --out runs/identified

Each bag is fitted on its own (pamplate_control.identification; docs/identification.md),
the estimates of several bags are combined by their variances, and DIR gets:

* ``plant.yaml``: a parameters overlay (``/**``, the keys of config/plant.yaml) with the
  identified valve gain and time constant on top of ``--plant``; every estimate and its
  standard deviation as comments. Pass it after config/plant.yaml:
  ``--ros-args --params-file config/plant.yaml --params-file DIR/plant.yaml``.
* ``controller.yaml``: ``/**/controller`` with the identified ``delay.command`` and, with
  ``--dead-band`` / ``--hysteresis`` (the plate fit then models the valve's dead band / the
  muscles' Bouc-Wen hysteresis; several times slower), the ``valve.*`` compensation of what
  was identified.
* ``identified.yaml``: every estimate per axis, with its standard deviation and unit.
* ``identification.md`` and the fit figures (``fit-<bag>-<axis>.png``): measured against
  predicted, and the residuals.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pamplate_control.identification import (
    AXES,
    LINEAR,
    UNITS,
    AxisIdentification,
    Estimate,
    Overlay,
    Recording,
    ValveModel,
    combine,
    identify,
    plant_overlay,
)
from pamplate_sim.plant import SPRINGS, VALVE_GAINS, PlantParams, load_plant_params
from pamplate_sim.sensors import ImuConfig, load_sensor_configs

from pamplate_bringup.experiment_data import ExperimentData


def recording(data: ExperimentData) -> Recording:
    """The identification's samples from a recorded experiment (touchscreen optional)."""
    missing = [k for k in ("valve", "imu") if k not in data.series]
    if missing:
        raise ValueError(f"the bag has no {' and no '.join(missing)} series: nothing to identify")
    valve, imu = data.series["valve"], data.series["imu"]
    touch = data.series.get("touch")
    gyro = np.column_stack([imu["gyro_x"], imu["gyro_y"], imu["gyro_z"]])
    accel = np.column_stack([imu["accel_x"], imu["accel_y"], imu["accel_z"]])
    if touch is None:
        return Recording(valve.t, valve.values, imu.t, gyro, accel)
    touching = (touch["touching"] > 0.5) & np.isfinite(touch["x"]) & np.isfinite(touch["y"])
    xy = np.nan_to_num(np.column_stack([touch["x"], touch["y"]]))
    return Recording(valve.t, valve.values, imu.t, gyro, accel, touch.t, xy, touching)


def installed_config(name: str) -> Path:
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("pamplate_bringup")) / "config" / name


def installed_imu() -> ImuConfig:
    """The IMU of the installed simulator.yaml (the driver configures the MPU6050 alike)."""
    return load_sensor_configs(installed_config("simulator.yaml"))[1]


def _comment(name: str, estimate: Estimate) -> str:
    return f"{name} = {estimate.value:.6g} +- {estimate.std:.2g} {UNITS.get(name, '')}"


def overlay_text(overlay: Overlay, base: PlantParams, estimates: dict[str, dict[str, Estimate]],
                 sources: list[str]) -> str:
    lines = [
        "# Identified by `pamplate_bringup identify` (docs/identification.md) from:",
        *(f"#   {s}" for s in sources),
        "# An overlay: pass it after config/plant.yaml. The other plant parameters are the base's.",
        *(f"# {name} = {k.value:.6g} +- {k.std:.2g} Pa/V (axis {axis}'s loop gain on the base's inertia and "
          f"torque gain: {k.value / base_gain:.4f} of the base's, which also holds their error)"
          for name, axis, k, base_gain in zip(VALVE_GAINS, "xy", overlay.valve_gains, base.valve_gains, strict=True)),
        f"# valve_time_constant = {overlay.valve_time_constant.value:.6g} +- {overlay.valve_time_constant.std:.2g} s",
        *(f"# muscle_stiffness_{axis} = {k.value:.6g} +- {k.std:.2g} N m/rad (from axis {axis}'s tilt_gain on the "
          "base's inertia; written as 0 if below)" for axis, k in zip("xy", overlay.muscle_stiffness, strict=True)),
        "# Estimates plant.yaml has no key for (identified.yaml has them all):",
    ]
    for axis, values in estimates.items():
        lines += [f"#   {axis}: {_comment(name, e)}" for name, e in values.items()]
    body = {"/**": {"ros__parameters": {"plant": {
        **{name: float(getattr(overlay.params, name)) for name in VALVE_GAINS},
        "valve_time_constant": float(overlay.valve_time_constant.value),
        **{name: float(getattr(overlay.params, name)) for name in SPRINGS},
    }}}}
    return "\n".join(lines) + "\n" + yaml.safe_dump(body, sort_keys=False)


def controller_text(overlay: Overlay) -> str:
    delay = max(0.0, overlay.command_delay.value)
    parameters = {"delay": {"command": round(delay, 5)}}
    lines = [f"# Identified command delay {overlay.command_delay.value * 1e3:.2f} +- "
             f"{overlay.command_delay.std * 1e3:.2f} ms (docs/identification.md)"]
    if overlay.valve:
        parameters["valve"] = {name: [round(float(e.value), 6) for e in pair] for name, pair in overlay.valve.items()}
        lines += [f"# valve.{_comment(name, e)} ({axis})" for name, pair in overlay.valve.items()
                  for axis, e in zip(AXES, pair, strict=True)]
        lines.append("# (a hysteresis not positive by twice its std, or not below its width, is written as 0: "
                     "docs/identification.md)")
    body = {"/**/controller": {"ros__parameters": parameters}}
    return "\n".join(lines) + "\n" + yaml.safe_dump(body)


def _figure(result: AxisIdentification, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fits = [(f, label) for f, label in ((result.plate_fit, "plate rate"), (result.ball_fit, "ball position"))
            if f is not None]
    fig, axes = plt.subplots(2, len(fits), figsize=(6 * len(fits), 5), squeeze=False, sharex="col")
    for column, (fit, label) in enumerate(fits):
        top, bottom = axes[0, column], axes[1, column]
        top.plot(fit.t, fit.measured, linewidth=0.8, label="measured")
        top.plot(fit.t, fit.predicted, linewidth=0.8, label="predicted")
        top.set_ylabel(f"{label} [{fit.unit}]")
        top.set_title(f"axis {result.axis}: {label}, residual RMS {fit.rms:.3g} {fit.unit}")
        top.legend(loc="upper right")
        bottom.plot(fit.t, fit.residual, linewidth=0.8, color="tab:red")
        bottom.set_ylabel(f"residual [{fit.unit}]")
        bottom.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@dataclass(frozen=True)
class Written:
    plant: Path
    controller: Path
    identified: Path
    markdown: Path
    overlay: Overlay
    estimates: dict[str, dict[str, Estimate]]


def write_identification(bags: list[Path], out: Path, base: PlantParams, cutoff: float,
                         window: float = 1.0, valve_model: ValveModel = LINEAR,
                         gyro_range: float = math.inf) -> Written:
    from pamplate_bringup.bag_reader import read_bag

    out.mkdir(parents=True, exist_ok=True)
    results, rows, warnings = [], [], []
    for i, bag in enumerate(bags):
        data, _ = read_bag(bag)
        result = identify(recording(data), neutral=base.valve_neutral_voltage, gravity=base.gravity,
                          gyro_cutoff=cutoff, window=window, valve_model=valve_model, gyro_range=gyro_range)
        results.append(result)
        for axis, r in result.items():
            figure = out / f"fit-{i}-{axis}.png"
            _figure(r, figure)
            rows.append(f"| {bag} | {axis} | {r.plate_fit.rms:.3g} rad/s | "
                        f"{'-' if r.ball_fit is None else f'{r.ball_fit.rms * 1e3:.3g} mm'} | ![]({figure.name}) |")
            warnings += list(r.warnings)
    estimates = combine(results)
    overlay = plant_overlay(estimates, base)
    written = Written(out / "plant.yaml", out / "controller.yaml", out / "identified.yaml",
                      out / "identification.md", overlay, estimates)
    written.plant.write_text(overlay_text(overlay, base, estimates, [str(b) for b in bags]))
    written.controller.write_text(controller_text(overlay))
    written.identified.write_text(yaml.safe_dump({
        axis: {name: {"value": e.value, "std": e.std, "unit": UNITS[name]} for name, e in values.items()}
        for axis, values in estimates.items()}, sort_keys=False))
    table = ["| quantity | unit | x | y |", "| --- | --- | --- | --- |"]
    for name in UNITS:
        if all(name in estimates[a] for a in AXES):
            x, y = (estimates[a][name] for a in AXES)
            table.append(f"| {name} | {UNITS[name]} | {x.value:.5g} ± {x.std:.2g} | {y.value:.5g} ± {y.std:.2g} |")
    text = "\n".join([
        "# Identification", "",
        *(f"**Warning:** {w}" for w in warnings), "",
        "## Estimates (combined over the bags)", "", *table, "",
        f"Overlay (`{written.plant.name}`): valve gains {overlay.valve_gains[0].value:.5g}, "
        f"{overlay.valve_gains[1].value:.5g} Pa/V (base {base.valve_gain_x:.5g}, {base.valve_gain_y:.5g}), "
        f"valve_time_constant {overlay.valve_time_constant.value:.4g} s "
        f"(base {base.valve_time_constant:.4g}); `{written.controller.name}`: delay.command "
        f"{max(0.0, overlay.command_delay.value) * 1e3:.2f} ms"
        + "".join(f", valve.{name} {', '.join(f'{e.value:.4g}' for e in pair)} {'V' if name == 'dead_band' else 'Pa'}"
                  for name, pair in overlay.valve.items()) + ".", "",
        "## Fits (measured against predicted; residuals)", "",
        "| bag | axis | plate residual RMS | ball residual RMS | figure |", "| --- | --- | --- | --- | --- |",
        *rows, ""])
    written.markdown.write_text(text)
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="identify", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", type=Path, nargs="+", help="bag directories of identification experiments")
    p.add_argument("--out", type=Path, help="output directory (default: <first bag>/../identified)")
    p.add_argument("--plant", type=Path, help="plant.yaml to start from (default: the installed config/plant.yaml)")
    p.add_argument("--gyro-cutoff", type=float,
                   help="[Hz] the IMU's low-pass (default: imu.lowpass_cutoff of the installed simulator.yaml)")
    p.add_argument("--gyro-range", type=float,
                   help="[rad/s] the gyro's full scale, where it clips (default: that of imu.gyro_lsb_per_dps of the "
                   "installed simulator.yaml)")
    p.add_argument("--window", type=float, default=1.0, help="[s] fit window (each with its own initial state)")
    p.add_argument("--dead-band", action="store_true", help="fit the valve's dead band too (controller.yaml valve.*)")
    p.add_argument("--hysteresis", action="store_true",
                   help="fit the muscles' hysteresis too (Bouc-Wen; controller.yaml valve.*)")
    args = p.parse_args(argv)
    base = load_plant_params(args.plant or installed_config("plant.yaml"))
    if args.gyro_cutoff is None or args.gyro_range is None:
        imu = installed_imu()
        args.gyro_cutoff = imu.lowpass_cutoff if args.gyro_cutoff is None else args.gyro_cutoff
        args.gyro_range = imu.gyro_full_scale if args.gyro_range is None else args.gyro_range
    out = args.out or args.bag[0].resolve().parent.parent / "identified"
    try:
        written = write_identification(args.bag, out, base, args.gyro_cutoff, args.window,
                                       ValveModel(dead_band=args.dead_band, hysteresis=args.hysteresis),
                                       args.gyro_range)
    except ValueError as error:
        print(f"identify: {error}")
        return 1
    print(written.markdown.read_text())
    print(f"overlays: {written.plant} {written.controller}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
