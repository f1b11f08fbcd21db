"""Nodes on the control path run SCHED_FIFO at ``realtime_priority`` and hold the CPUs'
wake-up latency at ``cpu_wakeup_latency`` when the system allows it; every node keeps
its start-up objects out of garbage collection.

Root (as on CI) or an RLIMIT_RTPRIO at least as high grants the priority: every thread
of the process is SCHED_FIFO. Root or write access to /dev/cpu_dma_latency grants the
latency request, held while the node runs. Without the right the node says so and runs
normally. Priority 0 means normal scheduling and a negative latency no request; the
simulator's flat-out mode (a loop that never blocks) uses neither.
"""

from __future__ import annotations

import gc
import os
import resource
import struct
from pathlib import Path

import pytest
import yaml
from pamplate_runtime.params_files import node_key
from ros_processes import CONFIG, isolated_env, start, stop, wait_for

PM_QOS = "/dev/cpu_dma_latency"


def configured_priority(executable: str) -> int:
    """``realtime_priority`` of config/<executable>.yaml."""
    values = yaml.safe_load((CONFIG / f"{executable}.yaml").read_text())
    return values[node_key(executable)]["ros__parameters"]["realtime_priority"]


def granted(priority: int) -> bool:
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return os.geteuid() == 0 or soft == resource.RLIM_INFINITY or soft >= priority


def policies(pid: int) -> set[int]:
    return {os.sched_getscheduler(int(tid)) for tid in os.listdir(f"/proc/{pid}/task")}


def pm_qos_holders(pid: int) -> int:
    """How many of the process's open files are PM QoS latency requests."""
    fds = Path(f"/proc/{pid}/fd")
    return sum(1 for fd in fds.iterdir() if os.path.realpath(fd) == PM_QOS)


def wakeup_latency_in_force() -> int:
    """[us] the kernel's current CPU latency limit, the smallest request held."""
    with open(PM_QOS, "rb") as device:
        return struct.unpack("i", device.read(4))[0]


def _started(tmp_path: Path, package: str, executable: str, *args: str):
    log = tmp_path / f"{executable}.log"
    process = start(package, executable, "--ros-args", *args, env=isolated_env(), log=log)
    up = ("closed-loop |z| max", "simulating at")  # logged once the node is built, before spinning
    if not wait_for(lambda: any(s in log.read_text() for s in up) or process.poll() is not None, 60) \
            or process.poll() is not None:
        stop(process)  # not left running (at real-time priority) when the test fails
        pytest.fail(log.read_text())
    return process, log


@pytest.mark.parametrize("package, executable", [("pamplate_control", "controller"), ("pamplate_sim", "simulator")])
def test_the_configured_priority_is_used_when_granted(tmp_path, package, executable):
    priority = configured_priority(executable)
    process, log = _started(tmp_path, package, executable)
    try:
        assert wait_for(lambda: "real-time scheduling" in log.read_text() or "not granted" in log.read_text(), 30)
        if granted(priority):
            assert f"SCHED_FIFO priority {priority}" in log.read_text()
            assert policies(process.pid) == {os.SCHED_FIFO}
            assert os.sched_getparam(process.pid).sched_priority == priority
        else:
            assert "not granted" in log.read_text()
            assert policies(process.pid) == {os.SCHED_OTHER}
        assert "start-up objects kept out of garbage collection" in log.read_text()
    finally:
        assert stop(process) == 0, log.read_text()


FLAT_OUT = "never blocks: normal scheduling, no CPU wake-up latency request"


@pytest.mark.parametrize(
    "package, executable, args, said",
    [
        ("pamplate_control", "controller", ("-p", "realtime_priority:=0"), "normal scheduling (realtime_priority 0)"),
        ("pamplate_sim", "simulator", ("-p", "real_time_factor:=0.0"), FLAT_OUT),  # as fast as possible
    ],
)
def test_normal_scheduling_when_off_or_flat_out(tmp_path, package, executable, args, said):
    process, log = _started(tmp_path, package, executable, *args)
    try:
        assert wait_for(lambda: said in log.read_text(), 30), log.read_text()
        assert policies(process.pid) == {os.SCHED_OTHER}
    finally:
        assert stop(process) == 0, log.read_text()


def test_the_wakeup_latency_request_is_held_while_the_node_runs(tmp_path):
    granted = os.access(PM_QOS, os.W_OK)
    before = wakeup_latency_in_force() if granted else None
    process, log = _started(tmp_path, "pamplate_control", "controller", "-p", "cpu_wakeup_latency:=0.000123")
    try:
        assert wait_for(lambda: "CPU wake-up latency held" in log.read_text() or "not granted (" in log.read_text(), 30)
        if granted:
            assert "CPU wake-up latency held at 123 us" in log.read_text()
            assert pm_qos_holders(process.pid) == 1
            assert wakeup_latency_in_force() == min(before, 123)
        else:
            assert "cpu_wakeup_latency 0.000123 not granted" in log.read_text()
            assert pm_qos_holders(process.pid) == 0
    finally:
        assert stop(process) == 0, log.read_text()
    if granted:
        assert wakeup_latency_in_force() == before  # the request ended with the process


@pytest.mark.parametrize(
    "package, executable, args, said",
    [
        ("pamplate_control", "controller", ("-p", "cpu_wakeup_latency:=-1.0"),
         "no CPU wake-up latency request (cpu_wakeup_latency -1)"),
        ("pamplate_sim", "simulator", ("-p", "real_time_factor:=0.0"), FLAT_OUT),
    ],
)
def test_no_wakeup_latency_request_when_off_or_flat_out(tmp_path, package, executable, args, said):
    process, log = _started(tmp_path, package, executable, *args)
    try:
        assert wait_for(lambda: said in log.read_text(), 30), log.read_text()
        assert pm_qos_holders(process.pid) == 0
    finally:
        assert stop(process) == 0, log.read_text()


@pytest.mark.parametrize("setting", ["realtime_priority:=120", "cpu_wakeup_latency:=5.0"])
def test_an_out_of_range_setting_is_refused_by_name(tmp_path, setting):
    log = tmp_path / "controller.log"
    process = start("pamplate_control", "controller", "--ros-args", "-p", setting, env=isolated_env(), log=log)
    try:
        code = process.wait(timeout=60)
    finally:
        stop(process)
    assert code == 2, log.read_text()
    assert "controller: bad parameter: " in log.read_text(), log.read_text()
    assert setting.split(":=")[0] in log.read_text(), log.read_text()


class _Logger:
    def __init__(self):
        self.lines = []

    def info(self, line):
        self.lines.append(line)

    warning = info


class _LoggingNode:
    """Just what the scheduling helpers use of a node: its logger."""

    def __init__(self):
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


def test_without_the_device_the_node_says_so_and_runs_on(monkeypatch):
    from pamplate_runtime import node_runtime

    monkeypatch.setattr(node_runtime, "PM_QOS_DEVICE", str(Path("/nonexistent") / "cpu_dma_latency"))
    node, ran = _LoggingNode(), False
    with node_runtime.cpu_wakeup_latency(node, 0.0):
        ran = True
    assert ran
    assert node.logger.lines == ["cpu_wakeup_latency 0 not granted (No such file or directory): kernel default"]


def test_start_up_objects_are_kept_out_of_garbage_collection():
    from pamplate_runtime.node_runtime import keep_startup_objects_out_of_gc

    node = _LoggingNode()
    try:
        keep_startup_objects_out_of_gc(node)
        frozen = gc.get_freeze_count()
        assert frozen > 10_000  # this process's modules, classes, functions
        assert len(gc.get_objects()) < frozen / 100  # what a full pass still looks at
        assert node.logger.lines == [f"{frozen} start-up objects kept out of garbage collection"]
    finally:
        gc.unfreeze()
