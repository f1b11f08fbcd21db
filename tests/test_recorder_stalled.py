"""A recorder that the machine deschedules loses nothing: what arrives meanwhile waits
in its UDP receive buffer (fastdds_loopback.xml asks for 4 MiB; Linux's 208 KiB default
held about 200 datagrams, and the lock-step demo's bag missed samples at load 15-20).

The test stops the real recorder with SIGSTOP, sends a best-effort burst that DDS does
not repeat, and lets it go on: every message must be in the bag.
"""

from __future__ import annotations

import os
import signal

import pamplate_topics
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_processes import isolated_env, start, stop, wait_for
from test_recorder_kill import _sequences_in_stream

from pamplate_runtime import dds

BURST = 1500  # best-effort valve commands sent while the recorder is stopped


def test_the_profile_asks_for_the_receive_buffer_the_warning_names(tmp_path):
    from pamplate_runtime.parameters import installed_config

    assert f"<receiveBufferSize>{dds.RECEIVE_BUFFER}</receiveBufferSize>" in \
        installed_config("pamplate_runtime", "fastdds_loopback.xml").read_text()
    assert dds.receive_buffer_warning(dds.RECEIVE_BUFFER) is None
    assert "sysctl -w net.core.rmem_max=4194304" in dds.receive_buffer_warning(212992)


def test_a_stopped_recorder_keeps_a_burst_that_arrived_meanwhile(ros_node, tmp_path):
    bag = tmp_path / "bag"
    log = tmp_path / "recorder.log"
    process = start("pamplate_bringup", "recorder", "--ros-args", "-p", f"output:={bag}",
                    "-p", "chunk_period:=0.2", "-p", "topics:=['valve_command']",
                    env=isolated_env(ros_node.domain_id), log=log)
    topic = pamplate_topics.VALVE_COMMAND
    publisher = ros_node.create_publisher(
        topic.type, topic.name, QoSProfile(depth=BURST, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        assert wait_for(lambda: publisher.get_subscription_count() > 0, timeout=60, spin=ros_node.spin_for), \
            log.read_text()
        ros_node.spin_for(1.0)  # discovery done on both sides
        os.killpg(process.pid, signal.SIGSTOP)
        for sequence in range(BURST):
            publisher.publish(topic.type(sequence=sequence, valve_x=5.0, valve_y=5.0))
        ros_node.spin_for(0.5)
        os.killpg(process.pid, signal.SIGCONT)
        wait_for(lambda: len(_sequences_in_stream(bag / "bag.mcap")) >= BURST, timeout=60, interval=0.2,
                 spin=ros_node.spin_for)
    finally:
        os.killpg(process.pid, signal.SIGCONT)
        assert stop(process) == 0, log.read_text()
    recorded = _sequences_in_stream(bag / "bag.mcap")
    assert len(recorded) == BURST, f"{BURST - len(recorded)} of {BURST} lost"
