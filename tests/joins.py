"""Participants joining and leaving a balancing graph (issue 13, item 7): shared by
``tests/test_joins.py`` and ``bench/bench_joins.py``.

The graph (simulator in real time, controller, reference) runs as ``ros2 run`` starts
it; ``bench/join_and_leave.py`` processes join it with Fast DDS's defaults (as a
user's ``ros2`` tool does) a few at a time, each asking one thing and leaving. A
monitor in this process, a participant like the nodes, records when the sensor
samples arrive, the controller's mode and the simulator's diagnostics.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from ros_processes import ROOT, start, stop, wait_for

JOINER = ROOT / "bench" / "join_and_leave.py"
KINDS = ("echo", "param", "service")
NODES = (("pamplate_sim", "simulator"), ("pamplate_control", "controller"), ("pamplate_control", "reference"))


@dataclass
class JoinRun:
    joins: int = 0
    answered: int = 0
    touch_arrivals: list = field(default_factory=list)  # [s] monotonic
    imu_arrivals: list = field(default_factory=list)
    modes: list = field(default_factory=list)  # controller mode per status message
    sim_values: list = field(default_factory=list)  # the simulator's diagnostics values, one dict a message

    @property
    def failsafes(self) -> int:
        """Entries into MODE_FAILSAFE (2)."""
        return sum(1 for a, b in zip(self.modes, self.modes[1:], strict=False) if b == 2 and a != 2)

    def gaps(self, which: str) -> np.ndarray:
        """[s] time between consecutive arrivals."""
        return np.diff(np.asarray(self.touch_arrivals if which == "touchscreen" else self.imu_arrivals))

    @property
    def publish_blocked_max(self) -> float:
        """[s] the longest the simulator's thread slept inside a sample's publish."""
        key = "publish_blocked_max_since_start [ms]"
        return max((float(v[key]) for v in self.sim_values if key in v), default=float("nan")) * 1e-3

    @property
    def ball_left(self) -> bool:
        return any(v.get("ball_on_plate") == "false" for v in self.sim_values)


@contextlib.contextmanager
def _environment(changes: dict[str, str]):
    """``os.environ`` with ``changes`` while the block runs (rclpy.init reads it)."""
    saved = dict(os.environ)
    os.environ.update(changes)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def _monitor(run: JoinRun, domain: int, env: dict[str, str]):
    """A node in a context of its own, recording into ``run``; the nodes' DDS transports."""
    import pamplate_topics as topics
    import rclpy
    from pamplate_runtime.parameters import installed_config
    from rclpy.signals import SignalHandlerOptions

    from pamplate_runtime import dds

    changes, _ = dds.udp_only(env, installed_config("pamplate_runtime", "fastdds_loopback.xml"))
    context = rclpy.Context()
    with _environment({**env, **changes}):  # read when the first node creates the participant
        # No rclpy signal handlers: Ctrl-C must end the run (and stop the nodes), not only the monitor.
        rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("join_monitor", context=context)
    now = time.monotonic
    node.create_subscription(
        topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name, lambda _: run.touch_arrivals.append(now()), topics.SENSOR
    )
    node.create_subscription(topics.IMU.type, topics.IMU.name, lambda _: run.imu_arrivals.append(now()), topics.SENSOR)
    status = topics.CONTROLLER_STATUS
    node.create_subscription(status.type, status.name, lambda m: run.modes.append(m.mode), status.qos)

    def on_diagnostics(msg):
        for s in msg.status:
            if s.hardware_id == "simulator":
                run.sim_values.append({kv.key: kv.value for kv in s.values})

    diagnostics = topics.DIAGNOSTICS
    node.create_subscription(diagnostics.type, diagnostics.name, on_diagnostics, diagnostics.qos)
    return context, node


def run_with_joins(
    env: dict[str, str], log_dir: Path, joins: int, seconds: float, at_once: int = 2, realtime_monitor: bool = False
) -> JoinRun:
    """Balance for at least ``seconds`` while ``joins`` participants join and leave,
    ``at_once`` at a time, once the controller is active. ``realtime_monitor``: this
    process's threads go SCHED_FIFO 50 as the nodes' (a monitor starved by the load
    would see gaps of its own); the joiners it starts run normally."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    domain = int(env["ROS_DOMAIN_ID"])
    run = JoinRun()
    nodes = [start(pkg, exe, env=env, log=log_dir / f"{exe}.log") for pkg, exe in NODES]
    context, node = _monitor(run, domain, env)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    done = threading.Event()
    spinner = threading.Thread(target=lambda: _spin(executor, done), daemon=True)
    spinner.start()
    if realtime_monitor:
        with contextlib.suppress(PermissionError):
            for thread in os.listdir("/proc/self/task"):
                os.sched_setscheduler(int(thread), os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(50))
    joiners: list[subprocess.Popen] = []
    try:
        if not wait_for(lambda: 1 in run.modes, 90):
            raise AssertionError("the controller never became active: " + (log_dir / "controller.log").read_text())
        first = len(run.touch_arrivals), len(run.imu_arrivals), len(run.modes)
        began = time.monotonic()
        while run.joins < joins or time.monotonic() - began < seconds:
            run.answered += sum(1 for p in joiners if p.poll() == 0)
            joiners = [p for p in joiners if p.poll() is None]
            if run.joins < joins and len(joiners) < at_once:
                kind = KINDS[run.joins % len(KINDS)]
                joiners.append(subprocess.Popen([sys.executable, str(JOINER), kind], env=env))
                run.joins += 1
            time.sleep(0.02)
        for p in joiners:
            run.answered += p.wait(60) == 0
        time.sleep(1.5)  # one more diagnostics message of the simulator
    finally:
        for p in joiners:
            p.kill()
        done.set()
        spinner.join()
        node.destroy_node()
        rclpy.shutdown(context=context)
        codes = [stop(p) for p in nodes]
    del run.touch_arrivals[: first[0]], run.imu_arrivals[: first[1]], run.modes[: first[2]]
    assert codes == [0, 0, 0], codes
    return run


def _spin(executor, done: threading.Event) -> None:
    while not done.is_set():
        executor.spin_once(timeout_sec=0.05)
