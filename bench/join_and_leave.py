#!/usr/bin/env python3
"""One participant joining the graph as a ROS tool does, and leaving: ``echo`` waits for
one ``touchscreen`` message (``ros2 topic echo --once``), ``param`` reads a parameter of
the simulator (``ros2 param get``), ``service`` lists the controller's parameters (a
``ros2 service call``). Exit 0 when answered within ``--timeout``, 1 otherwise.
Fast DDS defaults, as a user's shell has them (shared memory included).

Run:  python bench/join_and_leave.py echo|param|service [--timeout 10]
"""

from __future__ import annotations

import argparse
import sys
import time

import pamplate_topics as topics
import rclpy
from rcl_interfaces.srv import GetParameters, ListParameters

#: What ``param`` and ``service`` ask: (type, service name, request).
CALLS = {
    "param": (GetParameters, "simulator/get_parameters", lambda: GetParameters.Request(names=["real_time_factor"])),
    "service": (ListParameters, "controller/list_parameters", ListParameters.Request),
}
KINDS = ("echo", *CALLS)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("kind", choices=KINDS)
    parser.add_argument("--timeout", type=float, default=10.0, help="[s] give up after")
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("join_and_leave")
    answered = []
    deadline = time.monotonic() + args.timeout  # one for the discovery and the answer together
    if args.kind == "echo":
        touch = topics.TOUCHSCREEN
        node.create_subscription(touch.type, touch.name, answered.append, touch.qos)
    else:
        service_type, service, request = CALLS[args.kind]
        client = node.create_client(service_type, service)
        if client.wait_for_service(timeout_sec=args.timeout):
            client.call_async(request()).add_done_callback(answered.append)
    while not answered and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    if not answered:
        print(f"join_and_leave {args.kind}: no answer within {args.timeout} s", file=sys.stderr)
    return 0 if answered else 1


if __name__ == "__main__":
    sys.exit(main())
