"""Start-up shared by the pamplate nodes (rclpy wiring only)."""

import signal

import rclpy
from rclpy.signals import SignalHandlerOptions


def init_with_python_signals(args=None) -> None:
    """``rclpy.init`` with Python's own SIGINT/SIGTERM handling.

    rclpy's handler shuts the context down in the middle of whatever callback is
    running, so a ``take`` or ``publish`` raises RuntimeError and Ctrl-C exits 1 without
    the node's clean-up. Python's handler raises KeyboardInterrupt between two
    bytecodes instead, which ``main`` catches while the context is still valid (so a
    node can still publish its safe state). The nodes' timers wake the executor often
    enough for the signal to be seen at once.
    """
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, signal.default_int_handler)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def spin(node) -> None:
    """``rclpy.spin`` that wakes at least every 0.1 s.

    With Python's signal handling a signal is acted on only when the executor's wait
    returns; on simulated time with no ``/clock`` arriving (the simulator already
    stopped) no timer would ever end that wait.
    """
    executor = rclpy.get_global_executor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
