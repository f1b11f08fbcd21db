#!/usr/bin/env python3
"""Benchmark: ROS tools joining and leaving the graph during a balancing run (issue 13, item 7).

The graph in real time (simulator, controller, reference at their configured real-time
priority), participants joining with Fast DDS's defaults (``bench/join_and_leave.py``:
echo, param get, service call) a few at a time. Sensor gaps are seen by a SCHED_FIFO
monitor (the receive times of ``touchscreen`` and ``imu``); the simulator reports how
long its thread was blocked inside a publish (not runnable: a lock, not the load).
``--transport default`` runs the nodes with Fast DDS's default transports (shared
memory included: the state before the fix), ``pamplate`` with theirs (UDP only).
Each run is made from a fresh process: Fast DDS keeps the transports of a process's
first participant, and a monitor on shared memory saw 0.67 s gaps of its own.
A sensor gap that the controller's ticks share (both real-time processes stalled at
once) is the machine withholding the CPUs from the real-time threads; one they do not
share lies between the simulator's publish and the monitor (docs/control.md). A gap
in which every CPU's steal time (``/proc/stat``) grew by half the gap or more was the
hypervisor running another guest: this VM had no CPU to run anything on.
Target: 100 joins in 60 s, no sensor gap over 20 ms, no fail-safe.

Run:  source scripts/env.sh && python bench/bench_joins.py [--joins 100 --seconds 60 --repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from joins import run_fresh  # noqa: E402
from ros_processes import isolated_env, next_domain  # noqa: E402

TRANSPORTS = {"default": {"PAMPLATE_DDS_TRANSPORT": "default"}, "pamplate": {}}
#: [s] the target's longest sensor gap
LIMIT = 0.02


def row(transport: str, number: int, run) -> list[str]:
    gaps = np.concatenate([run.gaps("touchscreen"), run.gaps("imu")])
    found, shared, stolen = run.long_gaps(LIMIT)
    load = os.getloadavg()[0]
    return [
        f"{transport} #{number}",
        f"{run.joins} ({run.answered} answered)",
        f"{gaps.max() * 1e3:.1f} ms",
        f"{np.percentile(gaps, 99) * 1e3:.1f} ms",
        f"{found} ({shared}, {stolen})",
        f"{run.publish_blocked_max * 1e3:.1f} ms",
        str(run.failsafes),
        "yes" if run.ball_left else "no",
        f"{load:.1f}",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joins", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=60.0, help="[s] shortest run")
    parser.add_argument("--at-once", type=int, default=2, help="joiners alive at a time")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--transport", choices=[*TRANSPORTS, "both"], default="both")
    args = parser.parse_args()
    chosen = list(TRANSPORTS) if args.transport == "both" else [args.transport]
    header = [
        "nodes' transports",
        "joins",
        "sensor max gap",
        "sensor p99 gap",
        "gaps > 20 ms (shared by the controller's ticks, stolen by the hypervisor)",
        "sim publish blocked max",
        "fail-safes",
        "ball left",
        "load average (1 min)",
    ]
    rows = []
    for number in range(1, args.repeat + 1):
        for transport in chosen:
            env = isolated_env(next_domain(), **TRANSPORTS[transport])
            with tempfile.TemporaryDirectory() as logs:
                run = run_fresh(env, Path(logs), args.joins, args.seconds, at_once=args.at_once, realtime_monitor=True)
            rows.append(row(transport, number, run))
            print(" | ".join(rows[-1]), flush=True)
    load = os.getloadavg()
    print(f"\nload average at the end: {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} CPUs\n")
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    for r in rows:
        print("| " + " | ".join(r) + " |")


if __name__ == "__main__":
    main()
