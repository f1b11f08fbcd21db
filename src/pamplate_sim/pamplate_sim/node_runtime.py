"""Start-up, scheduling and spinning shared by the pamplate nodes (rclpy wiring only)."""

import os
import signal
import sys
import threading

import rclpy
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions

#: The parameter of the nodes on the control path (simulator, driver, controller).
REALTIME_PRIORITY = "realtime_priority"

_stop = threading.Event()


def init_with_python_signals(args=None) -> None:
    """``rclpy.init`` with SIGINT/SIGTERM only recorded, acted on by :func:`spin`.

    rclpy's handler shuts the context down in the middle of whatever callback runs, and
    an exception raised inside rclpy's C++ ``take`` comes out as a RuntimeError; either
    way Ctrl-C exited 1 without the node's clean-up. Here a signal only sets a flag:
    the spin loop ends between two callbacks, the context still valid, so ``main`` can
    publish its safe state and exit 0.
    """
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: _stop.set())
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def stop_requested() -> bool:
    return _stop.is_set()


def declare_realtime_priority(node, default: int) -> int:
    """Declare ``realtime_priority``: SCHED_FIFO priority of the node's threads, 0 = normal."""
    descriptor = ParameterDescriptor(
        description="SCHED_FIFO priority (1-99) of every thread of the node, as ros2_control's thread_priority; "
        "0 = normal scheduling. Needs root or an rtprio limit (docs/control.md); without it: a warning",
        read_only=True,
        integer_range=[IntegerRange(from_value=0, to_value=99, step=1)],
    )
    return node.declare_parameter(REALTIME_PRIORITY, default, descriptor).value


def use_realtime_priority(node, priority: int) -> None:
    """SCHED_FIFO at ``priority`` for every thread of the process (DDS's receive
    threads, the driver's serial reader) and, inherited, the ones started later (the
    executor's timer thread): the loop then preempts every normally scheduled process
    (the recorder, a plotting tool, a compiler) instead of sharing the cores with them.
    """
    if priority <= 0:
        node.get_logger().info(f"normal scheduling ({REALTIME_PRIORITY} 0)")
        return
    try:
        for thread in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(thread), os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        node.get_logger().warning(
            f"{REALTIME_PRIORITY} {priority} not granted (no root, no rtprio limit): normal scheduling"
        )
        return
    node.get_logger().info(f"real-time scheduling: SCHED_FIFO priority {priority}")


def spin(node, step=None) -> None:
    """Spin ``node`` until a signal (or shutdown); ``step()``, if given, runs between polls.

    rclpy's EventsExecutor (C++, timers on their own thread): the SingleThreadedExecutor
    rebuilds its wait set in Python on every wake-up, and with it the simulator (1 kHz
    poll) used 63 % of a core instead of 33 %. The wait is bounded (0.1 s) so
    that a signal is seen even when nothing wakes the executor, e.g. on simulated time
    once ``/clock`` has stopped.
    """
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not _stop.is_set():
            if step is None:
                executor.spin_once(timeout_sec=0.1)
            else:
                step()
                executor.spin_once(timeout_sec=0.0)
    finally:
        executor.remove_node(node)


def run(name: str, make_node, args=None, before_destroy=None, step=None, start_errors=(ValueError,)) -> None:
    """The ``main`` of a node: init, build, spin until a signal, clean up.

    A ``start_errors`` exception while building (a ValueError is a bad parameter) is
    said with the node's name, exit 2.
    ``before_destroy(node)`` runs before the node is destroyed, the context still valid
    unless something else shut it down (a safe state: neutral valves). ``step(node)``
    returns what :func:`spin` runs between polls, or None. A node that declared
    ``realtime_priority`` runs at it.
    """
    init_with_python_signals(args)
    try:
        node = make_node()
    except start_errors as error:
        reason = "bad parameter" if isinstance(error, ValueError) else "cannot start"
        print(f"{name}: {reason}: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    between_polls = None if step is None else step(node)
    if node.has_parameter(REALTIME_PRIORITY):
        # A loop that never blocks (between_polls) must not run above everything else.
        use_realtime_priority(node, 0 if between_polls else node.get_parameter(REALTIME_PRIORITY).value)
    try:
        spin(node, between_polls)
    except ExternalShutdownException:
        pass
    finally:
        if before_destroy is not None:
            before_destroy(node)
        node.destroy_node()
        rclpy.try_shutdown()
