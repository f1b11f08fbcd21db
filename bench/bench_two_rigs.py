#!/usr/bin/env python3
"""Benchmark: two complete rigs on one machine (issue 13, item 8).

Two graphs (simulator, controller, reference) in the namespaces ``/rig1`` and ``/rig2`` of
one domain, from the shipped YAML files, at their default real-time priority. Beside
them this process (normal priority) asks rig 1's reference node, a normally scheduled
node, for a parameter every ``--interval`` seconds and times the answer (target: within
1 s). At the end rig 1's real-time nodes get SIGINT and rig 2's SIGTERM, and the time
each takes to exit is measured (target: within 2 s). Every wait is bounded: a node
that does not stop within 10 s is killed and said.

Run:  source scripts/env.sh && python bench/bench_two_rigs.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from ros_processes import isolated_env, node_in_own_context, start, wait_for  # noqa: E402

RIGS = ("rig1", "rig2")
NODES = (("pamplate_sim", "simulator"), ("pamplate_control", "controller"), ("pamplate_control", "reference"))
REALTIME = ("simulator", "controller")
#: [s] the longest a node may take to stop before it is killed
KILL_AFTER = 10.0


def stop_timed(process, signum: int) -> float:
    """[s] from ``signum`` to the process's exit (inf if it had to be killed)."""
    began = time.monotonic()
    os.killpg(process.pid, signum)
    try:
        process.wait(KILL_AFTER)
    except Exception:  # noqa: BLE001 - subprocess.TimeoutExpired: killed below, said as inf
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        return float("inf")
    return time.monotonic() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="[s] of service calls once both rigs are active")
    parser.add_argument("--interval", type=float, default=0.5, help="[s] between two service calls")
    args = parser.parse_args()
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.executors import SingleThreadedExecutor

    from pamplate_msgs.msg import ControllerStatus

    env = isolated_env()
    domain = int(env["ROS_DOMAIN_ID"])
    processes: dict[tuple[str, str], object] = {}
    modes: dict[str, list[int]] = {rig: [] for rig in RIGS}
    latencies: list[float] = []
    unanswered = 0
    stop_times: dict[tuple[str, str], float] = {}
    with tempfile.TemporaryDirectory() as logs, node_in_own_context(
        lambda context: rclpy.create_node("two_rigs_probe", context=context), domain
    ) as probe:
        try:
            for rig in RIGS:
                for package, name in NODES:
                    log = Path(logs) / f"{rig}-{name}.log"
                    processes[rig, name] = start(package, name, "--ros-args", "-r", f"__ns:=/{rig}", env=env, log=log)
                probe.create_subscription(
                    ControllerStatus, f"/{rig}/controller/status", lambda m, rig=rig: modes[rig].append(m.mode), 10
                )

            executor = SingleThreadedExecutor(context=probe.context)
            executor.add_node(probe)

            def spin(seconds: float) -> None:
                executor.spin_once(timeout_sec=seconds)

            active = wait_for(lambda: all(1 in modes[rig] for rig in RIGS), 180, spin=spin)
            if not active:
                raise SystemExit(f"the controllers did not both become active: {[len(m) for m in modes.values()]}")
            first = {rig: len(modes[rig]) for rig in RIGS}
            client = probe.create_client(GetParameters, "/rig1/reference/get_parameters")
            if not wait_for(client.service_is_ready, 30, spin=spin):
                raise SystemExit("rig 1's reference node offers no get_parameters")
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                began = time.monotonic()
                future = client.call_async(GetParameters.Request(names=["trajectory"]))
                if wait_for(future.done, 5.0, interval=0.001, spin=spin):
                    latencies.append(time.monotonic() - began)
                else:
                    unanswered += 1
                wait_for(lambda: False, max(0.0, began + args.interval - time.monotonic()), spin=spin)
            load = os.getloadavg()
            for rig, signum in zip(RIGS, (signal.SIGINT, signal.SIGTERM), strict=True):
                for name in REALTIME:
                    stop_times[rig, name] = stop_timed(processes[rig, name], signum)
        finally:
            for process in processes.values():
                if process.poll() is None:
                    stop_timed(process, signal.SIGINT)
    failsafes = {
        rig: sum(1 for a, b in zip(modes[rig][first[rig]:], modes[rig][first[rig] + 1:], strict=False) if b == 2 != a)
        for rig in RIGS
    }
    answered = np.asarray(latencies)
    print(f"load average at the end of the calls: {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}, {os.cpu_count()} CPUs")
    print("\n| what | value |\n| --- | --- |")
    print(f"| service calls to rig 1's reference (normal priority) | {len(latencies) + unanswered} "
          f"({unanswered} unanswered within 5 s) |")
    print(f"| answer time median / max | {np.median(answered) * 1e3:.1f} ms / {answered.max() * 1e3:.1f} ms |")
    print(f"| answers later than 1 s | {np.count_nonzero(answered > 1.0)} |")
    for rig in RIGS:
        print(f"| {rig}: fail-safes during the calls | {failsafes[rig]} |")
    for (rig, name), seconds in stop_times.items():
        how = "SIGINT" if rig == RIGS[0] else "SIGTERM"
        print(f"| {rig} {name}: stopped after {how} | {seconds:.2f} s |")


if __name__ == "__main__":
    main()
