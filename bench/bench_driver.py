"""Driver benchmark: decode cost per frame, sustained sensor rate, the latency from a
sensor frame written to the pty to its Touchscreen message arriving at a subscriber,
and the closed loop through the hardware path.

For the rate and latency the bench plays the Arduino itself on a pty (HELLO when the
port opens, then SENSOR frames whose x_raw counts them, so each message is matched to
its frame), starts the real driver node as ``ros2 run`` would, and subscribes to the
touchscreen topic. For the closed loop it runs ``emulated_arduino`` (plant model),
``driver`` and ``controller`` as processes, puts the ball down off centre and records
how the controller brings it back. The numbers depend on the machine's load.
Run:  source scripts/env.sh && python bench/bench_driver.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import statistics
import subprocess
import tempfile
import time
import tty
from pathlib import Path

import pamplate_topics as topics
import rclpy
from ament_index_python.packages import get_package_prefix
from pamplate_driver.driver_node import DIAGNOSTICS_NAME

from pamplate_driver import protocol as p

FRAMES = 20000


def decode_cost() -> tuple[float, float, float, float]:
    """[us] per sensor frame: its CRC alone, encode, decode_packet, the streaming decoder on 4 KiB reads."""
    frame = p.Sensor(123456, 124456, 124856, 600, 400, 620, 3, -12, 40, 3, 120, -80, 16390, 77)
    body = bytes(38)
    start = time.perf_counter()
    for _ in range(FRAMES):
        p.crc16(body)
    crc = (time.perf_counter() - start) / FRAMES * 1e6
    start = time.perf_counter()
    wires = [p.encode(frame, k) for k in range(FRAMES)]
    encode = (time.perf_counter() - start) / FRAMES * 1e6
    start = time.perf_counter()
    for wire in wires:
        p.decode_packet(wire[:-1])
    packet = (time.perf_counter() - start) / FRAMES * 1e6
    stream = b"".join(wires)
    decoder = p.StreamDecoder()
    start = time.perf_counter()
    count = sum(len(list(decoder.feed(stream[i : i + 4096]))) for i in range(0, len(stream), 4096))
    streaming = (time.perf_counter() - start) / count * 1e6
    return crc, encode, packet, streaming


class FakeBoard:
    """A minimal board on a pty: HELLO when opened, then numbered SENSOR frames."""

    def __init__(self, link: Path) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        link.symlink_to(os.ttyname(slave))
        os.close(slave)
        self.sequence = 0

    def wait_for_open(self, timeout: float) -> None:
        poll = select.poll()
        poll.register(self.master, select.POLLIN)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            events = dict(poll.poll(50)).get(self.master, 0)
            if not events & select.POLLHUP:
                return
            time.sleep(0.05)
        raise TimeoutError("the driver never opened the port")

    def send(self, frame: p.Frame) -> None:
        os.write(self.master, p.encode(frame, self.sequence))
        self.sequence += 1

    def drain(self) -> None:
        while select.select([self.master], [], [], 0)[0]:
            try:
                os.read(self.master, 4096)
            except OSError:
                return


def run_rate(board: FakeBoard, node, received: dict, rate: float, seconds: float) -> dict:
    written: dict[int, float] = {}
    received.clear()
    period = 1.0 / rate
    start = next_time = time.monotonic()
    k = 0
    while next_time - start < seconds:
        now = time.monotonic()
        if now >= next_time:
            t_us = int(now * 1e6) & 0xFFFFFFFF
            written[k % 1024] = now
            board.send(p.Sensor(t_us, t_us + 1000, t_us + 1400, k % 1024, 500, 600, 3, 0, 0, 0, 0, 0, 16384, 0))
            k += 1
            next_time += period
        rclpy.spin_once(node, timeout_sec=max(0.0, min(next_time - time.monotonic(), 0.002)))
        board.drain()
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    latencies = [(t - written[x]) * 1e3 for x, t in received.items() if x in written]
    latencies.sort()
    return {
        "rate": rate,
        "written": k / seconds,
        "received": len(latencies) / seconds,
        "median": statistics.median(latencies),
        "p99": latencies[int(0.99 * (len(latencies) - 1))],
        "max": latencies[-1],
    }


def executable(package: str, name: str) -> str:
    return str(Path(get_package_prefix(package)) / "lib" / package / name)


def closed_loop(node, env: dict, tmp: Path, place=(0.03, -0.02), seconds: float = 8.0) -> dict:
    """Controller -> driver -> emulated Arduino -> driver -> controller; the ball put down at ``place``."""
    touch, modes, diagnostics = [], [], []
    node.create_subscription(topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name,
                             lambda m: touch.append((time.monotonic(), m)), topics.TOUCHSCREEN.qos)
    node.create_subscription(topics.CONTROLLER_STATUS.type, topics.CONTROLLER_STATUS.name,
                             lambda m: modes.append(m.mode), topics.CONTROLLER_STATUS.qos)
    node.create_subscription(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name, diagnostics.append,
                             topics.DIAGNOSTICS.qos)
    link = tmp / "ttyLOOP"
    quiet = {"env": env, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "start_new_session": True}
    emulator = subprocess.Popen([executable("pamplate_sim", "emulated_arduino"), "--link", str(link),
                                 "--seed", "7", "--faults", "-"], stdin=subprocess.PIPE, text=True, **quiet)
    processes = [emulator]
    try:
        while not link.exists():
            time.sleep(0.05)
        processes.append(subprocess.Popen([executable("pamplate_driver", "driver"), "--ros-args",
                                           "-p", f"serial.port:={link}"], **quiet))
        processes.append(subprocess.Popen([executable("pamplate_control", "controller")], **quiet))
        deadline = time.monotonic() + 60
        while not (len(modes) > 40 and all(m == 1 for m in modes[-40:])) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.01)
        emulator.stdin.write(f"place {place[0]} {place[1]}\n")
        emulator.stdin.flush()
        placed = time.monotonic()
        while time.monotonic() < placed + seconds:
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        for process in reversed(processes):
            os.killpg(process.pid, signal.SIGINT)
            process.wait(10)
    after = [(t - placed, m) for t, m in touch if t > placed]
    error = [math.hypot(m.x, m.y) if m.touching else math.inf for _, m in after]
    outside = [t for (t, _), e in zip(after, error, strict=True) if e >= 0.005]
    last = [e for (t, _), e in zip(after, error, strict=True) if t > seconds - 3.0]
    # /diagnostics carries the controller's report too: the driver's is the one with the link
    driver = [s for msg in diagnostics for s in msg.status if s.name == DIAGNOSTICS_NAME]
    values = {kv.key: kv.value for kv in driver[-1].values} if driver else {}
    return {"settling": outside[-1] if outside else math.nan, "displaced": max(error, default=math.nan),
            "rms": math.sqrt(sum(e * e for e in last) / len(last)), "max": max(last),
            "on_plate": all(m.touching for _, m in after), "overruns": values.get("firmware loop overruns", "?")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="per rate (at most 1000 frames are matched)")
    args = parser.parse_args()

    crc, encode, packet, streaming = decode_cost()
    print("| sensor frame (42 bytes) | us per frame | frames/s on one core |")
    print("| --- | --- | --- |")
    for name, cost in (("CRC-16 of the packet (crc library)", crc), ("encode", encode), ("decode_packet", packet),
                       ("StreamDecoder.feed", streaming)):
        print(f"| {name} | {cost:.1f} | {1e6 / cost:,.0f} |")
    print()

    domain = str(os.getpid() % 40 + 50)
    env = dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    with tempfile.TemporaryDirectory() as tmp:
        link = Path(tmp) / "ttyBENCH"
        board = FakeBoard(link)
        driver_exe = Path(get_package_prefix("pamplate_driver")) / "lib" / "pamplate_driver" / "driver"
        driver = subprocess.Popen([str(driver_exe), "--ros-args", "-p", f"serial.port:={link}",
                                   "-p", "serial.silence_timeout:=5.0"],
                                  env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        rclpy.init(domain_id=int(domain))
        node = rclpy.create_node("bench_driver_probe")
        received: dict[int, float] = {}
        node.create_subscription(topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name,
                                 lambda m: received.setdefault(m.x_raw, time.monotonic()), topics.TOUCHSCREEN.qos)
        try:
            board.wait_for_open(30)
            time.sleep(0.2)
            board.send(p.Hello(p.PROTOCOL_VERSION, 1, 0, 0, 2, 5000, 100, 100, b"bench"))
            deadline = time.monotonic() + 30
            while not received and time.monotonic() < deadline:  # until the graph is connected
                board.send(p.Sensor(0, 1000, 1400, 1023, 500, 600, 3, 0, 0, 0, 0, 0, 16384, 0))
                rclpy.spin_once(node, timeout_sec=0.005)
                board.drain()
            rows = [run_rate(board, node, received, rate, min(args.seconds, 1000 / rate))
                    for rate in (200.0, 500.0, 1000.0)]
        finally:
            os.killpg(driver.pid, signal.SIGINT)
            driver.wait(10)
        try:
            loop = closed_loop(node, env, Path(tmp))
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
    print("| frames written [Hz] | messages received [Hz] | latency median [ms] | p99 [ms] | max [ms] |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['written']:.0f} | {r['received']:.0f} | {r['median']:.2f} | {r['p99']:.2f} | {r['max']:.2f} |")
    print()
    print("| closed loop through the driver (ball put down at 30, -20 mm) | |")
    print("| --- | --- |")
    print(f"| largest distance from the centre seen [mm] | {loop['displaced'] * 1e3:.1f} |")
    print(f"| settling to 5 mm of the centre (last time outside) [s] | {loop['settling']:.2f} |")
    print(f"| distance from the centre, last 3 s: RMS / max [mm] | {loop['rms'] * 1e3:.2f} / {loop['max'] * 1e3:.2f} |")
    print(f"| ball stayed on the plate | {'yes' if loop['on_plate'] else 'no'} |")
    print(f"| emulator cycles late by more than a period | {loop['overruns']} |")


if __name__ == "__main__":
    main()
