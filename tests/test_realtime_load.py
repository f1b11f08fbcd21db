"""Real-time priority that cannot wedge the machine (issue 13, item 8): with CPU-bound
processes on every core, the SCHED_FIFO nodes (simulator, controller) stop within 2 s
of SIGINT or SIGTERM, and a normally scheduled node beside them (the reference)
answers a service call within 1 s.

The test measures from a SCHED_FIFO priority above the nodes' (when the system grants
it, as it does the nodes' own), so that its clock is not starved by the load it makes.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from ros_processes import isolated_env, node_in_own_context, start, stop, wait_for

STOP_LIMIT = 2.0  # [s]
ANSWER_LIMIT = 1.0  # [s]
MEASURING_PRIORITY = 60  # above the nodes' 50
GRAPH = (("pamplate_sim", "simulator"), ("pamplate_control", "controller"), ("pamplate_control", "reference"))


@contextlib.contextmanager
def cpu_bound_load():
    """Two busy processes per CPU, normally scheduled."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(2 * os.cpu_count())]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


@contextlib.contextmanager
def measuring_priority():
    """This process's threads SCHED_FIFO above the nodes while the block runs (if granted);
    threads started meanwhile (a client's DDS threads) inherit it."""
    threads = [int(t) for t in os.listdir("/proc/self/task")]
    with contextlib.suppress(PermissionError):
        for thread in threads:
            os.sched_setscheduler(thread, os.SCHED_FIFO, os.sched_param(MEASURING_PRIORITY))
    try:
        yield
    finally:
        for thread in threads:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.sched_setscheduler(thread, os.SCHED_OTHER, os.sched_param(0))


@pytest.fixture
def graph_under_load(tmp_path):
    env = isolated_env()
    logs = {exe: tmp_path / f"{exe}.log" for _, exe in GRAPH}
    processes = {exe: start(pkg, exe, env=env, log=logs[exe]) for pkg, exe in GRAPH}
    try:
        for exe, log in logs.items():  # built and spinning (the priority is set after the build)
            said = "scheduling" if exe != "reference" else "DDS transports"
            assert wait_for(lambda log=log, said=said: said in log.read_text(), 120), log.read_text()
        time.sleep(2.0)  # the participants have met
        with cpu_bound_load():
            time.sleep(2.0)
            yield env, processes, logs
    finally:
        for process in processes.values():
            stop(process)


def _exit_time(process: subprocess.Popen, limit: float) -> float:
    began = time.monotonic()
    while process.poll() is None and time.monotonic() - began < 5 * limit:
        time.sleep(0.005)
    return time.monotonic() - began


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_real_time_nodes_stop_within_2_s_under_full_load(graph_under_load, signum):
    _, processes, logs = graph_under_load
    with measuring_priority():
        for exe in ("controller", "simulator"):
            process = processes[exe]
            os.killpg(process.pid, signum)
            took = _exit_time(process, STOP_LIMIT)
            assert process.returncode == 0, logs[exe].read_text()
            assert took < STOP_LIMIT, f"{exe} took {took:.2f} s to stop"


def test_a_normal_node_beside_them_answers_a_service_call_within_1_s(graph_under_load):
    env, _, _ = graph_under_load
    make = lambda context: rclpy.create_node("realtime_load_client", context=context)  # noqa: E731
    with measuring_priority(), node_in_own_context(make, int(env["ROS_DOMAIN_ID"])) as node:
        client = node.create_client(GetParameters, "reference/get_parameters")
        assert client.wait_for_service(timeout_sec=30)
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        took = []
        for _ in range(3):
            began = time.monotonic()
            future = client.call_async(GetParameters.Request(names=["rate"]))
            executor.spin_until_future_complete(future, timeout_sec=10 * ANSWER_LIMIT)
            took.append(time.monotonic() - began)
            assert future.done()
        assert max(took) < ANSWER_LIMIT, [f"{t:.2f} s" for t in took]
