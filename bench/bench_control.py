#!/usr/bin/env python3
"""Benchmark of the LQR controller with its Kalman estimator: accuracy and real-time timing.

Accuracy: the closed loop against the nonlinear batch simulator with the sensor models
(noise, quantization, IMU low-pass and bias, X/Y 1 ms apart) and the estimator in the
loop, without and with transport delays. Timing: the controller node as a real process
next to the simulator node (real time), as its own /diagnostics report them (callback
compute time and the achieved timer period over its last 2000 periods), cross-checked
with the stamps of the valve commands it publishes.

Run:  source scripts/env.sh && python bench/bench_control.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from pamplate_control.closed_loop import run_rig  # noqa: E402
from pamplate_control.config import load_controller_config  # noqa: E402
from pamplate_control.trajectories import Circle, Figure8  # noqa: E402
from pamplate_sim.plant import load_plant_params  # noqa: E402
from pamplate_sim.sensors import load_sensor_configs  # noqa: E402

CONFIG = ROOT / "config"
#: The controller's /diagnostics keys shown: the callback's wall duration, the CPU time
#: it used (the duration less preemption by other processes), the timer period.
REPORTED = {
    "compute median": "compute_median",
    "compute p99": "compute_p99",
    "compute max": "compute_max",
    "compute CPU median": "cpu_median",
    "compute CPU p99": "cpu_p99",
    "compute CPU max": "cpu_max",
    "period median": "period_median",
    "period p99": "period_p99",
    "period max": "period_max",
}
DELAYS = {"no transport delay": (0.0, 0.0), "4 ms sensor + 2 ms command delay": (0.004, 0.002)}


def tracking_error(run):
    return np.hypot(*(run.states[:, 0, [0, 2]] - run.references[:, 0]).T)


def voltage_stats(run, mask):
    off = run.voltages[mask, 0] - 5.0
    return np.abs(off).max(), np.sqrt(np.mean(off**2))


def accuracy(seed: int) -> list[tuple[str, str, dict]]:
    params = load_plant_params(CONFIG / "plant.yaml")
    touch, imu = load_sensor_configs(CONFIG / "simulator.yaml")
    config = load_controller_config(CONFIG / "controller.yaml")
    rows = []
    for label, (sensor_delay, command_delay) in DELAYS.items():
        kw = dict(seed=seed, sensor_delay=sensor_delay, command_delay=command_delay)
        x0 = np.zeros(10)
        x0[0] = 0.1
        run = run_rig(params, config, touch, imu, x0, 5.0, **kw)
        e = tracking_error(run)
        outside = np.nonzero(e > 0.005)[0]
        settling = run.t[outside[-1]] if len(outside) else 0.0
        late = run.t >= 4.0
        peak, rms = voltage_stats(run, slice(None))
        rows.append(
            (
                "settle from 10 cm",
                label,
                {
                    "settling to 5 mm [s]": settling,
                    "overshoot [mm]": max(0.0, -run.states[:, 0, 0].min()) * 1e3,
                    "steady-state error [mm]": np.mean(e[late]) * 1e3,
                    "peak abs(u - 5 V) [V]": peak,
                    "RMS (u - 5 V) [V]": rms,
                    "left plate": bool(run.left_plate[0]),
                    "ControlLoop.step median [ms] (no ROS)": float(np.median(run.compute_time)) * 1e3,
                    "ControlLoop.step p99 [ms] (no ROS)": float(np.percentile(run.compute_time, 99)) * 1e3,
                },
            )
        )
        for name, trajectory in (
            ("circle r=0.1 m, 10 s", Circle(0.0, 0.0, 0.1, 10.0)),
            ("figure-8 0.1x0.08 m, 10 s", Figure8(0.0, 0.0, 0.1, 0.08, 10.0)),
        ):
            start = trajectory.sample(0.0)
            x0 = np.zeros(10)
            x0[[0, 2]], x0[[1, 3]] = start[0], start[1]
            run = run_rig(params, config, touch, imu, x0, 20.0, trajectory, **kw)
            after = run.t >= 10.0
            e = tracking_error(run)[after]
            peak, rms = voltage_stats(run, after)
            rows.append(
                (
                    name,
                    label,
                    {
                        "RMS error [mm]": np.sqrt(np.mean(e**2)) * 1e3,
                        "max error [mm]": e.max() * 1e3,
                        "peak abs(u - 5 V) [V]": peak,
                        "RMS (u - 5 V) [V]": rms,
                        "left plate": bool(run.left_plate[0]),
                    },
                )
            )
    return rows


def machine_floor(seconds: float = 10.0, period: float = 0.005) -> dict:
    """A bare Python loop sleeping to the same 5 ms grid, nothing else running: how late
    this machine wakes a process up, the floor under any timer's period jitter."""
    late, next_wake = [], time.monotonic()
    end = next_wake + seconds
    while next_wake < end:
        next_wake += period
        time.sleep(max(0.0, next_wake - time.monotonic()))
        late.append(time.monotonic() - next_wake)
    late = np.array(late) * 1e3
    return {"wake-up lateness median [ms]": float(np.median(late)),
            "wake-up lateness p99 [ms]": float(np.percentile(late, 99)),
            "wake-up lateness max [ms]": float(late.max())}


def stolen_cpu_time() -> float:
    """[s] CPU time the hypervisor gave to others while this VM wanted it (all CPUs, since boot)."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")


def node_timing(seconds: float, domain: int, law: str = "lqr", place_every: float = 0.0) -> dict:
    """Start simulator and controller (real time), collect the controller's own timing report
    and the law's solve times from controller/status; ``place_every`` [s] > 0 puts the ball
    down 10 cm off centre that often (alternating sides), so that the MPC's limits bind."""
    import pamplate_topics as topics
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from ros_processes import isolated_env, start

    from pamplate_msgs.srv import PlaceBall

    env = isolated_env(domain)
    processes = [
        start("pamplate_sim", "simulator", env=env),
        start("pamplate_control", "controller", "--ros-args", "-p", f"law:={law}", env=env),
    ]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("bench_control_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    report, stamps, solves = {}, [], []

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name == "controller: control loop":
                report.update({kv.key: kv.value for kv in status.values}, message=status.message)

    node.create_subscription(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name, on_diagnostics, topics.DIAGNOSTICS.qos)
    node.create_subscription(
        topics.VALVE_COMMAND.type,
        topics.VALVE_COMMAND.name,
        lambda m: stamps.append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9),
        topics.VALVE_COMMAND.qos,
    )
    node.create_subscription(
        topics.CONTROLLER_STATUS.type,
        topics.CONTROLLER_STATUS.name,
        lambda m: solves.append((m.solve_time, m.fell_back, m.constraint_active)) if m.controller == law else None,
        topics.CONTROLLER_STATUS.qos,
    )
    place = node.create_client(PlaceBall, topics.SIM_PLACE_BALL[0])
    try:
        deadline = time.monotonic() + 180  # the nodes' start-up took 60 s at a load average of 20
        while not stamps and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        stamps.clear()
        solves.clear()
        stolen = stolen_cpu_time()
        end = time.monotonic() + seconds
        next_place, side = time.monotonic(), 1.0
        while time.monotonic() < end:
            if place_every > 0 and time.monotonic() >= next_place:
                place.call_async(PlaceBall.Request(x=0.1 * side, y=0.0))
                next_place, side = next_place + place_every, -side
            executor.spin_once(timeout_sec=0.05)
        stolen = stolen_cpu_time() - stolen
    finally:
        for p in processes:
            os.killpg(p.pid, signal.SIGINT)
        for p in processes:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    periods = np.diff(np.array(stamps)) if len(stamps) > 2 else np.array([np.nan])
    measured = {f"{name} [ms]": float(report.get(f"{key} [ms]", "nan")) for name, key in REPORTED.items()}
    solve = np.array([t for t, _, _ in solves] or [np.nan]) * 1e3
    return {
        **measured,
        "law solve median [ms]": float(np.median(solve)),
        "law solve p99 [ms]": float(np.percentile(solve, 99)),
        "law solve max [ms]": float(solve.max()),
        "law fallbacks / periods": f"{sum(f for _, f, _ in solves)} / {len(solves)}",
        "periods with a limit active": sum(a for _, _, a in solves),
        "stamp period median [ms]": float(np.median(periods) * 1e3),
        "stamp period p99 [ms]": float(np.percentile(periods, 99) * 1e3),
        "commands seen": len(stamps),
        "controller mode at the end": report.get("message", "no report"),
        "load average (1 min)": os.getloadavg()[0],
        "CPU time stolen by the hypervisor [ms/s]": stolen / seconds * 1e3,
    }


def verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="duration of the ROS timing run [s]")
    parser.add_argument("--seed", type=int, default=1, help="sensor-noise seed of the batch runs")
    parser.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "37")))
    parser.add_argument("--skip-ros", action="store_true", help="accuracy only (no node timing)")
    parser.add_argument("--skip-accuracy", action="store_true", help="node timing only")
    parser.add_argument("--repeat", type=int, default=3, help="ROS timing runs (the machine's noise varies)")
    args = parser.parse_args()

    targets = []
    if not args.skip_accuracy:
        rows = accuracy(args.seed)
        print("## Closed loop, nonlinear plant + sensor models + Kalman estimator (batch)\n")
        for scenario, label, values in rows:
            print(f"### {scenario} ({label})")
            print("| metric | value |\n| --- | --- |")
            for k, v in values.items():
                print(f"| {k} | {v:.3f} |" if isinstance(v, float) else f"| {k} | {v} |")
            print()
        worst_settle = max(v["settling to 5 mm [s]"] for s, _, v in rows if s.startswith("settle"))
        worst_circle = max(v["RMS error [mm]"] for s, _, v in rows if s.startswith("circle"))
        targets += [("settling <= 2.0 s from 10 cm", f"{worst_settle:.2f} s (worst)", worst_settle <= 2.0),
                    ("circle RMS <= 5 mm", f"{worst_circle:.2f} mm (worst)", worst_circle <= 5.0)]
    if not args.skip_ros:
        runs = [{**machine_floor(), **node_timing(args.seconds, args.domain)} for _ in range(args.repeat)]
        print(f"## Controller node timing (simulator + controller as processes, {args.seconds:g} s, 200 Hz)\n")
        print("Each run: first 10 s of a bare sleeping loop alone (the machine's floor), then the nodes.\n")
        print("| metric | " + " | ".join(f"run {k + 1}" for k in range(len(runs))) + " |")
        print("| --- |" + " ---: |" * len(runs))
        for key in runs[0]:
            cells = [f"{r[key]:.3f}" if isinstance(r[key], float) else str(r[key]) for r in runs]
            print(f"| {key} | " + " | ".join(cells) + " |")
        print()
        compute = [r["compute p99 [ms]"] for r in runs]
        period = [r["period p99 [ms]"] for r in runs]
        targets += [
            ("callback p99 < 1 ms", ", ".join(f"{c:.3f}" for c in compute) + " ms",
             all(c < 1.0 for c in compute)),
            ("period p99 within 0.5 ms of 5 ms", ", ".join(f"{p:.3f}" for p in period) + " ms",
             all(abs(p - 5.0) <= 0.5 for p in period)),
        ]
    print("## Targets (timing: every run)\n")
    print("| target | measured | verdict |\n| --- | --- | --- |")
    for name, measured, ok in targets:
        print(f"| {name} | {measured} | {verdict(ok)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
