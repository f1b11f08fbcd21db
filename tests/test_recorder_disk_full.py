"""The recorder on a full disk, and ``recover`` with hardly any space, on a real small
filesystem: a 2 MiB tmpfs mounted for the test (root), most of it taken by a filler file.

Full disk: the recorder stops recording, says so once (no traceback), completes what it
has with metadata, exits non-zero; another node of the graph runs on. A disk filled to
its last byte while a bag is open still lets that bag complete (the writer's reserve).
Recover: a bag
whose recorder was SIGKILLed is completed in place with a few kilobytes free, after its
folder was renamed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path

import pamplate_topics
import pytest
from pamplate_bringup.bag_writer import RESERVE_FILE, BagWriter, RecordingFailed, offered_qos, recover, typestore_with
from rclpy.serialization import serialize_message
from ros_processes import alive, isolated_env, share, start, stop, wait_for
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

SIZE = 2 * 1024 * 1024  # [bytes] the filesystem


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={SIZE}", "tmpfs", str(mount)],
                            capture_output=True, text=True)
    if result.returncode != 0:
        pytest.fail(f"cannot mount a tmpfs (the test needs root): {result.stderr}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def fill(mount: Path, leave: int, name: str = "filler") -> None:
    """Take all but ``leave`` bytes of the filesystem."""
    free = os.statvfs(mount).f_bavail * os.statvfs(mount).f_frsize
    with open(mount / name, "ab") as filler, contextlib.suppress(OSError):
        filler.write(b"\0" * max(free - leave, 0))


def sequences(bag: Path) -> list[int]:
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        return [reader.deserialize(raw, c.msgtype).sequence for c, _, raw in reader.messages()]


def publish_until(ros_node, condition, timeout: float) -> int:
    topic = pamplate_topics.VALVE_COMMAND
    publisher = ros_node.create_publisher(topic.type, topic.name, topic.qos)
    assert wait_for(lambda: publisher.get_subscription_count() > 0, timeout=30, spin=ros_node.spin_for)
    sent, end = 0, time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        for _ in range(20):
            publisher.publish(topic.type(sequence=sent, valve_x=5.0, valve_y=5.0))
            sent += 1
        ros_node.spin_for(0.002)
    ros_node.destroy_publisher(publisher)
    return sent


def test_a_full_disk_stops_the_recording_cleanly_and_the_graph_goes_on(ros_node, small_disk, tmp_path):
    fill(small_disk, leave=256 * 1024)
    env = isolated_env(ros_node.domain_id)
    log = tmp_path / "recorder.log"
    bag = small_disk / "bag"
    recorder = start("pamplate_bringup", "recorder", "--ros-args", "-p", f"output:={bag}", "-p", "chunk_period:=0.1",
                     "-p", "topics:=['valve_command']", env=env, log=log)
    other = start("pamplate_control", "reference", env=env, log=tmp_path / "reference.log")
    try:
        sent = publish_until(ros_node, lambda: recorder.poll() is not None, timeout=120)
        assert recorder.poll() is not None, f"still recording after {sent} messages:\n{log.read_text()[-2000:]}"
        assert recorder.returncode == 1, log.read_text()[-3000:]
        time.sleep(1.0)
        assert other.poll() is None and alive(other.pid), "the rest of the graph stopped with the recorder"
    finally:
        stop(recorder)
        stop(other)
    text = log.read_text()
    assert text.count("recording stopped") == 1 and "No space left on device" in text, text[-3000:]
    assert "Traceback" not in text, text[-3000:]
    assert (bag / "metadata.yaml").is_file(), text[-3000:]
    recorded = sequences(bag)
    assert len(recorded) > 500 and recorded == sorted(recorded)


def test_a_bag_completes_on_a_disk_filled_to_its_last_byte_while_it_was_open(small_disk):
    writer = BagWriter(small_disk / "bag", typestore_with([("pamplate_msgs", share("pamplate_msgs") / "msg")]),
                       chunk_period=1e-3)
    topic = pamplate_topics.VALVE_COMMAND
    connection = writer.add_topic(topic.name, "pamplate_msgs/msg/ValveCommand", [offered_qos(topic.qos)])
    data = serialize_message(topic.type(sequence=1, valve_x=5.0, valve_y=5.0))
    writer.write(connection, 1, data)
    writer.flush()
    fill(small_disk, leave=0)
    with pytest.raises(RecordingFailed):  # noqa: PT012 (the chunk that does not fit fails in write or flush)
        for stamp in range(2, 100_000):
            writer.write(connection, stamp, data)
    recovery = writer.salvage()
    assert recovery.message_count >= 1 and (small_disk / "bag" / "metadata.yaml").is_file()
    assert not (small_disk / "bag" / RESERVE_FILE).exists()


def test_recover_works_in_place_with_little_space_on_a_renamed_folder(ros_node, small_disk, tmp_path):
    fill(small_disk, leave=512 * 1024)
    bag = small_disk / "bag"
    recorder = start("pamplate_bringup", "recorder", "--ros-args", "-p", f"output:={bag}", "-p", "chunk_period:=0.1",
                     "-p", "topics:=['valve_command']", env=isolated_env(ros_node.domain_id),
                     log=tmp_path / "recorder.log")
    try:
        publish_until(ros_node, lambda: (bag / "bag.mcap").is_file() and (bag / "bag.mcap").stat().st_size > 100_000,
                      timeout=120)
        time.sleep(0.3)
        os.killpg(recorder.pid, signal.SIGKILL)
        recorder.wait(timeout=10)
    finally:
        stop(recorder)
    renamed = small_disk / "run_2026_renamed"
    bag.rename(renamed)
    size = (renamed / "bag.mcap").stat().st_size
    fill(small_disk, leave=16 * 1024, name="filler2")  # far less than another copy of the bag
    assert os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize < size / 4
    recovered = recover(renamed)
    recorded = sequences(renamed)
    assert recovered.message_count == len(recorded) > 500
    assert recorded == sorted(recorded)
