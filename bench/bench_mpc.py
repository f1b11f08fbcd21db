#!/usr/bin/env python3
"""Benchmark of LQR and MPC side by side: settling, limits, tracking, robustness, solve time.

Batch closed loop (pamplate_control.closed_loop: nonlinear plant, sensor noise and
quantization, IMU low-pass and bias, the Kalman estimator): settling from 5, 10 and 15 cm,
overshoot, peak valve voltage and plate angle, circle and figure-eight errors; then the
same law on plants with +-20 % ball mass, valve gain, lever arm and valve time constant
(one at a time) and with 10 ms more command delay. Node: the controller as a process next
to the simulator (real time, 200 Hz), the ball put down 10 cm off centre every 3 s, the
law's solve time per period from controller/status.

Run:  source scripts/env.sh && python bench/bench_mpc.py [--seconds 20] [--skip-ros]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from bench_control import CONFIG, machine_floor, node_timing, stolen_cpu_time, tracking_error, verdict  # noqa: E402
from pamplate_control.closed_loop import run_rig  # noqa: E402
from pamplate_control.config import load_controller_config  # noqa: E402
from pamplate_control.failsafe import MODE_ACTIVE  # noqa: E402
from pamplate_control.trajectories import Circle, Figure8  # noqa: E402
from pamplate_sim.plant import load_plant_params  # noqa: E402
from pamplate_sim.sensors import load_sensor_configs  # noqa: E402

LAWS = ("lqr", "mpc")
STARTS = (0.05, 0.10, 0.15)  # [m] off centre along x
PERTURBED = ("ball_mass", "valve_gain_x", "valve_gain_y", "lever_arm", "valve_time_constant")
SETTLED = 0.005  # [m]
MAX_ANGLE = 0.1  # [rad] limits.max_plate_angle of config/reference.yaml


def settling(run, i=0):
    """(settling time from the run's start, from the first active period) [s]; inf if never.

    The second is the settling time proper, the targets' and docs/control.md's: the time
    from the step (the first command, after the estimator's warm-up with neutral valves;
    the ball is at rest meanwhile) until the ball stays within 5 mm; both laws alike."""
    e = np.hypot(run.states[:, i, 0], run.states[:, i, 2])
    outside = np.nonzero(e > SETTLED)[0]
    if len(outside) and outside[-1] == len(e) - 1:
        return np.inf, np.inf
    end = run.t[outside[-1]] if len(outside) else 0.0
    return end, end - run.t[np.argmax(run.modes[:, i] == MODE_ACTIVE)]


def placement(config, params, touch, imu, seed) -> dict:
    x0 = np.zeros((len(STARTS), 10))
    x0[:, 0] = STARTS
    run = run_rig(params, config, touch, imu, x0, 3.0, seed=seed)
    rows = {}
    for i, start in enumerate(STARTS):
        total, active = settling(run, i)
        rows[f"settle from {start * 100:g} cm: from start / first command [s]"] = f"{total:.3f} / {active:.3f}"
        rows[f"overshoot from {start * 100:g} cm [mm]"] = max(0.0, -run.states[:, i, 0].min()) * 1e3
        rows[f"peak abs(u - 5 V) from {start * 100:g} cm [V]"] = float(np.abs(run.voltages[:, i] - 5.0).max())
        rows[f"peak plate angle from {start * 100:g} cm [rad]"] = float(np.abs(run.states[:, i, [4, 6]]).max())
    rows["valve outside its range"] = bool(((run.voltages < 0.0) | (run.voltages > 10.0)).any())
    rows["ControlLoop.step median / p99 [ms] (3 loops, no ROS)"] = (
        f"{np.median(run.compute_time) * 1e3:.3f} / {np.percentile(run.compute_time, 99) * 1e3:.3f}"
    )
    return rows


def tracking(config, params, touch, imu, seed) -> dict:
    rows = {}
    for name, trajectory in (("circle", Circle(0.0, 0.0, 0.1, 10.0)), ("figure-8", Figure8(0.0, 0.0, 0.1, 0.08, 10.0))):
        start = trajectory.sample(0.0)
        x0 = np.zeros(10)
        x0[[0, 2]], x0[[1, 3]] = start[0], start[1]
        run = run_rig(params, config, touch, imu, x0, 20.0, trajectory, seed=seed)
        e = tracking_error(run)[run.t >= 10.0]
        rows[f"{name} RMS / max error [mm]"] = f"{np.sqrt(np.mean(e**2)) * 1e3:.2f} / {e.max() * 1e3:.2f}"
        rows[f"{name} peak plate angle [rad]"] = float(np.abs(run.states[:, 0, [4, 6]]).max())
    return rows


def robustness(config, params, touch, imu, seed) -> dict:
    plants = [replace(params, **{name: getattr(params, name) * f}) for name in PERTURBED for f in (0.8, 1.2)]
    x0 = np.zeros((len(plants), 10))
    x0[:, 0] = 0.1
    run = run_rig(params, config, touch, imu, x0, 3.0, seed=seed, plant_params=plants)
    times = [settling(run, i)[1] for i in range(len(plants))]
    worst = int(np.argmax(times))
    delayed = run_rig(params, config, touch, imu, x0[:1], 3.0, seed=seed, command_delay=0.01)
    return {
        "+-20 % plants: worst settling from 10 cm (first command) [s]": f"{times[worst]:.3f} ({PERTURBED[worst // 2]} "
        f"x{(0.8, 1.2)[worst % 2]})",
        "+-20 % plants: peak plate angle [rad]": float(np.abs(run.states[:, :, [4, 6]]).max()),
        "+-20 % plants: ball lost": int(run.left_plate.sum()),
        "10 ms more command delay: settling from 10 cm (first command) [s]": f"{settling(delayed)[1]:.3f}",
        "10 ms more command delay: peak plate angle [rad]": float(np.abs(delayed.states[:, 0, [4, 6]]).max()),
    }


def solver_timing() -> dict:
    """MpcLaw.command alone (the QP's update and solve, no estimator, no ROS) on its own linear
    model from 5, 10 and 15 cm, 2 s each: less sensitive to the machine's load than the node."""
    from pamplate_control.config import build_law
    from pamplate_control.law import LawInput

    params = load_plant_params(CONFIG / "plant.yaml")
    base = load_controller_config(CONFIG / "controller.yaml")
    law = build_law(params, replace(base, law="mpc", mpc=replace(base.mpc, time_budget=1.0)))
    zero = np.zeros(10)

    def hold(offsets):  # the centre, still
        return np.zeros((len(offsets), 10)), np.zeros((len(offsets), 2))

    times, cpu, iterations = [], [], []
    for start in STARTS:
        law.reset()
        x, u = np.zeros(10), np.zeros(2)
        x[0] = start
        for _ in range(int(2.0 / law.design.period)):
            began = time.thread_time()
            out = law.command(LawInput(x.copy(), zero, np.zeros(2), u.copy(), hold))
            cpu.append(time.thread_time() - began)
            u = np.clip(out.u, -5.0, 5.0)
            x = law.design.ad @ x + law.design.bd @ u
            times.append(out.solve_time)
            iterations.append(out.iterations)
    t, c, it = np.array(times) * 1e3, np.array(cpu) * 1e3, np.array(iterations)
    return {
        "solve wall time median / p99 / max [ms]": f"{np.median(t):.3f} / {np.percentile(t, 99):.3f} / {t.max():.3f}",
        "solve CPU time median / p99 / max [ms]": f"{np.median(c):.3f} / {np.percentile(c, 99):.3f} / {c.max():.3f}",
        "iterations median / p99 / max": f"{np.median(it):.0f} / {np.percentile(it, 99):.0f} / {it.max()}",
        "CPU time per iteration, median [us]": f"{np.median(c / np.maximum(it, 1)) * 1e3:.1f}",
        "periods over 1.5 ms (wall / CPU)": f"{int((t > 1.5).sum())} / {int((c > 1.5).sum())} of {len(t)}",
        "load average (1 min)": f"{os.getloadavg()[0]:.1f}",
    }


def batch(seed: int, laws, with_tracking: bool) -> dict[str, dict]:
    """The batch runs; the solver's time budget lifted (1 s) so that what they show is the law,
    not how loaded the machine is: the node runs below measure the budget's fallbacks."""
    params = load_plant_params(CONFIG / "plant.yaml")
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    base = load_controller_config(CONFIG / "controller.yaml")
    results = {}
    for law in laws:
        config = replace(base, law=law, mpc=replace(base.mpc, time_budget=1.0))
        results[law] = {
            **placement(config, params, touch, imu, seed),
            **(tracking(config, params, touch, imu, seed) if with_tracking else {}),
            **robustness(config, params, touch, imu, seed),
        }
    return results


def table(results: dict[str, dict]) -> None:
    print("| metric | " + " | ".join(results) + " |")
    print("| --- |" + " ---: |" * len(results))
    for key in next(iter(results.values())):
        cells = [f"{r[key]:.3f}" if isinstance(r[key], float) else str(r[key]) for r in results.values()]
        print(f"| {key} | " + " | ".join(cells) + " |")
    print()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="duration of each ROS timing run [s]")
    parser.add_argument("--seed", type=int, default=1, help="sensor-noise seed of the batch runs")
    parser.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "37")))
    parser.add_argument("--skip-ros", action="store_true", help="batch only (no node timing)")
    parser.add_argument("--skip-batch", action="store_true", help="node timing only")
    parser.add_argument("--laws", nargs="+", default=LAWS, choices=LAWS, help="the laws to run")
    parser.add_argument("--skip-tracking", action="store_true", help="batch: no circle and figure-eight runs")
    args = parser.parse_args()
    targets = []
    if not args.skip_batch:
        results = batch(args.seed, args.laws, not args.skip_tracking)
        print("## Batch closed loop: nonlinear plant, sensor models, Kalman estimator\n")
        table(results)
    if not args.skip_batch and set(LAWS) <= set(results) and not args.skip_tracking:
        mpc, lqr = results["mpc"], results["lqr"]
        settle = float(mpc["settle from 10 cm: from start / first command [s]"].split(" / ")[1])
        angle = mpc["peak plate angle from 10 cm [rad]"]
        rms = [float(r["circle RMS / max error [mm]"].split(" / ")[0]) for r in (mpc, lqr)]
        targets += [
            ("MPC settles from 10 cm to 5 mm in <= 0.75 s (from the first command)", f"{settle:.3f} s", settle <= 0.75),
            ("... with the plate within 0.1 rad", f"{angle:.4f} rad", angle <= MAX_ANGLE),
            ("MPC circle RMS no worse than LQR", f"{rms[0]:.2f} vs {rms[1]:.2f} mm", rms[0] <= rms[1]),
            ("valve never outside 0..10 V", "outside" if mpc["valve outside its range"] else "inside",
             not mpc["valve outside its range"]),
        ]
    if "mpc" in args.laws:
        print("## MPC solver alone: linear model, from 5, 10 and 15 cm, 2 s each\n")
        table({"mpc": solver_timing()})
    if not args.skip_ros:
        runs = {}
        for law in args.laws:
            stolen = stolen_cpu_time()
            runs[law] = {**machine_floor(5.0), **node_timing(args.seconds, args.domain, law, place_every=3.0)}
            runs[law]["CPU stolen, whole run [ms/s]"] = (stolen_cpu_time() - stolen) / (args.seconds + 5) * 1e3
        print(f"## Controller node at 200 Hz next to the simulator ({args.seconds:g} s each, ball placed every 3 s)\n")
        table(runs)
        if "mpc" in runs:
            p99 = runs["mpc"]["law solve p99 [ms]"]
            targets.append(("MPC solve p99 <= 1.5 ms in the node", f"{p99:.3f} ms", p99 <= 1.5))
    print("## Targets\n")
    print("| target | measured | verdict |\n| --- | --- | --- |")
    for name, measured, ok in targets:
        print(f"| {name} | {measured} | {verdict(ok)} |")
    print(f"\nload average (1, 5, 15 min) at the end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
