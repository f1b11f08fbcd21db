#!/usr/bin/env python3
"""Which plant effect the controller does not survive: each effect of pamplate_sim.randomize's
REALISTIC ranges alone, at the top of its range, on the nominal plant (one batch run).

    python bench/robustness_effects.py [--design-delay 0.0125] [--design-dead-band 0.1] [--design-hysteresis 1.5e4]
                                       [--design-params config/muscle_spring.yaml]

One plant per effect (the muscle spring is muscle_length and mean_pressure together), all
from 10 cm off centre for 4 s with the controller of config/controller.yaml designed for
``--design-delay`` and that much command delay. Prints a Markdown table: mean and peak
error over the last second, the peak plate angle.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
from bench_robustness import IMU, ROOT, TOUCH, bench_config, design_params, error
from pamplate_control.closed_loop import run_rig
from pamplate_sim.effects import PlantEffects
from pamplate_sim.randomize import REALISTIC

SPRING = ("muscle_length", "mean_pressure")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--design-delay", type=float, default=0.0125, help="[s] command delay, designed for")
    parser.add_argument("--design-dead-band", type=float,
                        help="[V] valve dead band compensated (default: controller.yaml's)")
    parser.add_argument("--design-hysteresis", type=float,
                        help="[Pa] muscle hysteresis compensated (default: controller.yaml's)")
    parser.add_argument("--design-params", type=Path,
                        help="plant.yaml-format overlay (e.g. config/muscle_spring.yaml): the design and the "
                        "nominal plant the effects are added to")
    args = parser.parse_args()
    groups = [(name,) for name in REALISTIC if name not in SPRING] + [SPRING]
    n = len(groups)
    defaults = {f.name: float(f.default) for f in fields(PlantEffects)}
    values = {name: np.full((2, n), defaults[name]) for name in REALISTIC}
    for i, group in enumerate(groups):
        for name in group:
            values[name][:, i] = REALISTIC[name][1]
    config = bench_config(ROOT / "config" / "controller.yaml", args.design_delay, args.design_dead_band,
                          args.design_hysteresis)
    start = np.zeros((n, 10))
    start[:, 0] = 0.1
    began = time.perf_counter()
    run = run_rig(design_params(args.design_params), config, TOUCH, IMU, start, 4.0, seed=1,
                  effects=PlantEffects(**values), command_delay=args.design_delay)
    e, late = error(run), run.t >= 3.0
    print(f"{time.perf_counter() - began:.0f} s wall, load average {os.getloadavg()[0]:.2f}\n")
    print("| effect (top of its range) | left the plate | last second: mean / max error | peak plate angle |")
    print("| --- | --- | --- | --- |")
    for i, group in enumerate(groups):
        level = ", ".join(f"{name} {REALISTIC[name][1]:g}" for name in group)
        print(f"| {level} | {'yes' if run.left_plate[i] else 'no'} | {e[late, i].mean() * 1e3:.2f} / "
              f"{e[late, i].max() * 1e3:.2f} mm | {np.abs(run.states[:, i, [4, 6]]).max():.3f} rad |")


if __name__ == "__main__":
    main()
