"""The controller's loop statistics: durations, CPU times and periods between starts."""

import math

import pytest
from pamplate_control.timing import LoopTiming


def test_summary_of_recorded_callbacks():
    timing = LoopTiming(window=100)
    for k in range(100):
        start = k * 0.005 + (0.002 if k == 50 else 0.0)  # one late start
        timing.record(start, start + 0.0003, 0.0002)
    summary = timing.summary()
    assert summary["compute_median"] == pytest.approx(0.0003)
    assert summary["cpu_max"] == pytest.approx(0.0002)
    assert summary["period_median"] == pytest.approx(0.005)
    assert summary["period_max"] == pytest.approx(0.007)  # late start: 7 ms, then 3 ms
    assert min(timing.periods) == pytest.approx(0.003)


def test_window_keeps_the_latest_and_restart_forgets_the_last_start():
    timing = LoopTiming(window=3)
    for k in range(10):
        timing.record(float(k), k + 0.1, 0.05)
    assert list(timing.durations) == pytest.approx([0.1] * 3)
    timing.restart()
    timing.record(100.0, 100.1, 0.05)
    assert max(timing.periods) == pytest.approx(1.0)  # no 91 s "period" across the restart


def test_empty_summary_is_nan():
    assert all(math.isnan(v) for v in LoopTiming().summary().values())
