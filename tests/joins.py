"""Participants joining and leaving a balancing graph (issue 13, item 7): shared by
``tests/test_joins.py`` and ``bench/bench_joins.py``.

The graph (simulator in real time, controller, reference) runs as ``ros2 run`` starts
it; ``bench/join_and_leave.py`` processes join it with Fast DDS's defaults (as a
user's ``ros2`` tool does) a few at a time, each asking one thing and leaving. A
monitor in this process, a participant like the nodes, records when the sensor
samples arrive (and their stamps), the controller's ticks and mode and the simulator's
diagnostics.

Fast DDS reads its transport configuration once per process: a second monitor in the
same process keeps the first one's transports (measured: a monitor made after one on
Fast DDS's defaults still opened shared-memory ports under the loopback profile). The
monitor checks its own transports against the nodes' (:func:`_check_transports`), and
the benchmark runs every graph from a fresh process.
"""

from __future__ import annotations

import contextlib
import faulthandler
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from ros_processes import ROOT, STARTUP, start, stop, wait_for

JOINER = ROOT / "bench" / "join_and_leave.py"
KINDS = ("echo", "param", "service")
NODES = (("pamplate_sim", "simulator"), ("pamplate_control", "controller"), ("pamplate_control", "reference"))


@dataclass
class JoinRun:
    joins: int = 0
    answered: int = 0
    #: (arrival, stamp) [s] per message, both wall time (real time: the stamps are wall time)
    touch: list = field(default_factory=list)
    imu: list = field(default_factory=list)
    ticks: list = field(default_factory=list)  # controller status: (arrival, stamp of its tick)
    modes: list = field(default_factory=list)  # controller mode per status message
    sim_values: list = field(default_factory=list)  # the simulator's diagnostics values, one dict a message
    steal: list = field(default_factory=list)  # (wall time, steal time [s] of each CPU) every few ms

    @property
    def failsafes(self) -> int:
        """Entries into MODE_FAILSAFE (2)."""
        return sum(1 for a, b in zip(self.modes, self.modes[1:], strict=False) if b == 2 and a != 2)

    def gaps(self, which: str) -> np.ndarray:
        """[s] time between consecutive arrivals."""
        return np.diff(_column(self.touch if which == "touchscreen" else self.imu, 0))

    def long_gaps(self, limit: float) -> tuple[int, int, int]:
        """Sensor gaps (touchscreen and imu) longer than ``limit``: how many, how many of
        them the controller's ticks share (:func:`shared_with_ticks`), and in how many
        the hypervisor took at least half the gap from every CPU (:func:`stolen_during`)."""
        ticks = _column(self.ticks, 1)
        found = shared = stolen = 0
        for samples in (self.touch, self.imu):
            arrivals = _column(samples, 0)
            for before, after in gap_intervals(arrivals, limit):
                found += 1
                shared += shared_with_ticks(before, after, ticks, limit)
                stolen += stolen_during(self.steal, before, after) >= 0.5 * (after - before)
        return found, shared, stolen

    @property
    def publish_blocked_max(self) -> float:
        """[s] the longest the simulator's thread slept inside a sample's publish."""
        key = "publish_blocked_max_since_start [ms]"
        return max((float(v[key]) for v in self.sim_values if key in v), default=float("nan")) * 1e-3

    @property
    def ball_left(self) -> bool:
        return any(v.get("ball_on_plate") == "false" for v in self.sim_values)


def _column(pairs: list, index: int) -> np.ndarray:
    return np.asarray([p[index] for p in pairs], dtype=float)


def gap_intervals(arrivals: np.ndarray, limit: float) -> list[tuple[float, float]]:
    """(last arrival before, first arrival after) of every gap longer than ``limit``."""
    where = np.nonzero(np.diff(arrivals) > limit)[0]
    return [(arrivals[i], arrivals[i + 1]) for i in where]


def shared_with_ticks(start: float, end: float, tick_stamps: np.ndarray, limit: float) -> bool:
    """Whether the controller, another process, stopped ticking too during the sensor
    gap ``start``-``end``: its ticks (stamped when they ran) leave a gap longer than
    ``limit`` that overlaps it. Both real-time processes stalled at once: the machine
    withheld the CPUs from the real-time threads. A gap the ticks do not share lies
    between the simulator's publish and the monitor (the simulator alone, DDS, or the
    monitor)."""
    return any(a < end and b > start for a, b in gap_intervals(tick_stamps, limit))


def stolen_per_cpu(stat: str) -> tuple[float, ...]:
    """[s] steal time of each CPU since boot from the text of ``/proc/stat``: time the
    hypervisor ran something else while this VM's CPU had work (USER_HZ resolution, 10 ms)."""
    per_tick = 1.0 / os.sysconf("SC_CLK_TCK")
    rows = (line.split() for line in stat.splitlines() if line.startswith("cpu") and line[3].isdigit())
    return tuple(int(row[8]) * per_tick for row in rows)


def stolen_during(samples: list, start: float, end: float) -> float:
    """[s] the least steal time any CPU had from the last sample at or before ``start``
    to the first at or after ``end`` (``samples``: (time, :func:`stolen_per_cpu`)).
    A gap that every CPU lost to the hypervisor is the VM's, not the graph's."""
    times = np.asarray([t for t, _ in samples])
    first = np.searchsorted(times, start, side="right") - 1
    last = np.searchsorted(times, end, side="left")
    if first < 0 or last >= len(samples):
        return 0.0
    return min(np.subtract(samples[last][1], samples[first][1]))


def _sample_steal(into: list, done: threading.Event, period: float = 0.005) -> None:
    stat = Path("/proc/stat")
    while not done.is_set():
        into.append((time.time(), stolen_per_cpu(stat.read_text())))
        time.sleep(period)


def on_shared_memory() -> bool:
    """Whether this process holds Fast DDS shared-memory ports (its participants use that transport)."""
    for fd in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):  # an fd closed meanwhile
            if os.readlink(f"/proc/self/fd/{fd}").startswith("/dev/shm/fastrtps_"):
                return True
    return False


def _check_transports(nodes_on_shared_memory: bool) -> None:
    """The monitor must measure through the nodes' transports, not another process-wide choice."""
    mine = on_shared_memory()
    if mine != nodes_on_shared_memory:
        raise RuntimeError(
            f"the monitor is {'' if mine else 'not '}on Fast DDS shared memory, the nodes are "
            f"{'' if nodes_on_shared_memory else 'not'}: Fast DDS keeps the transports of the first participant "
            "of a process; run each graph from a fresh process"
        )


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
    try:
        # The nodes keep Fast DDS's defaults (shared memory for LOCALHOST) when udp_only changes nothing.
        _check_transports(nodes_on_shared_memory=not changes)
    except RuntimeError:
        node.destroy_node()
        rclpy.shutdown(context=context)
        raise

    def record(into: list, stamp) -> None:
        into.append((time.time(), stamp.sec + stamp.nanosec * 1e-9))

    node.create_subscription(
        topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name, lambda m: record(run.touch, m.header.stamp), topics.SENSOR
    )
    node.create_subscription(topics.IMU.type, topics.IMU.name, lambda m: record(run.imu, m.header.stamp), topics.SENSOR)

    def on_status(msg) -> None:
        record(run.ticks, msg.header.stamp)
        run.modes.append(msg.mode)

    status = topics.CONTROLLER_STATUS
    node.create_subscription(status.type, status.name, on_status, status.qos)

    def on_diagnostics(msg):
        for s in msg.status:
            if s.hardware_id == "simulator":
                run.sim_values.append({kv.key: kv.value for kv in s.values})

    diagnostics = topics.DIAGNOSTICS
    node.create_subscription(diagnostics.type, diagnostics.name, on_diagnostics, diagnostics.qos)
    return context, node


def run_with_joins(
    env: dict[str, str],
    log_dir: Path,
    joins: int,
    seconds: float,
    at_once: int = 2,
    realtime_monitor: bool = False,
    answer_timeout: float = 10.0,
) -> JoinRun:
    """Balance for at least ``seconds`` while ``joins`` participants join and leave,
    ``at_once`` at a time, once the controller is active. ``realtime_monitor``: this
    process's threads go SCHED_FIFO 50 as the nodes' (a monitor starved by the load
    would see gaps of its own); the joiners it starts run normally, each given
    ``answer_timeout`` [s] to be answered (its start-up included)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    domain = int(env["ROS_DOMAIN_ID"])
    run = JoinRun()
    context, node = _monitor(run, domain, env)
    done = threading.Event()
    nodes: list[subprocess.Popen] = []
    threads: list[threading.Thread] = []
    joiners: list[subprocess.Popen] = []
    # Every node is the finally's to stop from the moment it exists: a run cut short (SIGTERM
    # from the pool) between starting the nodes and the try left all three running (load 3).
    try:
        for pkg, exe in NODES:
            nodes.append(start(pkg, exe, env=env, log=log_dir / f"{exe}.log"))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        threads += [threading.Thread(target=lambda: _spin(executor, done), daemon=True),
                    threading.Thread(target=_sample_steal, args=(run.steal, done), daemon=True)]
        for thread in threads:
            thread.start()
        if realtime_monitor:
            with contextlib.suppress(PermissionError):
                for task in os.listdir("/proc/self/task"):
                    os.sched_setscheduler(int(task), os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(50))
        if not wait_for(lambda: 1 in run.modes, STARTUP):  # 90 s ran out at load 23
            raise AssertionError("the controller never became active: " + (log_dir / "controller.log").read_text())
        first = len(run.touch), len(run.imu), len(run.ticks)
        began = time.monotonic()
        while run.joins < joins or time.monotonic() - began < seconds:
            answered, joiners = reap(joiners)
            run.answered += answered
            if run.joins < joins and len(joiners) < at_once:
                kind = KINDS[run.joins % len(KINDS)]
                command = [sys.executable, str(JOINER), kind, "--timeout", str(answer_timeout)]
                with open(log_dir / f"joiner_{run.joins}_{kind}.log", "wb") as log:
                    joiners.append(subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT))
                run.joins += 1
            time.sleep(0.02)
        for p in joiners:
            run.answered += p.wait(answer_timeout + 60) == 0
        time.sleep(1.5)  # one more diagnostics message of the simulator
    finally:
        try:
            for p in joiners:
                p.kill()
            done.set()
            for thread in threads:
                thread.join()
            node.destroy_node()
            rclpy.shutdown(context=context)
        finally:
            codes = [stop(p) for p in nodes]
    del run.touch[: first[0]], run.imu[: first[1]], run.ticks[: first[2]], run.modes[: first[2]]
    assert codes == [0, 0, 0], codes
    return run


def reap(joiners: list[subprocess.Popen]) -> tuple[int, list[subprocess.Popen]]:
    """(how many of the finished joiners were answered, those still running): each polled once,
    so that one ending between two polls is neither lost nor counted twice."""
    codes = [(p, p.poll()) for p in joiners]
    return sum(code == 0 for _, code in codes), [p for p, code in codes if code is None]


def _spin(executor, done: threading.Event) -> None:
    while not done.is_set():
        executor.spin_once(timeout_sec=0.05)


def run_fresh(env: dict[str, str], log_dir: Path, joins: int, seconds: float, **options) -> JoinRun:
    """:func:`run_with_joins` in a fresh process, so that its monitor's transports are
    the nodes' whatever participants this process made before."""
    with multiprocessing.get_context("spawn").Pool(1, initializer=_exit_on_sigterm) as pool:
        pending = pool.apply_async(run_with_joins, (env, log_dir, joins, seconds), options)
        while not pending.ready():
            # Bounded waits: a Ctrl-C that the kernel gave another thread is only acted on when
            # the main thread runs; in pool.apply's endless wait it never did (CI: stuck 200 s).
            pending.wait(0.2)
        return pending.get()


#: [s] an unwind still going after this prints every thread's stack (an interrupted run once
#: took over 280 s to end on CI, at load, and left no trace of where).
UNWIND_TRACE_AFTER = 60.0


def _exit_on_sigterm() -> None:
    """The pool ends its worker with SIGTERM (a timeout, Ctrl-C): unwind, so that the run stops its nodes."""

    def unwind(*_) -> None:
        faulthandler.dump_traceback_later(UNWIND_TRACE_AFTER)
        sys.exit(1)

    signal.signal(signal.SIGTERM, unwind)
