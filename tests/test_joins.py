"""A ROS tool joining the graph must not stall the loop (issue 13, item 7).

The cause, measured: Fast DDS's shared-memory transport opens a newcomer's port with a
health check that sleeps 333 ms while the participant's send lock is held, so the
simulator's samples waited for every tool that joined. The nodes now keep their
participants off shared memory (:mod:`pamplate_runtime.dds`).

What the process test asserts is the mechanism, not wall-clock gaps: the simulator
measures how long its thread slept inside a sample's publish (wall time less CPU time
less run-queue wait), which a busy machine does not lengthen but a held DDS lock does.
Sensor gaps and fail-safes over 100 joins are the benchmark's (bench/bench_joins.py).
The monitor that measures them runs in a fresh process with the nodes' transports: one
on shared memory saw 0.67 s gaps of its own that the controller never saw.
"""

from __future__ import annotations

import contextlib
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from joins import gap_intervals, reap, run_fresh, shared_with_ticks, stolen_during, stolen_per_cpu
from pamplate_runtime.blocking import BlockedTime
from ros_processes import STARTUP, isolated_env

from pamplate_runtime import dds

PROFILE = Path("/installed/fastdds_loopback.xml")
#: [s] longest a publish may sleep: the fix leaves a few ms of lock contention, the cause 333 ms.
BLOCKED_LIMIT = 0.02


#: Tools that join, how many at a time, and the wall time each has to be answered in (its
#: start-up included: a joiner runs at normal priority beside the SCHED_FIFO nodes and took
#: 7-140 s at load 13-18, some over 120 s at load 25). Each of the three kinds twice: with
#: the nodes on Fast DDS's default transports, 3 joiners blocked a publish for 78 ms (load
#: 22), 6 for 333 ms (load 25), 12 for 332 ms.
JOINS, AT_ONCE, ANSWER_TIMEOUT = 6, 3, 240.0


@pytest.mark.timeout(STARTUP + math.ceil(JOINS / AT_ONCE) * ANSWER_TIMEOUT + 60)  # and the nodes' stop
def test_joining_tools_do_not_block_the_simulators_publishing(tmp_path):
    run = run_fresh(isolated_env(), tmp_path, joins=JOINS, seconds=0.0, at_once=AT_ONCE, answer_timeout=ANSWER_TIMEOUT)
    assert run.publish_blocked_max < BLOCKED_LIMIT, f"{run.publish_blocked_max * 1e3:.1f} ms"
    said = "".join(f"{log.name}: {log.read_text()[-500:]}\n" for log in sorted(tmp_path.glob("joiner_*.log")))
    assert run.answered == run.joins == JOINS, said  # tools with Fast DDS's defaults still reach the nodes


@pytest.mark.parametrize(
    "environ, changes",
    [
        (
            {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
            {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT", "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE)},
        ),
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


#: Two monitors in one process: the first on Fast DDS's defaults, the second meant for nodes on UDP.
SECOND_MONITOR = """
import sys
sys.path.insert(0, {tests!r})
from joins import JoinRun, _monitor
from ros_processes import STARTUP, isolated_env
for extra in ({{"PAMPLATE_DDS_TRANSPORT": "default"}}, {{}}):
    env = isolated_env(**extra)
    try:
        context, node = _monitor(JoinRun(), int(env["ROS_DOMAIN_ID"]), env)
    except RuntimeError as error:
        print("refused:", error)
        break
    node.destroy_node()
    context.try_shutdown()
"""


def test_a_monitor_that_would_not_use_the_nodes_transports_is_refused():
    tests = str(Path(__file__).parent)
    done = subprocess.run(
        [sys.executable, "-c", SECOND_MONITOR.format(tests=tests)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert "refused: the monitor is on Fast DDS shared memory, the nodes are not" in done.stdout, done.stdout


def test_sensor_gaps_are_told_apart_by_whether_the_controllers_ticks_share_them():
    arrivals = np.array([0.0, 0.005, 0.010, 0.050, 0.055, 0.100, 0.105])  # gaps 10-50 ms and 55-100 ms
    assert gap_intervals(arrivals, 0.02) == [(0.010, 0.050), (0.055, 0.100)]
    ticks = np.concatenate([np.arange(0.0, 0.015, 0.005), np.arange(0.045, 0.110, 0.005)])  # stopped 10-45 ms
    assert shared_with_ticks(0.010, 0.050, ticks, 0.02)
    assert not shared_with_ticks(0.055, 0.100, ticks, 0.02)


#: A run that never ends on its own, cut short once its simulator is up (as a pytest-timeout would).
CUT_SHORT = """
import os, signal, sys, time
sys.path.insert(0, {tests!r})
from pathlib import Path
from joins import run_fresh
from ros_processes import STARTUP, isolated_env
from test_joins import graph_processes
# Ctrl-C's KeyboardInterrupt even when started as a background job, which inherits SIGINT
# ignored (a stress run of the suite behind "&" hung here for the test's 280 s)
signal.signal(signal.SIGINT, signal.default_int_handler)
env = isolated_env()
print(env["ROS_DOMAIN_ID"], flush=True)
import faulthandler, threading
faulthandler.dump_traceback_later(200)  # every thread's stack, should the run not end (the test gives 280 s)
def cut_short():
    deadline = time.monotonic() + 240
    while not graph_processes(env["ROS_DOMAIN_ID"]) and time.monotonic() < deadline:
        time.sleep(0.5)
    print("nodes up" if graph_processes(env["ROS_DOMAIN_ID"]) else "no nodes", flush=True)
    # SIGINT to this thread, not the main one: the kernel may hand a Ctrl-C to any thread, and
    # the main thread must still end the run (KeyboardInterrupt inside run_fresh's wait).
    signal.pthread_kill(threading.get_ident(), signal.SIGINT)
threading.Thread(target=cut_short, daemon=True).start()
run_fresh(env, Path({logs!r}), joins=10**6, seconds=1e9)
"""


def graph_processes(domain: str) -> list[int]:
    """Pids of the pamplate nodes running on ROS domain ``domain``."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes()
            environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        except OSError:  # gone meanwhile, or not ours to read
            continue
        if b"/lib/pamplate_" in command and f"ROS_DOMAIN_ID={domain}".encode() in environ:
            found.append(int(pid))
    return found


def test_a_run_cut_short_stops_its_nodes(tmp_path):
    tests = str(Path(__file__).parent)
    script = CUT_SHORT.format(tests=tests, logs=str(tmp_path))
    try:
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=280)
        out, err, timed_out = done.stdout, done.stderr, False
    except subprocess.TimeoutExpired as expired:  # killed: its pool worker and the nodes went on (at load 25)
        out, err = (s.decode() if isinstance(s, bytes) else s or "" for s in (expired.stdout, expired.stderr))
        timed_out = True
    left = graph_processes(out.split()[0])
    workers = {parent(pid) for pid in left} - {1, os.getpid()}
    for pid in [*workers, *left]:  # no strays, whatever the outcome: the worker first, it would start joiners
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, 9)
    assert not timed_out and "nodes up" in out and "KeyboardInterrupt" in err, out + err
    assert left == []


def test_a_gap_is_the_hypervisors_only_when_every_cpu_lost_the_time():
    per_tick = 1.0 / os.sysconf("SC_CLK_TCK")
    stat = "cpu  9 0 9 9 9 0 9 7 0 0\ncpu0 1 0 1 1 1 0 1 3 0 0\ncpu1 1 0 1 1 1 0 1 4 0 0\nintr 5\n"
    assert stolen_per_cpu(stat) == pytest.approx((3 * per_tick, 4 * per_tick))
    samples = [(0.00, (0.0, 0.0)), (0.01, (0.0, 0.0)), (0.05, (0.04, 0.01)), (0.06, (0.04, 0.05))]
    assert stolen_during(samples, 0.012, 0.058) == pytest.approx(0.04)  # 0.01 .. 0.06
    assert stolen_during(samples, 0.012, 0.045) == pytest.approx(0.01)  # cpu1 ran on
    assert stolen_during(samples, 0.05, 0.08) == 0.0  # no sample after: not known


def parent(pid: int) -> int:
    """The parent of ``pid``, 1 if it is gone."""
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except OSError:
        return 1


class _EndsBetweenPolls:
    """A joiner still running at its first poll, answered (exit 0) from the second on."""

    def __init__(self) -> None:
        self.polls = 0

    def poll(self) -> int | None:
        self.polls += 1
        return None if self.polls == 1 else 0


def test_a_joiner_that_ends_while_being_polled_is_counted_once():
    joiner = _EndsBetweenPolls()
    answered, running = reap([joiner])
    assert (answered, running) == (0, [joiner])
    assert reap(running) == (1, [])
