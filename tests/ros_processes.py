"""Start the project's executables the way ``ros2 run`` does, and stop them by pid.

``ros2 run PKG EXE`` looks the package prefix up in the ament index and executes
``<prefix>/lib/PKG/EXE``; the tests do exactly that (the ros2 CLI is not
installable from PyPI), so a test that passes here also passes for ``ros2 run``.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from ament_index_python.packages import get_package_prefix, get_package_share_directory

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"

_domains = itertools.count()
_held: list = []  # lock files of the domains handed out, oldest first
DOMAINS = 101
#: SCHED_FIFO priority of an emulated board's thread: a real board has a CPU of its own, and a starved
#: emulator falls silent (CI beside other work: 0.3 s, and the driver reconnected). Below the nodes' 50.
DEVICE_PRIORITY = 45

#: [wall s per simulated s] the slowest a lock-step graph (simulator ``lockstep``, the
#: other nodes ``use_sim_time``) may run before a wait counts as hung: measured about
#: 0.4 wall s per simulated s on an idle 2-core machine, 1 to 4 at load 12-20.
SLOWEST_LOCKSTEP = 5.0
#: [s] wall for the graph to come up: at load 20 on 2 cores one node's start-up (imports,
#: the controller's design) took 40-60 s.
STARTUP = 150.0
#: The launcher's arguments for a lock-step run of the whole graph.
LOCKSTEP_LAUNCH = ("--lockstep", "--startup-timeout", str(STARTUP))


def lockstep_timeout(simulated: float, startup: float = STARTUP + 30.0) -> float:
    """[s] wall: how long a lock-step run of ``simulated`` seconds (after ``startup``) may take."""
    return SLOWEST_LOCKSTEP * simulated + startup


def executable(package: str, name: str) -> Path:
    return Path(get_package_prefix(package)) / "lib" / package / name


def share(package: str) -> Path:
    return Path(get_package_share_directory(package))


def isolated_env(domain_id: int | None = None, **extra: str) -> dict[str, str]:
    """The environment with DDS held to loopback and a ROS domain of its own."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else next_domain())
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def next_domain() -> int:
    """A domain id per test graph that no other test run on this machine holds.

    Counted up from the session's ``ROS_DOMAIN_ID`` within 1..101 (above 101, DDS ports
    reach Linux's ephemeral range), skipping ids whose lock file another process holds:
    two test runs at once (CI beside a developer's run) never share a graph. The lock is
    held until :func:`release_domains_since` (the end of the test) or the process exits.
    """
    base = int(os.environ.get("ROS_DOMAIN_ID", "1"))
    for _ in range(DOMAINS):
        domain = (base - 1 + next(_domains)) % DOMAINS + 1
        lock = open(Path(tempfile.gettempdir()) / f"pamplate-ros-domain-{domain}.lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        _held.append(lock)
        return domain
    raise RuntimeError(f"all ROS domains 1..{DOMAINS} are held by other test runs")


def held_domains() -> int:
    return len(_held)


def release_domains_since(mark: int) -> None:
    """Release the domains handed out after ``held_domains()`` was ``mark``."""
    while len(_held) > mark:
        _held.pop().close()


def start(package: str, name: str, *args: str, env: dict[str, str], log: Path | None = None) -> subprocess.Popen:
    """Start ``lib/<package>/<name>`` in its own process group; output to ``log``."""
    out = open(log, "wb") if log else subprocess.DEVNULL
    try:
        return subprocess.Popen(
            [str(executable(package, name)), *args],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    finally:
        if log:
            out.close()


def stop(process: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT (as Ctrl-C), then SIGKILL after ``timeout``; returns the exit code."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode


def wait_for(condition, timeout: float, interval: float = 0.05, spin=None) -> bool:
    """Poll ``condition()`` (spinning ``spin`` between polls) until true or timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if spin is not None:
            spin(interval)
        else:
            time.sleep(interval)
        if condition():
            return True
    return condition()


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@contextlib.contextmanager
def node_in_own_context(make_node, domain_id: int):
    """``make_node(context=...)`` in an rclpy context of its own on ``domain_id``."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = make_node(context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def call_service(node, service_type, name: str, request, timeout: float):
    """Call ``name`` from ``node`` (a test probe with ``spin_for``) and return the response."""
    client = node.create_client(service_type, name)
    assert wait_for(client.service_is_ready, timeout, spin=node.spin_for), f"{name} not available"
    future = client.call_async(request)
    assert wait_for(future.done, timeout, spin=node.spin_for), f"{name} did not answer"
    return future.result()


def run_launch(ros_node, log: Path, simulated: float, *args: str) -> int:
    """``launch --lockstep ... args`` on ``ros_node``'s domain until it ends (``simulated``
    seconds of run, the wall-clock limit from :func:`lockstep_timeout`); its exit code."""
    launcher = start("pamplate_bringup", "launch", *LOCKSTEP_LAUNCH, *args, env=isolated_env(ros_node.domain_id),
                     log=log)
    try:
        assert wait_for(lambda: launcher.poll() is not None, timeout=lockstep_timeout(simulated),
                        spin=ros_node.spin_for)
    finally:
        code = stop(launcher)
    return code
