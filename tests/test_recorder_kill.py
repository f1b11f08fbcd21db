"""A bag survives ``kill -9`` of the recorder up to its last flushed chunk.

The recorder closes a chunk and flushes the file every ``chunk_period``; after a
SIGKILL the MCAP file has no summary and there is no metadata.yaml. The mcap stream
reader still reads every complete chunk, and ``recover`` turns the directory into a
complete bag that rosbags reads. The test waits until what it sent is on disk (however
long a busy machine takes) and then kills: how soon the flush comes is a wall-clock
property, for bench/recorder_throughput.py.
"""

from __future__ import annotations

import os
import signal

import pamplate_topics
import pytest
from mcap.exceptions import McapError
from mcap.records import Message
from mcap.stream_reader import StreamReader
from pamplate_bringup.bag_writer import recover
from pamplate_bringup.report import write_report
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_processes import isolated_env, start, wait_for
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

CHUNK_PERIOD = 0.2  # [s]
RELIABLE = ReliabilityPolicy.RELIABLE
SENT, LAST = 400, 50  # valve commands sent before the flushed check, and after it


def _sequences_in_stream(path) -> list[int]:
    """Valve command sequences readable from a possibly truncated MCAP file."""
    from rclpy.serialization import deserialize_message

    from pamplate_msgs.msg import ValveCommand

    found = []
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Message):
                    try:
                        found.append(deserialize_message(record.data, ValveCommand).sequence)
                    except Exception:  # another topic's message
                        pass
        except McapError:
            pass  # the end of what was written
    return found


def test_bag_is_readable_after_sigkill(ros_node, tmp_path):
    bag = tmp_path / "bag"
    process = start("pamplate_bringup", "recorder", "--ros-args", "-p", f"output:={bag}",
                    "-p", f"chunk_period:={CHUNK_PERIOD}", "-p", "topics:=['valve_command']",
                    env=isolated_env(ros_node.domain_id), log=tmp_path / "recorder.log")
    topic = pamplate_topics.VALVE_COMMAND
    # History for every message: a recorder that a busy machine delays must not lose any.
    publisher = ros_node.create_publisher(topic.type, topic.name, QoSProfile(depth=SENT + LAST, reliability=RELIABLE))
    try:
        assert wait_for(lambda: publisher.get_subscription_count() > 0, timeout=60, spin=ros_node.spin_for), \
            (tmp_path / "recorder.log").read_text()

        def publish(count: int) -> None:
            for _ in range(count):
                publisher.publish(topic.type(sequence=len(sent), valve_x=5.0, valve_y=5.0))
                sent.append(len(sent))
                ros_node.spin_for(0.005)

        sent: list[int] = []
        publish(SENT)
        # Flushed while the recorder runs (every chunk_period): readable before any close.
        flushed = lambda: set(sent) <= set(_sequences_in_stream(bag / "bag.mcap"))  # noqa: E731
        assert wait_for(flushed, timeout=60, interval=CHUNK_PERIOD, spin=ros_node.spin_for)
        publish(LAST)  # in the recorder's open chunk, or on their way, when it dies
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()

    streamed = _sequences_in_stream(bag / "bag.mcap")
    assert set(range(SENT)) <= set(streamed)
    assert streamed == sorted(streamed)

    with pytest.raises(Exception):  # noqa: B017 - rosbags refuses the unclosed bag, whatever its error
        AnyReader([bag]).open()

    recovered = recover(bag)
    assert recovered.message_count == len(streamed)
    assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "experiment.yaml", "metadata.yaml"]  # in place
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        sequences = [reader.deserialize(raw, c.msgtype).sequence for c, _, raw in reader.messages()]
        qos = reader.connections[0].ext.offered_qos_profiles
    assert sequences == streamed
    assert qos and qos[0].reliability.name == "RELIABLE"


def test_report_recovers_a_killed_bag_first(tmp_path):
    """The report command accepts a killed recorder's bag (it recovers it in place)."""
    from test_report import synthetic_bag

    bag = synthetic_bag(tmp_path / "bag", close=False)
    assert not (bag / "metadata.yaml").exists()
    written = write_report(bag, tmp_path / "report")
    assert (bag / "metadata.yaml").is_file()
    assert written.metrics["settling"]["settled"]
