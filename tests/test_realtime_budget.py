"""A real-time node whose loop cannot keep up gives its priority up (issue 13, item 8):
a SCHED_FIFO process that never sleeps would starve every normal process on its core.
The simulator, slower than real time, catches up a bounded stretch per callback (before,
its callbacks grew without end: SIGINT went unhandled until SIGKILL, the budget was
never checked).
"""

from __future__ import annotations

import os
import time

import pytest
from pamplate_runtime.cpu_budget import CpuBudget
from ros_processes import isolated_env, start, stop, wait_for
from test_realtime_load import STOP_LIMIT, measuring_priority
from test_realtime_priority import granted, policies

GIVEN_UP = "realtime_priority given up"


class _Process:
    """A clock and a CPU-time counter advanced by hand."""

    def __init__(self):
        self.wall = self.cpu = 0.0

    def run(self, seconds: float, share: float) -> None:
        self.wall += seconds
        self.cpu += seconds * share


def _budget(process: _Process) -> CpuBudget:
    return CpuBudget(share=0.8, window=1.0, windows=3, clock=lambda: process.wall, cpu=lambda: process.cpu)


def test_three_busy_windows_in_a_row_are_an_overrun():
    process = _Process()
    budget = _budget(process)
    results = []
    for share in (0.9, 0.95, 0.9):
        process.run(1.0, share)
        results.append(budget.overrun())
    assert results[:2] == [None, None]
    assert results[2] == pytest.approx(0.9)


def test_a_quiet_window_starts_the_count_again_and_short_calls_do_not_count():
    process = _Process()
    budget = _budget(process)
    for share in (0.9, 0.9, 0.4, 0.9, 0.9):
        process.run(1.0, share)
        assert budget.overrun() is None
    process.run(0.5, 1.0)
    assert budget.overrun() is None  # window not over yet
    process.run(0.5, 1.0)
    assert budget.overrun() == 1.0


def test_an_overrunning_real_time_node_falls_back_to_normal_scheduling(tmp_path):
    log = tmp_path / "simulator.log"
    # 20 us RK4 steps: 250 per sample, more work than a core can do in real time.
    process = start(
        "pamplate_sim", "simulator", "--ros-args", "-p", "integration_step:=2e-5", env=isolated_env(), log=log
    )
    try:
        assert wait_for(lambda: "scheduling" in log.read_text() or process.poll() is not None, 120), log.read_text()
        if not granted(50):
            assert "not granted" in log.read_text()
            return
        assert wait_for(lambda: GIVEN_UP in log.read_text() or process.poll() is not None, 60), log.read_text()
        assert policies(process.pid) == {os.SCHED_OTHER}
        assert "slower than real time" in log.read_text()  # each callback catches up a bounded stretch
        with measuring_priority():
            began = time.monotonic()
            code = stop(process)
            took = time.monotonic() - began
        assert code == 0, log.read_text()
        assert took < STOP_LIMIT, f"{took:.2f} s"
    finally:
        stop(process)


def test_a_node_that_keeps_up_keeps_its_priority(tmp_path):
    log = tmp_path / "simulator.log"
    process = start("pamplate_sim", "simulator", env=isolated_env(), log=log)
    try:
        assert wait_for(lambda: "scheduling" in log.read_text() or process.poll() is not None, 120), log.read_text()
        wait_for(lambda: GIVEN_UP in log.read_text(), 8)
        assert GIVEN_UP not in log.read_text()
        if granted(50):
            assert policies(process.pid) == {os.SCHED_FIFO}
    finally:
        assert stop(process) == 0, log.read_text()
