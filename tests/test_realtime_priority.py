"""Nodes on the control path run SCHED_FIFO at ``realtime_priority`` when the system allows it.

Root (as on CI) or an RLIMIT_RTPRIO at least as high grants it: every thread of the
process is SCHED_FIFO. Without the right the node says so and runs normally. 0 means
normal scheduling, as does the simulator's flat-out mode (a loop that never blocks).
"""

from __future__ import annotations

import os
import resource
from pathlib import Path

import pytest
from ros_processes import isolated_env, start, stop, wait_for

PRIORITY = 50  # config/*.yaml


def granted(priority: int) -> bool:
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return os.geteuid() == 0 or soft == resource.RLIM_INFINITY or soft >= priority


def policies(pid: int) -> set[int]:
    return {os.sched_getscheduler(int(tid)) for tid in os.listdir(f"/proc/{pid}/task")}


def _started(tmp_path: Path, package: str, executable: str, *args: str):
    log = tmp_path / f"{executable}.log"
    process = start(package, executable, "--ros-args", *args, env=isolated_env(), log=log)
    up = ("LQR at", "simulating at")  # logged once the node is built, before spinning
    assert wait_for(lambda: any(s in log.read_text() for s in up) or process.poll() is not None, 60)
    assert process.poll() is None, log.read_text()
    return process, log


@pytest.mark.parametrize("package, executable", [("pamplate_control", "controller"), ("pamplate_sim", "simulator")])
def test_the_configured_priority_is_used_when_granted(tmp_path, package, executable):
    process, log = _started(tmp_path, package, executable)
    try:
        assert wait_for(lambda: "real-time scheduling" in log.read_text() or "not granted" in log.read_text(), 30)
        if granted(PRIORITY):
            assert f"SCHED_FIFO priority {PRIORITY}" in log.read_text()
            assert policies(process.pid) == {os.SCHED_FIFO}
            assert os.sched_getparam(process.pid).sched_priority == PRIORITY
        else:
            assert "not granted" in log.read_text()
            assert policies(process.pid) == {os.SCHED_OTHER}
    finally:
        assert stop(process) == 0, log.read_text()


@pytest.mark.parametrize(
    "package, executable, args",
    [
        ("pamplate_control", "controller", ("-p", "realtime_priority:=0")),
        ("pamplate_sim", "simulator", ("-p", "real_time_factor:=0.0")),  # flat out: never blocks
    ],
)
def test_normal_scheduling_when_off_or_flat_out(tmp_path, package, executable, args):
    process, log = _started(tmp_path, package, executable, *args)
    try:
        assert wait_for(lambda: "normal scheduling (realtime_priority 0)" in log.read_text(), 30), log.read_text()
        assert policies(process.pid) == {os.SCHED_OTHER}
    finally:
        assert stop(process) == 0, log.read_text()


def test_an_out_of_range_priority_is_refused_by_name(tmp_path):
    log = tmp_path / "controller.log"
    process = start("pamplate_control", "controller", "--ros-args", "-p", "realtime_priority:=120",
                    env=isolated_env(), log=log)
    try:
        code = process.wait(timeout=60)
    finally:
        stop(process)
    assert code != 0
    assert "realtime_priority" in log.read_text(), log.read_text()
