"""Recorder throughput: the bag writer alone, and the recorder node under load.

    source scripts/env.sh && python bench/recorder_throughput.py [--seconds 10]

Prints three tables:
1. BagWriter (rosbags MCAP, flushed every chunk_period) writing serialized messages
   as fast as it can: messages/s and MB/s.
2. The recorder node (a process, as ``ros2 run`` starts it) while a probe publishes
   every contract topic at the rig's rates: messages sent and recorded per topic, and
   the recorder's CPU use.
3. The recorder node while one reliable topic is published as fast as possible:
   sustained recorded rate.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pamplate_topics
import rclpy
import yaml
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from pamplate_bringup.bag_writer import BagWriter, offered_qos, typestore_with
from pamplate_bringup.recorder_node import type_name
from rclpy.serialization import serialize_message

from pamplate_msgs.msg import PlateState

RATES = {"touchscreen": 200.0, "imu": 200.0, "valve_command": 200.0, "reference": 100.0, "state/estimate": 200.0,
         "state/true": 200.0, "controller/status": 200.0, "/diagnostics": 2.0, "experiment/event": 0.5}


def _store():
    return typestore_with([("pamplate_msgs", Path(get_package_share_directory("pamplate_msgs")) / "msg")])


def bench_writer(directory: Path, count: int = 50_000) -> None:
    data = serialize_message(PlateState(x=0.1, y=-0.1))
    writer = BagWriter(directory / "writer", _store(), chunk_period=0.5)
    connection = writer.add_topic("/state/true", type_name(PlateState), [offered_qos(pamplate_topics.RELIABLE)])
    start = time.perf_counter()
    for k in range(count):
        writer.write(connection, 1_000_000 * k, data)
    writer.close()
    elapsed = time.perf_counter() - start
    size = (directory / "writer" / "writer.mcap").stat().st_size
    print("| BagWriter | messages | bytes each | s | messages/s | MB/s |")
    print("| --- | --- | --- | --- | --- | --- |")
    print(f"| PlateState | {count} | {len(data)} | {elapsed:.2f} | {count / elapsed:,.0f} "
          f"| {size / elapsed / 1e6:.1f} |")
    print()


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start_recorder(bag: Path, env: dict) -> subprocess.Popen:
    exe = Path(get_package_prefix("pamplate_bringup")) / "lib" / "pamplate_bringup" / "recorder"
    return subprocess.Popen([str(exe), "--ros-args", "-p", f"output:={bag}"], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)


def _stop(process: subprocess.Popen) -> None:
    os.killpg(process.pid, signal.SIGINT)
    process.wait(timeout=30)


def _recorded(bag: Path) -> dict[str, int]:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def _probe(context):
    node = rclpy.create_node("bench_probe", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    return node, executor


def _wait_matched(publishers, executor, timeout=20.0) -> None:
    deadline = time.monotonic() + timeout
    while not all(p.get_subscription_count() for p in publishers):
        if time.monotonic() > deadline:
            raise RuntimeError("the recorder never subscribed")
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.5)


def bench_node_nominal(directory: Path, context, env, seconds: float) -> None:
    bag = directory / "nominal"
    recorder = _start_recorder(bag, env)
    node, executor = _probe(context)
    publishers = {t.name: (t, node.create_publisher(t.type, t.name, t.qos)) for t in pamplate_topics.ALL}
    _wait_matched([p for _, p in publishers.values()], executor)
    sent = dict.fromkeys(publishers, 0)
    cpu0, start = _cpu_seconds(recorder.pid), time.monotonic()
    while (elapsed := time.monotonic() - start) < seconds:
        for name, (topic, publisher) in publishers.items():
            while sent[name] < int(elapsed * RATES[name]) + 1:
                msg = topic.type()
                if hasattr(msg, "header"):
                    msg.header.stamp = node.get_clock().now().to_msg()
                publisher.publish(msg)
                sent[name] += 1
        executor.spin_once(timeout_sec=0.001)
    time.sleep(0.5)
    cpu = _cpu_seconds(recorder.pid) - cpu0
    _stop(recorder)
    recorded = _recorded(bag)
    print(f"| recorder at the rig's rates ({seconds:g} s) | sent | recorded |")
    print("| --- | --- | --- |")
    for name, count in sent.items():
        print(f"| {name} | {count} | {recorded.get(node.resolve_topic_name(name), 0)} |")
    total = sum(sent.values())
    print(f"| all ({total / seconds:,.0f} msg/s) | {total} | {sum(recorded.values())} |")
    print(f"\nrecorder CPU: {cpu:.2f} s in {seconds:g} s = {100 * cpu / seconds:.0f} % of one core\n")
    node.destroy_node()


def bench_node_flood(directory: Path, context, env, seconds: float) -> None:
    bag = directory / "flood"
    recorder = _start_recorder(bag, env)
    node, executor = _probe(context)
    topic = pamplate_topics.VALVE_COMMAND
    publisher = node.create_publisher(topic.type, topic.name, topic.qos)
    _wait_matched([publisher], executor)
    sent, start = 0, time.monotonic()
    while time.monotonic() - start < seconds:
        publisher.publish(topic.type(sequence=sent))
        sent += 1
        if sent % 100 == 0:
            executor.spin_once(timeout_sec=0)
    time.sleep(1.0)
    _stop(recorder)
    recorded = _recorded(bag).get("/valve_command", 0)
    print("| recorder, one reliable topic flat out | sent | sent/s | recorded | recorded/s |")
    print("| --- | --- | --- | --- | --- |")
    print(f"| valve_command | {sent} | {sent / seconds:,.0f} | {recorded} | {recorded / seconds:,.0f} |")
    node.destroy_node()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        bench_writer(directory)
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            bench_node_nominal(directory, context, env, args.seconds)
            bench_node_flood(directory, context, env, min(args.seconds, 5.0))
        finally:
            rclpy.try_shutdown(context=context)


if __name__ == "__main__":
    main()
