"""The recorder node: every topic of the experiment into one rosbag2 bag (MCAP).

Messages are stored at the node's clock when received: with ``use_sim_time`` (``launch
--lockstep``), simulated time. Like ``ros2 bag record``, it subscribes to a topic once a publisher appears, with a
QoS compatible with every publisher's offer, and stores the offered profiles in the
bag so that ``ros2 bag play`` can offer them again. Messages stay CDR bytes (raw
subscriptions); nothing is decoded.
"""

from __future__ import annotations

import signal
import sys
import time
from datetime import datetime
from pathlib import Path

import pamplate_topics
import rclpy
import yaml
from ament_index_python.packages import get_package_share_directory
from pamplate_runtime.config import Range
from pamplate_runtime.node_runtime import run
from pamplate_runtime.parameters import declare
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import WriterError

from pamplate_bringup.bag_writer import (
    EXPERIMENT_FILE,
    EXPERIMENT_KEY,
    BagWriter,
    RecordingFailed,
    offered_qos,
    typestore_with,
)
from pamplate_bringup.experiment_config import runs_dir

#: Messages a subscription may queue while the recorder is busy (200 Hz for 60 s). The DDS
#: thread keeps taking them even while the recorder's Python lags: with 200 (1 s), a
#: lock-step run at load 20, which the simulator runs as fast as the controller answers,
#: lost half of every 200 Hz topic (bench/recorder_throughput.py measures the rate).
QUEUE_DEPTH = 12_000
DISCOVERY_PERIOD = 0.1  # [s]
CHUNK_PERIOD = Range(0.01, 60.0)  # [s] a flush per chunk: more often costs CPU, less often risks more
#: Exit code of a recorder that had to stop recording (disk full, I/O error).
RECORDING_FAILED = 1


def type_name(msg_type: type) -> str:
    """``sensor_msgs.msg.Imu`` -> ``sensor_msgs/msg/Imu`` (the name a bag stores)."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def subscription_qos(offers: list[QoSProfile]) -> QoSProfile:
    """A QoS that matches every offer: reliable or transient-local only if all are."""
    reliable = all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=QUEUE_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class Recorder(Node):
    def __init__(self):
        super().__init__("recorder")
        contract = {t.name: t for t in pamplate_topics.ALL}
        output = self.declare_parameter(
            "output", "", ParameterDescriptor(
                description="bag directory to create (must not exist); empty: runs/pamplate_<date>_<time>",
                read_only=True)).value
        topics = self.declare_parameter(
            "topics", [t.name for t in pamplate_topics.ALL], ParameterDescriptor(
                description="topics to record, names from the pamplate topic contract", read_only=True)).value
        chunk_period = declare(self, "chunk_period", 0.5, "the bag file is flushed at least this often: what a "
                               "kill -9 can lose", "s", read_only=True, bounds=CHUNK_PERIOD)
        experiment = self.declare_parameter(
            "experiment_config", "", ParameterDescriptor(
                description="YAML file describing the experiment (written by the launcher), stored with the bag",
                read_only=True)).value
        unknown = [name for name in topics if name not in contract]
        if unknown:
            raise ValueError(f"parameter 'topics': not in the pamplate topic contract: {unknown}")
        self.wanted = {self.resolve_topic_name(name): contract[name] for name in topics}

        self.path = Path(output) if output else runs_dir() / datetime.now().strftime("pamplate_%Y%m%d_%H%M%S")
        config_text = self._experiment_text(experiment)
        msg_dir = Path(get_package_share_directory("pamplate_msgs")) / "msg"
        self.bag = BagWriter(self.path, typestore_with([("pamplate_msgs", msg_dir)]), chunk_period,
                             custom_data={EXPERIMENT_KEY: config_text})
        (self.path / EXPERIMENT_FILE).write_text(config_text)
        self.counts: dict[str, int] = {}
        self.failure: OSError | None = None
        self.started = time.monotonic()
        # Wall-clock timers: on simulated time (use_sim_time) the recorder must subscribe
        # before /clock runs, and a kill -9 may lose chunk_period of wall time, not of /clock.
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DISCOVERY_PERIOD, self._discover, clock=wall)
        self.create_timer(chunk_period, self._flush, clock=wall)
        self.get_logger().info(f"recording {len(self.wanted)} topics to {self.path}")

    def _experiment_text(self, path: str) -> str:
        if path:
            return Path(path).read_text()
        return yaml.safe_dump({
            "recorded_by": "pamplate_bringup recorder (started on its own)",
            "started": datetime.now().astimezone().isoformat(timespec="seconds"),
            "note": "no experiment_config given: node parameters and git revision unknown",
        }, sort_keys=False)

    def _discover(self) -> None:
        for name, topic in list(self.wanted.items()):
            offers = self.get_publishers_info_by_topic(name)
            if not offers:
                continue
            expected = type_name(topic.type)
            wrong = {o.topic_type for o in offers} - {expected}
            if wrong:
                self.get_logger().error(f"{name}: publishers offer {sorted(wrong)}, the contract says {expected}; "
                                        "not recorded")
                del self.wanted[name]
                continue
            connection = self.bag.add_topic(name, expected, [offered_qos(o.qos_profile) for o in offers])
            self.counts[name] = 0
            self.create_subscription(topic.type, name, self._writer_for(name, connection),
                                     subscription_qos([o.qos_profile for o in offers]), raw=True)
            del self.wanted[name]
            self.get_logger().info(f"recording {name} ({expected}, {len(offers)} publisher(s))")

    def _writer_for(self, name, connection):
        clock = self.get_clock()

        def write(data: bytes) -> None:
            if self.failure is not None:
                return
            try:
                self.bag.write(connection, clock.now().nanoseconds, data)
            except RecordingFailed as error:
                self._stop_recording(error)
                return
            self.counts[name] += 1

        return write

    def _flush(self) -> None:
        if self.failure is None:
            try:
                self.bag.flush()
            except RecordingFailed as error:
                self._stop_recording(error)

    def _stop_recording(self, error: OSError) -> None:
        """Disk full (or an I/O error): keep what was flushed, complete the bag, say so once, and stop
        the node (exit code RECORDING_FAILED); the other nodes are processes of their own."""
        self.failure = error
        try:
            kept = f"the bag keeps {self.bag.salvage().message_count} messages and has its metadata"
        except OSError as again:
            kept = f"the bag could not be completed either ({again}): free space, then run its recovery"
        self.get_logger().error(f"recording stopped: {error}; {kept}: {self.path}")
        signal.raise_signal(signal.SIGTERM)  # ends the spin like a Ctrl-C; main exits non-zero

    def close(self) -> None:
        if self.failure is not None:
            return  # completed (or not) when it failed, and said so
        try:
            self.bag.close()
        except OSError as error:  # the summary did not fit
            self._stop_recording(RecordingFailed(error.errno, f"closing {self.path} failed: {error.strerror}"))
            return
        elapsed = time.monotonic() - self.started
        total = sum(self.counts.values())
        per_topic = ", ".join(f"{name} {count}" for name, count in self.counts.items())
        # not the node logger: after Ctrl-C its /rosout publisher is already gone
        rclpy.logging.get_logger("recorder.bag").info(
            f"bag closed: {self.path} ({total} messages in {elapsed:.1f} s: {per_topic})")


def main(args=None):
    # The EventsExecutor of node_runtime costs a third of the default one's CPU per message
    # here (bench/recorder_throughput.py). The bag is closed on the way out, not in a
    # shutdown callback: those do not run on Ctrl-C.
    recorders = []

    def make() -> Recorder:
        recorders.append(Recorder())
        return recorders[-1]

    run("recorder", make, args, before_destroy=Recorder.close, start_errors=(ValueError, OSError, WriterError))
    if recorders and recorders[0].failure is not None:
        sys.exit(RECORDING_FAILED)
