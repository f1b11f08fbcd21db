"""A ROS tool joining the graph must not stall the loop (issue 13, item 7).

The cause, measured: Fast DDS's shared-memory transport opens a newcomer's port with a
health check that sleeps 333 ms while the participant's send lock is held, so the
simulator's samples waited for every tool that joined. The nodes now keep their
participants off shared memory (:mod:`pamplate_runtime.dds`).

What the process test asserts is the mechanism, not wall-clock gaps: the simulator
measures how long its thread slept inside a sample's publish (wall time less CPU time
less run-queue wait), which a busy machine does not lengthen but a held DDS lock does.
Sensor gaps and fail-safes over 100 joins are the benchmark's (bench/bench_joins.py).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from joins import run_with_joins
from pamplate_runtime.blocking import BlockedTime
from ros_processes import isolated_env

from pamplate_runtime import dds

PROFILE = Path("/installed/fastdds_loopback.xml")
#: [s] longest a publish may sleep: the fix leaves a few ms of lock contention, the cause 333 ms.
BLOCKED_LIMIT = 0.02


def test_joining_tools_do_not_block_the_simulators_publishing(tmp_path):
    run = run_with_joins(isolated_env(), tmp_path, joins=12, seconds=0.0)
    assert run.answered == run.joins == 12  # tools with Fast DDS's defaults still reach the nodes
    assert run.publish_blocked_max < BLOCKED_LIMIT, f"{run.publish_blocked_max * 1e3:.1f} ms"


@pytest.mark.parametrize(
    "environ, changes",
    [
        ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
         {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT", "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE)}),
        ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}),
        ({}, {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}),  # rcl's default range is SUBNET
    ],
)
def test_fast_dds_is_kept_off_shared_memory(environ, changes):
    assert dds.udp_only(environ, PROFILE)[0] == changes


@pytest.mark.parametrize(
    "environ, said",
    [
        ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PAMPLATE_DDS_TRANSPORT": "default"}, "PAMPLATE_DDS_TRANSPORT"),
        ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, "cyclonedds"),
        ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"}, "/mine.xml"),
        ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_BUILTIN_TRANSPORTS": "SHM"}, "=SHM"),
        ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}, "SYSTEM_DEFAULT"),
        ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}, "OFF"),
    ],
)
def test_the_users_own_dds_choice_is_kept_and_named(environ, said):
    changes, reason = dds.udp_only(environ, PROFILE)
    assert changes == {}
    assert said in reason


def test_blocked_time_counts_sleeping_not_computing_or_waiting_for_a_cpu():
    blocked = BlockedTime()
    blocked.start()
    time.sleep(0.05)
    blocked.stop()
    assert 0.04 < blocked.take_window() < 0.5
    # Computing while CPU-bound processes compete for every CPU: preempted, not blocked.
    rivals = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(2 * os.cpu_count())]
    try:
        time.sleep(0.2)
        blocked.start()
        end = time.thread_time() + 0.2
        while time.thread_time() < end:
            pass
        blocked.stop()
    finally:
        for rival in rivals:
            rival.kill()
            rival.wait()
    assert blocked.take_window() < 0.01
    assert blocked.longest_ever > 0.04
