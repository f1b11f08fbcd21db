"""Start-up, scheduling and spinning shared by the pamplate nodes (rclpy wiring only)."""

import contextlib
import gc
import os
import signal
import struct
import sys
import threading

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.signals import SignalHandlerOptions

from pamplate_runtime import dds
from pamplate_runtime.config import NODE_PARAMETERS, Range
from pamplate_runtime.cpu_budget import CpuBudget
from pamplate_runtime.parameters import check_given_parameters, declare, installed_config
from pamplate_runtime.params_files import params_file_paths, read_params_file

#: The real-time parameters of the nodes on the control path (simulator, driver, controller).
REALTIME_PRIORITY, CPU_WAKEUP_LATENCY = NODE_PARAMETERS
#: Linux PM QoS: a request (microseconds, s32) holds while the file stays open.
PM_QOS_DEVICE = "/dev/cpu_dma_latency"
#: What rclpy raises for a value outside a declared parameter's range or type.
BAD_DECLARATION = (InvalidParameterValueException, InvalidParameterTypeException)
#: What rclpy.init raises when rcl refuses the arguments (a params file it cannot parse).
RCLError = rclpy_implementation.RCLError

_stop = threading.Event()
#: Set while ``make_node`` builds the node: a signal then ends the start-up at once (a
#: controller's design took 14 s beside two CPU hogs, longer than a 10 s stop timeout).
_starting = threading.Event()


def _on_signal(*_) -> None:
    _stop.set()
    if _starting.is_set():
        raise KeyboardInterrupt  # nothing commanded yet: no safe state to publish


def init_with_python_signals(args=None) -> None:
    """``rclpy.init`` with SIGINT/SIGTERM only recorded, acted on by :func:`spin`.

    rclpy's handler shuts the context down in the middle of whatever callback runs, and
    an exception raised inside rclpy's C++ ``take`` comes out as a RuntimeError; either
    way Ctrl-C exited 1 without the node's clean-up. Here a signal only sets a flag:
    the spin loop ends between two callbacks, the context still valid, so ``main`` can
    publish its safe state and exit 0 (while :func:`run` builds the node, a signal ends
    the start-up at once, exit 0). The participant is kept off DDS shared memory
    (:mod:`pamplate_runtime.dds`: a tool joining the graph stalled every publisher).
    """
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, _on_signal)
    changes, transports = dds.udp_only(os.environ, installed_config("pamplate_runtime", "fastdds_loopback.xml"))
    os.environ.update(changes)  # read by rmw_fastrtps when rclpy.init creates the participant
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    logger = rclpy.logging.get_logger("pamplate_runtime")
    logger.info(transports)
    if dds.PROFILES[0] in changes:
        warning = dds.receive_buffer_warning(int(dds.RMEM_MAX.read_text()))
        if warning:
            logger.warning(warning)


def stop_requested() -> bool:
    return _stop.is_set()


def declare_realtime_parameters(node, defaults: dict) -> None:
    """Declare ``realtime_priority`` and ``cpu_wakeup_latency``, taking their defaults out of
    ``defaults`` (the node's YAML)."""
    declare(
        node,
        REALTIME_PRIORITY,
        defaults.pop(REALTIME_PRIORITY),
        "SCHED_FIFO priority (1-99) of every thread of the node, as ros2_control's thread_priority; "
        "0 = normal scheduling. Needs root or an rtprio limit (docs/control.md); without it: a warning",
        read_only=True,
        bounds=Range(0, 99),
    )
    declare(
        node,
        CPU_WAKEUP_LATENCY,
        float(defaults.pop(CPU_WAKEUP_LATENCY)),
        "longest time an idle CPU may take to wake up while the node runs (Linux PM QoS, "
        f"{PM_QOS_DEVICE}, as cyclictest does); 0 = idle CPUs poll instead of sleeping, negative = no "
        "request. Needs write access to the device (docs/control.md); without it: a warning",
        "s",
        read_only=True,
        bounds=Range(-1.0, 1.0),
    )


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


def give_up_realtime_priority(node, share: float, seconds: float) -> None:
    """Every thread back to normal scheduling: the loop overran (:mod:`pamplate_runtime.cpu_budget`)."""
    for thread in os.listdir("/proc/self/task"):
        with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
            os.sched_setscheduler(int(thread), os.SCHED_OTHER, os.sched_param(0))
    node.get_logger().error(
        f"{REALTIME_PRIORITY} given up: the node used {share:.0%} of a core for {seconds:g} s "
        "(its loop cannot keep up; at real-time priority it would starve the machine): normal scheduling"
    )


@contextlib.contextmanager
def cpu_wakeup_latency(node, limit: float):
    """Hold a PM QoS request for at most ``limit`` [s] of CPU wake-up latency while the block
    runs. A sleeping CPU (a deep C-state, or a halted virtual CPU) takes up to
    milliseconds to wake up and comes back with cold caches: the timer fires late and
    the callback runs slow. The kernel drops the request when the file is closed, also
    when the process dies.
    """
    if limit < 0:
        node.get_logger().info(f"no CPU wake-up latency request ({CPU_WAKEUP_LATENCY} {limit:g})")
        yield
        return
    try:
        device = os.open(PM_QOS_DEVICE, os.O_WRONLY)
    except OSError as error:
        node.get_logger().warning(f"{CPU_WAKEUP_LATENCY} {limit:g} not granted ({error.strerror}): kernel default")
        yield
        return
    try:
        os.write(device, struct.pack("i", round(limit * 1e6)))
        node.get_logger().info(f"CPU wake-up latency held at {limit * 1e6:.0f} us")
        yield
    finally:
        os.close(device)


def keep_startup_objects_out_of_gc(node) -> None:
    """Move everything built so far (modules, the node, its designs) out of the garbage
    collector's reach. A full pass over them took 33 ms in the controller (131 000
    objects): six missed periods whenever Python decided to run one; now it only looks at
    what was made since."""
    gc.collect()
    gc.freeze()
    node.get_logger().info(f"{gc.get_freeze_count()} start-up objects kept out of garbage collection")


def spin(node, step=None) -> None:
    """Spin ``node`` until a signal (or shutdown); ``step()``, if given, runs between polls.

    rclpy's EventsExecutor (C++, timers on their own thread): the SingleThreadedExecutor
    rebuilds its wait set in Python on every wake-up, and with it the simulator (1 kHz
    poll) used 63 % of a core instead of 33 %. The wait is bounded (0.1 s) so
    that a signal is seen even when nothing wakes the executor, e.g. on simulated time
    once ``/clock`` has stopped. A real-time process that stays busier than its CPU
    budget gives its priority up, so that an overrunning loop cannot wedge the machine.
    """
    executor = EventsExecutor()
    executor.add_node(node)
    budget = CpuBudget() if os.sched_getscheduler(0) == os.SCHED_FIFO else None
    try:
        while rclpy.ok() and not _stop.is_set():
            if step is None:
                executor.spin_once(timeout_sec=0.1)
            else:
                step()
                executor.spin_once(timeout_sec=0.0)
            if budget is not None and (share := budget.overrun()) is not None:
                give_up_realtime_priority(node, share, budget.window * budget.windows)
                budget = None
    finally:
        executor.remove_node(node)


def _refuse(name: str, reason: str, error: Exception) -> None:
    """Say why the node cannot start, in one line, and exit 2."""
    print(f"{name}: {reason}: {str(error).splitlines()[0] if str(error) else repr(error)}", file=sys.stderr)
    rclpy.try_shutdown()
    sys.exit(2)


def run(name: str, make_node, args=None, before_destroy=None, step=None, start_errors=(ValueError,)) -> None:
    """The ``main`` of a node: init, build, spin until a signal, clean up.

    A params file that is missing or not a parameters file, a ``start_errors`` exception
    while building (a ValueError is a bad parameter), a value outside its parameter's
    declared range or type, a parameter given that the node does not declare or a file
    without a section for it (pamplate_runtime.params_files) is said in one line with the
    node's name, exit 2.
    ``before_destroy(node)`` runs before the node is destroyed, the context still valid
    unless something else shut it down (a safe state: neutral valves). ``step(node)``
    returns what :func:`spin` runs between polls, or None. The objects of the start-up
    are frozen out of garbage collection. A node that declared the real-time parameters
    runs with them, unless it never blocks.
    """
    argv = sys.argv if args is None else list(args)
    try:
        for path in params_file_paths(argv):  # rcl's own refusal is a traceback
            read_params_file(path)
        init_with_python_signals(args)
    except (ValueError, RCLError) as error:
        _refuse(name, "bad parameter", error)
    _starting.set()
    try:
        node = make_node()
        check_given_parameters(node, argv)
    except KeyboardInterrupt:  # a signal during the start-up
        rclpy.try_shutdown()
        return
    except (*start_errors, *BAD_DECLARATION) as error:
        _refuse(name, "bad parameter" if isinstance(error, (ValueError, *BAD_DECLARATION)) else "cannot start", error)
    finally:
        _starting.clear()
    between_polls = None if step is None else step(node)
    keep_startup_objects_out_of_gc(node)
    latency = contextlib.nullcontext()
    if node.has_parameter(REALTIME_PRIORITY):
        if between_polls:
            # A loop that never blocks must not run above everything else, nor keep CPUs awake.
            node.get_logger().info("never blocks: normal scheduling, no CPU wake-up latency request")
        else:
            use_realtime_priority(node, node.get_parameter(REALTIME_PRIORITY).value)
            latency = cpu_wakeup_latency(node, node.get_parameter(CPU_WAKEUP_LATENCY).value)
    try:
        with latency:
            spin(node, between_polls)
    except ExternalShutdownException:
        pass
    finally:
        if before_destroy is not None:
            before_destroy(node)
        node.destroy_node()
        rclpy.try_shutdown()
