"""The recorder writes a real rosbag2 bag (MCAP) of every contract topic, with offered QoS.

The recorder runs as a process the way ``ros2 run pamplate_bringup recorder`` starts it;
a probe node in the test publishes every topic of pamplate_topics.ALL with known
content. The bag is read back with rosbags and, independently, with the ``mcap``
reader and its ROS 2 decoder.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pamplate_topics
import pytest
import yaml
from builtin_interfaces.msg import Time
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from pamplate_bringup.bag_writer import EXPERIMENT_KEY, offered_qos, typestore_with
from pamplate_bringup.recorder_node import type_name
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from ros_processes import isolated_env, share, start, stop, wait_for
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

#: Messages per topic and the rate they are sent at (sensors faster, as on the rig).
RATES = {"touchscreen": 200.0, "imu": 200.0, "valve_command": 100.0, "reference": 100.0,
         "state/estimate": 100.0, "state/true": 100.0, "controller/status": 100.0,
         "/diagnostics": 5.0, "experiment/event": 5.0}
SECONDS = 2.0


def _message(topic, k: int, node):
    msg = topic.type()
    if hasattr(msg, "header"):
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.header.frame_id = f"k{k}"
    if topic is pamplate_topics.VALVE_COMMAND:
        msg.sequence = k
        msg.valve_x = 5.0 + 1e-3 * k
    elif topic is pamplate_topics.REFERENCE:
        msg.trajectory = "circle"
        msg.x = 1e-4 * k
    elif topic in (pamplate_topics.STATE_TRUE, pamplate_topics.STATE_ESTIMATE):
        msg.dp_y = float(k)
    elif topic is pamplate_topics.TOUCHSCREEN:
        msg.x_raw = k % 1024
    elif topic is pamplate_topics.CONTROLLER_STATUS:
        msg.controller = "lqr"
        msg.faults = k
    return msg


def _deep(qos: QoSProfile, messages: int) -> QoSProfile:
    """``qos`` keeping every message sent: a recorder that a busy machine delays loses none of a
    reliable topic (the contract's 10-deep history drops the oldest unacknowledged ones)."""
    return QoSProfile(history=qos.history, depth=max(qos.depth, messages), reliability=qos.reliability,
                      durability=qos.durability)


def _publish_all(node, seconds: float) -> dict[str, int]:
    """Publish every contract topic at its rate for ``seconds``; returns counts sent."""
    publishers = {t.name: (t, node.create_publisher(t.type, t.name, _deep(t.qos, int(RATES[t.name] * seconds) + 1)))
                  for t in pamplate_topics.ALL}
    recorded = lambda: all(p.get_subscription_count() > 0 for _, p in publishers.values())  # noqa: E731
    assert wait_for(recorded, timeout=60, spin=node.spin_for), "the recorder never subscribed to every topic"
    node.spin_for(0.3)
    sent = dict.fromkeys(publishers, 0)
    start_time = time.monotonic()
    while (elapsed := time.monotonic() - start_time) < seconds:
        for name, (topic, publisher) in publishers.items():
            while sent[name] < int(elapsed * RATES[name]) + 1:
                publisher.publish(_message(topic, sent[name], node))
                sent[name] += 1
        node.spin_for(0.002)
    node.spin_for(0.5)  # let reliable retransmissions finish
    return sent


@pytest.fixture
def experiment_file(tmp_path):
    path = tmp_path / "experiment.yaml"
    path.write_text(yaml.safe_dump({"scenario": {"name": "test"}, "git": {"commit": "abc"}}))
    return path


def _record(ros_node, tmp_path, experiment_file, seconds=SECONDS, *extra):
    bag = tmp_path / "bag"
    log = tmp_path / "recorder.log"
    process = start("pamplate_bringup", "recorder", "--ros-args", "-p", f"output:={bag}",
                    "-p", f"experiment_config:={experiment_file}", *extra,
                    env=isolated_env(ros_node.domain_id), log=log)
    try:
        sent = _publish_all(ros_node, seconds)
    finally:
        code = stop(process)
    assert code == 0, log.read_text()
    return bag, sent, log


def test_recorded_bag_holds_every_topic_with_its_content_and_qos(ros_node, tmp_path, experiment_file):
    bag, sent, log = _record(ros_node, tmp_path, experiment_file)
    assert (bag / "metadata.yaml").is_file(), log.read_text()
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([bag], default_typestore=store) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert set(topics) == {ros_node.resolve_topic_name(name) for name in sent}
        received = {name: [] for name in topics}
        as_project_types = {name: [] for name in topics}
        contract = {ros_node.resolve_topic_name(t.name): t.type for t in pamplate_topics.ALL}
        for connection, _, raw in reader.messages():
            received[connection.topic].append(reader.deserialize(raw, connection.msgtype))
            as_project_types[connection.topic].append(deserialize_message(bytes(raw), contract[connection.topic]))
    for name, count in sent.items():
        topic = pamplate_topics.ALL[[t.name for t in pamplate_topics.ALL].index(name)]
        got = received[ros_node.resolve_topic_name(name)]
        assert topics[ros_node.resolve_topic_name(name)].msgtype == type_name(topic.type)
        if topic.qos.reliability == pamplate_topics.RELIABLE.reliability:
            assert len(got) == count, f"{name}: {len(got)} recorded of {count} sent (reliable)"
        else:  # best effort on loopback: allow a small loss, never more messages than sent
            assert 0.95 * count <= len(got) <= count, f"{name}: {len(got)} of {count}"
    valves = received["/valve_command"]
    assert [m.sequence for m in valves] == list(range(sent["valve_command"]))
    assert [m.valve_x for m in valves] == pytest.approx([5.0 + 1e-3 * k for k in range(len(valves))])
    assert all(m.trajectory == "circle" for m in received["/reference"])
    # The stored bytes are the project's rclpy types, field for field.
    assert [m.sequence for m in as_project_types["/valve_command"]] == list(range(sent["valve_command"]))
    assert [m.dp_y for m in as_project_types["/state/true"]] == [float(k) for k in range(sent["state/true"])]
    assert [m.faults for m in as_project_types["/controller/status"]] == list(range(sent["controller/status"]))

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 9
    offered = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
               for t in meta["topics_with_message_count"]}
    assert offered["/imu"]["reliability"] == "best_effort"
    assert offered["/touchscreen"]["reliability"] == "best_effort"
    assert offered["/valve_command"]["reliability"] == "reliable"
    assert offered["/diagnostics"]["durability"] == "volatile"
    assert EXPERIMENT_KEY in meta["custom_data"]
    assert yaml.safe_load(meta["custom_data"][EXPERIMENT_KEY])["git"]["commit"] == "abc"
    assert (bag / "experiment.yaml").read_text() == experiment_file.read_text()

    # Independently: the mcap reader with its own ROS 2 decoder sees the same messages.
    counts: dict[str, int] = {}
    sequences = []
    with open(bag / "bag.mcap", "rb") as stream:
        for _, channel, _, decoded in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/valve_command":
                sequences.append(decoded.sequence)
    assert counts == {name: len(msgs) for name, msgs in received.items()}
    assert sequences == list(range(sent["valve_command"]))


def test_on_simulated_time_the_bag_is_stamped_with_clock(ros_node, tmp_path):
    """``use_sim_time``: the recorder subscribes before /clock runs and stores /clock's time."""
    bag = tmp_path / "bag"
    log = tmp_path / "recorder.log"
    process = start("pamplate_bringup", "recorder", "--ros-args", "-p", f"output:={bag}", "-p", "use_sim_time:=true",
                    "-p", "topics:=['valve_command']", env=isolated_env(ros_node.domain_id), log=log)
    topic = pamplate_topics.VALVE_COMMAND
    clock = ros_node.create_publisher(pamplate_topics.CLOCK.type, pamplate_topics.CLOCK.name, _deep(
        pamplate_topics.CLOCK.qos, 200))
    valves = ros_node.create_publisher(topic.type, topic.name, _deep(topic.qos, 200))
    start_ns, step_ns = 1000 * 10**9, 5 * 10**6  # simulated time from 1000 s, 5 ms a step
    try:
        assert wait_for(lambda: valves.get_subscription_count() > 0, timeout=60, spin=ros_node.spin_for), \
            log.read_text()  # before any /clock: the recorder's discovery runs on wall time
        assert wait_for(lambda: clock.get_subscription_count() > 0, timeout=60, spin=ros_node.spin_for)
        for k in range(200):
            now = start_ns + k * step_ns
            clock.publish(pamplate_topics.CLOCK.type(clock=Time(sec=now // 10**9, nanosec=now % 10**9)))
            valves.publish(topic.type(sequence=k))
            ros_node.spin_for(0.002)
        ros_node.spin_for(0.5)
    finally:
        code = stop(process)
    assert code == 0, log.read_text()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert len(stamps) == 200
    # /clock's time (the message of step k was received after /clock said k, or later),
    # not the wall clock (about 1.8e18 ns).
    assert start_ns <= stamps[0] and stamps[-1] <= start_ns + 199 * step_ns
    assert stamps == sorted(stamps)


def test_type_hashes_match_the_installed_interfaces():
    """Types built from the installed .msg files hash like rosidl hashed them (RIHS01)."""
    msg_dir = share("pamplate_msgs") / "msg"
    store = typestore_with([("pamplate_msgs", msg_dir)])
    for path in sorted(msg_dir.glob("*.json")):
        expected = json.loads(path.read_text())["type_hashes"][0]
        assert store.hash_rihs01(expected["type_name"]) == expected["hash_string"], path.stem


def test_offered_qos_conversion_keeps_every_policy():
    qos = offered_qos(pamplate_topics.SENSOR)
    assert qos.reliability.name == "BEST_EFFORT"
    assert qos.history.name == "KEEP_LAST" and qos.depth == pamplate_topics.SENSOR.depth
    assert qos.durability.name == "VOLATILE"
    assert offered_qos(pamplate_topics.RELIABLE).reliability.name == "RELIABLE"


@pytest.mark.parametrize("argument, parameter", [("chunk_period:=0.0", "chunk_period"),
                                                 ("topics:=['nonsense']", "topics")])
def test_bad_parameter_stops_the_recorder_naming_it(ros_node, tmp_path, argument, parameter):
    log = tmp_path / "recorder.log"
    process = start("pamplate_bringup", "recorder", "--ros-args", "-p", f"output:={tmp_path / 'bag'}",
                    "-p", argument, env=isolated_env(ros_node.domain_id), log=log)
    try:
        process.wait(timeout=30)
    finally:
        stop(process)
    assert process.returncode != 0
    assert parameter in log.read_text()
    assert not (tmp_path / "bag").exists()


def test_existing_output_is_not_overwritten(ros_node, tmp_path):
    (tmp_path / "bag").mkdir()
    marker = tmp_path / "bag" / "keep.txt"
    marker.write_text("mine")
    log = tmp_path / "recorder.log"
    process = start("pamplate_bringup", "recorder", "--ros-args", "-p", f"output:={tmp_path / 'bag'}",
                    env=isolated_env(ros_node.domain_id), log=log)
    try:
        process.wait(timeout=30)
    finally:
        stop(process)
    assert process.returncode != 0
    assert "exists" in log.read_text()
    assert marker.read_text() == "mine" and sorted(Path(tmp_path / "bag").iterdir()) == [marker]
