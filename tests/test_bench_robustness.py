"""The robustness benchmark asks each controller only for set-points it takes (bench/bench_robustness.py)."""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from pamplate_control.config import build_loop
from pamplate_control.trajectories import Circle

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_robustness as bench  # noqa: E402

CONFIG = bench.bench_config(bench.ROOT / "config" / "controller.yaml", bench.DESIGN_DELAY, None)
#: The shortest plate of the benchmark's 200 (seed 15): too short for the 10 cm circle.
SHORT = replace(bench.PARAMS, plate_length=0.234)


def refused_over_a_lap(params, circle: Circle) -> int:
    """Set-points of one lap, one a period, that a controller designed on ``params`` refuses."""
    loop = build_loop(params, CONFIG)
    for t in np.arange(0.0, circle.period, CONFIG.period):
        loop.reference(t, circle.sample(t))
        loop.step(t)
    return loop.refusals["reference"].total


def test_a_plate_too_short_for_the_circle_gets_the_largest_circle_its_controller_takes():
    [circle] = bench.circles([SHORT], CONFIG)
    assert 0.09 < circle.radius < bench.CIRCLE_RADIUS
    assert refused_over_a_lap(SHORT, Circle(0.0, 0.0, bench.CIRCLE_RADIUS, bench.CIRCLE_PERIOD)) > 0
    assert refused_over_a_lap(SHORT, circle) == 0


def test_the_nominal_plate_gets_the_whole_circle():
    [circle] = bench.circles([bench.PARAMS], [CONFIG])
    assert circle == Circle(0.0, 0.0, bench.CIRCLE_RADIUS, bench.CIRCLE_PERIOD)
    assert refused_over_a_lap(bench.PARAMS, circle) == 0
