"""The ball balanced through the firmware's binary in simavr, on simulated time
(bench/bench_firmware.py: plant and sensor models feed the harness, the driver's
decoding and calibration and the controller's loop run on top)."""

from __future__ import annotations

import sys

from ros_processes import ROOT

sys.path.insert(0, str(ROOT / "bench"))

from bench_firmware import run  # noqa: E402


def test_the_controller_brings_the_ball_to_the_centre_through_the_firmware():
    result = run(seconds=2.0, seed=1)
    assert result["left the plate"] == 0 and result["board resets"] == 0
    assert result["largest distance from the centre [mm]"] < 40  # started at 36 mm
    assert result["settling to 5 mm (last time outside) [s]"] < 1.5
    assert result["distance at the end [mm]"] < 3
