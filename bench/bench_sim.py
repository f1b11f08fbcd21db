#!/usr/bin/env python3
"""Simulator benchmark: integration cost, batch throughput, the node's rates and speed.

Run from the workspace with the environment set up (``source scripts/env.sh``):

    python bench/bench_sim.py            # everything (about a minute)
    python bench/bench_sim.py --no-node  # the pure-Python parts only

Target (issues 3 and 15): the batch API at N = 1000 simulates at least 1000 plant-seconds
per wall-second, with the design model and with N randomised plants with every effect
of pamplate_sim.effects on. Tables are printed in Markdown.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import control
import numpy as np
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from pamplate_sim.batch import BatchPlant, run_closed_loop  # noqa: E402
from pamplate_sim.plant import STATE_SIZE, derivatives, linear_model, load_plant_params  # noqa: E402
from pamplate_sim.randomize import sample_plants  # noqa: E402

PARAMS = load_plant_params(ROOT / "config" / "plant.yaml")
TARGET_N1000 = 1000.0  # plant-seconds per wall-second


def lqr_law():
    a, b = linear_model(PARAMS)
    gain, _, _ = control.lqr(a, b, np.diag([1e3, 1, 1e3, 1, 10, 0.1, 10, 0.1, 0, 0]), np.eye(2))

    def law(t, states):
        return PARAMS.valve_neutral_voltage - states @ gain.T

    return law


def best_of(runs: int, work) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return min(times)


def single_plant_table() -> None:
    x0 = np.array([0.05, 0.0, -0.03, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    u = np.full(2, PARAMS.valve_neutral_voltage)
    duration = 1.0
    rows = []

    def rk4():
        BatchPlant(PARAMS, x0[None], dt=1e-3).advance(u[None], duration)

    rows.append(("BatchPlant RK4, h = 1 ms (N = 1)", best_of(3, rk4)))
    for method, rtol in (("RK45", 1e-6), ("DOP853", 1e-10)):
        def ivp(method=method, rtol=rtol):
            solve_ivp(lambda t, s: derivatives(s, u, PARAMS), (0, duration), x0, method=method, rtol=rtol,
                      atol=rtol * 1e-3)

        rows.append((f"scipy solve_ivp {method}, rtol {rtol:g}", best_of(3, ivp)))
    print("\n### Single plant: integration cost per simulated second\n")
    print("| integrator | wall ms per simulated s |\n| --- | ---: |")
    for name, seconds in rows:
        print(f"| {name} | {seconds / duration * 1e3:.1f} |")


def accuracy_table() -> None:
    x0 = np.array([0.03, -0.05, -0.02, 0.04, 0.01, -0.05, -0.01, 0.05, 2e3, -1e3])
    u = np.array([4.95, 5.08])
    exact = solve_ivp(lambda t, s: derivatives(s, u, PARAMS), (0, 0.2), x0, method="DOP853", rtol=1e-12,
                      atol=1e-14).y[:, -1]
    print("\n### RK4 accuracy against solve_ivp (DOP853, rtol 1e-12), 0.2 s of open-loop motion\n")
    print("| step | max position error [m] | max angle error [rad] | max dp error [Pa] |")
    print("| ---: | ---: | ---: | ---: |")
    for dt in (5e-3, 2e-3, 1e-3, 5e-4):
        plant = BatchPlant(PARAMS, x0[None], dt=dt)
        plant.advance(u[None], 0.2)
        error = np.abs(plant.state[0] - exact)
        print(f"| {dt * 1e3:g} ms | {error[[0, 2]].max():.2e} | {error[[4, 6]].max():.2e} | {error[8:].max():.2e} |")


def batch_table() -> None:
    law = lqr_law()
    rng = np.random.default_rng(0)
    duration = 2.0
    print("\n### Batch API: closed loop (LQR at 200 Hz, RK4 1 ms), 2 simulated s\n")
    print("| model | N | wall s | plant-seconds per wall-second | cost x design model | target |")
    print("| --- | ---: | ---: | ---: | ---: | --- |")
    design_seconds = {}
    for n, rich in ((1, False), (100, False), (1000, False), (1000, True)):
        x0 = np.zeros((n, STATE_SIZE))
        x0[:, [0, 2]] = rng.uniform(-0.1, 0.1, (n, 2))
        # the richer model: N randomised plants, every effect of pamplate_sim.effects on
        plants = sample_plants(PARAMS, n, seed=0) if rich else None
        params, effects = (plants.params, plants.effects) if rich else (PARAMS, None)
        seconds = best_of(2, lambda x0=x0, p=params, e=effects: run_closed_loop(p, x0, law, duration, 5e-3, effects=e))
        rate = n * duration / seconds
        target = f">= {TARGET_N1000:g}: {'met' if rate >= TARGET_N1000 else 'MISSED'}" if n == 1000 else ""
        model = "randomised, all effects" if rich else "design model"
        if not rich:
            design_seconds[n] = seconds
        print(f"| {model} | {n} | {seconds:.2f} | {rate:,.0f} | {seconds / design_seconds[n]:.2f} | {target} |")
    print(f"\n(load average {os.getloadavg()[0]:.2f} at the end of the table)")


def node_table(seconds: float) -> None:
    print(f"\n### Simulator node ({seconds:g} s wall per mode)\n")
    print("| mode | touchscreen msgs/s | IMU msgs/s | IMU arrival interval median / p99 [ms] | "
          "stamp-to-arrival latency median / p99 [ms] | real-time factor | simulated s per CPU s | CPU use |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for domain, (label, factor) in enumerate((("real time (1.0)", "1.0"), ("as fast as possible (0.0)", "0.0")), 90):
        print(_node_row(label, factor, seconds, domain))
    print("\n(Best-effort subscriptions: in fast mode the probe cannot take every message, so its")
    print("message rates are lower bounds; the real-time factor comes from the IMU stamps. The")
    print("machine's 2 cores are shared: 'simulated s per CPU s' is the speed the simulator would")
    print("have on a core of its own.)")


def _node_row(label: str, factor: str, seconds: float, domain: int) -> str:
    import pamplate_topics as topics
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from ros_processes import isolated_env, start, stop

    process = start("pamplate_sim", "simulator", "--ros-args", "-p", f"real_time_factor:={factor}",
                    env=isolated_env(domain))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("bench_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    touches, imus = [], []

    def on_imu(msg):
        imus.append((time.monotonic(), time.time(), msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9))

    node.create_subscription(topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name, touches.append, topics.SENSOR)
    node.create_subscription(topics.IMU.type, topics.IMU.name, on_imu, topics.SENSOR)
    try:
        deadline = time.monotonic() + 30
        while len(imus) < 20 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        touches.clear()
        imus.clear()
        pid = _python_pid(process.pid)
        cpu0, wall0 = _cpu(pid), time.monotonic()
        while time.monotonic() < wall0 + seconds:
            executor.spin_once(timeout_sec=0.005)
        wall, cpu = time.monotonic() - wall0, _cpu(pid) - cpu0
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        stop(process)
    arrived, arrived_wall, stamps = (np.array(column) for column in zip(*imus, strict=True))
    intervals = np.diff(arrived) * 1e3
    simulated = stamps[-1] - stamps[0]
    if factor == "1.0":  # wall-clock stamps: how late each sample arrives
        latency = (arrived_wall - stamps) * 1e3
        late = f"{np.median(latency):.2f} / {np.percentile(latency, 99):.2f}"
    else:
        late = "(simulated stamps)"
    return (f"| {label} | {len(touches) / wall:.0f} | {len(imus) / wall:.0f} | "
            f"{np.median(intervals):.2f} / {np.percentile(intervals, 99):.2f} | {late} | "
            f"{simulated / wall:.2f} | {simulated / cpu:.2f} | {cpu / wall:.0%} |")


def _python_pid(pid: int) -> int:
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return int(children[0]) if children else pid


def _cpu(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-node", action="store_true", help="skip the simulator-node measurements")
    parser.add_argument("--node-seconds", type=float, default=5.0, help="wall seconds per node mode")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    single_plant_table()
    accuracy_table()
    batch_table()
    if not args.no_node:
        node_table(args.node_seconds)


if __name__ == "__main__":
    main()
