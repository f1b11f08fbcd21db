"""Identification on randomised plants (issue 15, part 2): recovered against true, and the
controllers designed on each.

    nice -n 10 python bench/bench_identification.py --seeds 1 2 3 4 5 6 --duration 12

For each seed: a plant from pamplate_sim.randomize (every plant.yaml parameter within
+-20 %, level offset within +-1 deg, 5-20 ms command delay) and a gyro bias within
+-0.3 deg/s; the nominal controller with a guessed 10 ms delay and its PRBS excitation
(0.1 V, 20 ms bits) on the batch simulator; the identification of what a bag holds. Then
the settling time from a 10 cm placement (to where the ball ends) and the RMS distance from
the centre over the run for the controller
designed on the true plant (and its delay), on the identified one, and on the nominal one
with the 10 ms guess. The experiments use tests/identification_runs.py (the tests' own).
``--plate``: the plate-only experiment instead (the plants without a ball, the controller
in ``mode: plate``, the same PRBS): no level offset or rolling gain to find.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from identification_runs import (  # noqa: E402
    EXCITATION,
    GUESSED_DELAY,
    IMU,
    NOMINAL,
    controller,
    excited_run,
    random_plant,
    settle_and_rms,
)
from pamplate_control.identification import combine, identify, loop_gains, plant_overlay  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    p.add_argument("--duration", type=float, default=12.0, help="[s] of each identification experiment")
    p.add_argument("--no-closed-loop", dest="closed_loop", action="store_false",
                   help="only the identification table (the settling runs cost most of the time)")
    p.add_argument("--plate", action="store_true", help="the plate-only experiment (no ball, mode: plate)")
    args = p.parse_args()
    print("| seed | axis | G true | G est | err | tau_v true / est [ms] | delay true / est [ms] | "
          "gyro bias true / est [mrad/s] | level true / est [mrad] | rolling gain est (5/7 g = 7.007) | "
          "max plate angle [rad] | warning |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    closed = []
    started = time.perf_counter()
    for seed in args.seeds:
        plant = random_plant(seed)
        recorded = excited_run(plant, args.duration, seed=seed, ball=not args.plate)
        result = identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff)
        gains = loop_gains(plant.params)
        for i, (name, axis) in enumerate(result.items()):
            e = axis.estimates
            bias = plant.gyro_bias[1 if name == "x" else 0]
            level = "-" if args.plate else f"{plant.level_offset[i] * 1e3:.3f} / {e['level_offset'].value * 1e3:.3f}"
            rolling = "-" if args.plate else f"{e['rolling_gain'].value:.3f}"
            angle = abs(recorded.run.states[:, 0, 4 + 2 * i]).max()
            print(f"| {seed} | {name} | {gains[i]:.1f} | {e['loop_gain'].value:.1f} | "
                  f"{(e['loop_gain'].value / gains[i] - 1) * 100:+.2f} % | "
                  f"{plant.params.valve_time_constant * 1e3:.2f} / {e['valve_time_constant'].value * 1e3:.2f} | "
                  f"{plant.command_delay * 1e3:.2f} / {e['delay'].value * 1e3:.2f} | "
                  f"{bias * 1e3:.3f} / {e['gyro_bias'].value * 1e3:.3f} | "
                  f"{level} | {rolling} | {angle:.3f} | {'yes' if axis.warnings else ''} |", flush=True)
        overlay = plant_overlay(combine([result]), NOMINAL)
        off = replace(EXCITATION, amplitude=0.0)
        if args.closed_loop:
            closed.append((seed, settle_and_rms(plant.params, controller(off, plant.command_delay), plant),
                           settle_and_rms(overlay.params, controller(off, overlay.command_delay.value), plant),
                           settle_and_rms(NOMINAL, controller(off, GUESSED_DELAY), plant)))
            print(f"closed loop, seed {seed}: {closed[-1][1:]}", flush=True)
    print()
    print("| seed | designed on the true plant: settling / RMS | on the identified | nominal, 10 ms guess |")
    print("|---|---|---|---|")

    def cell(r):
        return "ball lost" if r[0] else f"{r[1]:.2f} s / {r[2] * 1e3:.1f} mm"

    for seed, true_design, identified, nominal in closed:
        print(f"| {seed} | {cell(true_design)} | {cell(identified)} | {cell(nominal)} |")
    print(f"\n{time.perf_counter() - started:.0f} s wall; load average {open('/proc/loadavg').read().split()[:3]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
