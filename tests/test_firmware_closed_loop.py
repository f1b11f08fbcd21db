"""The ball balanced through the firmware's binary in simavr, on simulated time: in
process (bench/bench_firmware.py: the driver's decoding and the controller's loop on top),
and through the real driver, controller and reference nodes on a pty
(tests/firmware_rig.py: the rig publishes /clock and goes on with each control period
once its command has reached the firmware)."""

from __future__ import annotations

import sys

from firmware_rig import run_graph
from ros_processes import ROOT, STARTUP, next_domain

sys.path.insert(0, str(ROOT / "bench"))

from bench_firmware import run  # noqa: E402


def test_the_controller_brings_the_ball_to_the_centre_through_the_firmware():
    result = run(seconds=2.0, seed=1)
    assert result["left the plate"] == 0 and result["board resets"] == 0
    assert result["largest distance from the centre [mm]"] < 40  # started at 36 mm
    assert result["settling to 5 mm (last time outside) [s]"] < 1.5
    assert result["distance at the end [mm]"] < 3


def test_the_driver_controller_and_reference_nodes_balance_the_ball_through_the_firmware(tmp_path):
    # 3 s of simulated time after the ball is placed 36 mm off centre (the last 1 s after
    # settling: with the delay-robust gains 2 s left 2.6 mm RMS in its last second); the wall-clock
    # limit only catches a graph that hangs (start-up up to STARTUP, then 0.1x real time).
    result, logs = run_graph(tmp_path, seconds=3.0, domain=next_domain(), timeout=STARTUP + 90.0)
    log = "\n".join(f"--- {name}\n{path.read_text()[-2000:]}" for name, path in logs.items())
    assert result["periods gone on without their command on the wire"] == 0, log  # in lock-step throughout
    assert result["samples not published in time"] == 0, log
    assert result["left the plate"] == 0 and result["board resets during the run"] == 0, log
    assert result["largest distance from the centre [mm]"] < 40, result  # placed at 36 mm
    assert result["settling to 5 mm (last time outside) [s]"] < 1.5, result  # measured 0.93 s
    assert result["distance over the last 1 s, RMS [mm]"] < 2.5, result  # measured 0.41 mm (3 s run, idle)
    assert result["distance at the end [mm]"] < 3, result
