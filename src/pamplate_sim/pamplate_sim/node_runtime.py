"""Start-up and spinning shared by the pamplate nodes (rclpy wiring only)."""

import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions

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


def run(name: str, make_node, args=None, before_destroy=None) -> None:
    """The ``main`` of a node: init, build, spin until a signal, clean up.

    A ValueError while building is a bad parameter: said with the node's name, exit 2.
    ``before_destroy(node)`` runs while the context is still valid (a safe state).
    """
    init_with_python_signals(args)
    node = None
    try:
        node = make_node()
        spin(node)
    except ExternalShutdownException:
        pass
    except ValueError as error:
        print(f"{name}: bad parameter: {error}", file=sys.stderr)
        sys.exit(2)
    finally:
        if node is not None:
            if before_destroy is not None and rclpy.ok():
                before_destroy(node)
            node.destroy_node()
        rclpy.try_shutdown()
