"""``launch --hardware``: the driver instead of the simulator, here against the emulated Arduino.

The same launcher, recorder and report; only the plant end changes. The driver is
stopped last (it leaves the valves neutral) and the bag holds the driver's sensor
streams and no true state.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess

from pamplate_bringup.bag_reader import read_bag
from ros_processes import executable, isolated_env, start, stop, wait_for

DURATION = 6.0


def test_hardware_graph_through_the_emulated_arduino(ros_node, tmp_path):
    env = isolated_env(ros_node.domain_id)
    link = tmp_path / "ttyEMU"
    emulator = subprocess.Popen([str(executable("pamplate_sim", "emulated_arduino")), "--link", str(link),
                                 "--seed", "3"], env=env, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                stderr=subprocess.STDOUT, start_new_session=True)
    run = tmp_path / "run"
    log = tmp_path / "launch.log"
    try:
        assert wait_for(link.exists, timeout=30), "the emulated Arduino made no port"
        launcher = start("pamplate_bringup", "launch", "--hardware", "--port", str(link), "--duration", str(DURATION),
                         "--record", str(run), env=env, log=log)
        try:
            assert wait_for(lambda: launcher.poll() is not None, timeout=DURATION + 120), log.read_text()[-3000:]
        finally:
            code = stop(launcher)
    finally:
        os.killpg(emulator.pid, signal.SIGINT)
        emulator.wait(timeout=10)
    text = log.read_text()
    assert code == 0, text[-5000:]
    assert re.findall(r"\[launch\] started (\w+)", text) == ["recorder", "reference", "controller", "driver"]
    assert re.findall(r"\[launch\] stopped (\w+): exit code 0", text) == ["controller", "reference", "recorder",
                                                                         "driver"]
    assert f"opening {link} at" in (run / "logs" / "driver.log").read_text()
    data, _ = read_bag(run / "bag")
    assert "state/true" not in data.receive_times
    # The rig's path runs in real time (no lock-step through a serial port): how many samples
    # a busy machine lets through is bench/bench_driver.py's to measure. Here: the streams
    # flowed through the run, not a burst at its start.
    for topic in ("touchscreen", "imu"):
        times = data.receive_times[topic]
        assert len(times) >= 200 and times[-1] - times[0] > DURATION / 2, (topic, len(times))
    assert len(data.receive_times["/diagnostics"]) > 0
    assert len(data.receive_times["valve_command"]) > 0
