"""Node processes the way ``ros2 run`` starts them, with prefixed logs and ordered stops.

No rclpy here. Each node runs in a session of its own so that a Ctrl-C in the
terminal reaches only the launcher, which then stops the nodes one by one in the
order it chooses; each node also gets SIGTERM if the launcher itself dies, so no
process outlives it.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from ament_index_python.packages import get_package_prefix

_PR_SET_PDEATHSIG = 1
_TAIL_LINES = 15
_libc = ctypes.CDLL(None, use_errno=True)  # loaded here: the child between fork and exec must not


def executable(package: str, name: str) -> Path:
    """``<prefix>/lib/<package>/<name>``, the file ``ros2 run package name`` executes."""
    return Path(get_package_prefix(package)) / "lib" / package / name


def node_environment(base: Mapping[str, str]) -> dict[str, str]:
    """The nodes' environment: DDS on loopback unless the user chose otherwise."""
    env = dict(base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"  # log lines arrive when they are written
    return env


def _die_with_parent() -> None:
    _libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def describe_exit(code: int) -> str:
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


@dataclass
class StopResult:
    name: str
    code: int
    killed: bool      # did not stop within the bounded wait and was killed
    seconds: float


class NodeProcess:
    """One running node: its output is read line by line and written prefixed."""

    def __init__(self, name: str, argv: Sequence[str], env: Mapping[str, str], out: TextIO,
                 out_lock: threading.Lock, log_file: Path | None = None):
        self.name = name
        self.tail: deque[str] = deque(maxlen=_TAIL_LINES)
        self.process = subprocess.Popen(
            list(argv), env=dict(env), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=_die_with_parent)
        self._log = log_file.open("w", encoding="utf-8") if log_file else None
        self._reader = threading.Thread(target=self._pump, args=(out, out_lock), daemon=True,
                                        name=f"log-{name}")
        self._reader.start()

    def _pump(self, out: TextIO, lock: threading.Lock) -> None:
        prefix = f"[{self.name}] "
        for raw in self.process.stdout:
            line = raw.decode("utf-8", errors="replace").rstrip("\n")
            self.tail.append(line)
            with lock:
                out.write(prefix + line + "\n")
                out.flush()
            if self._log:
                self._log.write(line + "\n")
                self._log.flush()

    @property
    def pid(self) -> int:
        return self.process.pid

    def poll(self) -> int | None:
        return self.process.poll()

    def signal(self, signum: int) -> None:
        try:
            os.killpg(self.process.pid, signum)
        except ProcessLookupError:
            pass  # already gone

    def stop(self, timeout: float) -> StopResult:
        """SIGINT (a Ctrl-C of its own), then SIGKILL if it is not gone within ``timeout``."""
        start = time.monotonic()
        killed = False
        if self.poll() is None:
            self.signal(signal.SIGINT)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                killed = True
        self.signal(signal.SIGKILL)  # the whole session: nothing of it may stay behind
        self.process.wait()
        self.finish()
        return StopResult(self.name, self.process.returncode, killed, time.monotonic() - start)

    def finish(self) -> None:
        """Wait for the last log lines of an exited process."""
        self._reader.join(timeout=2.0)
        if self._log:
            self._log.close()
            self._log = None


class Supervisor:
    """Starts node processes, notices one dying, stops all in a given order."""

    def __init__(self, out: TextIO = sys.stdout, log_dir: Path | None = None, stop_timeout: float = 10.0):
        self.out = out
        self.log_dir = log_dir
        self.stop_timeout = stop_timeout
        self.processes: dict[str, NodeProcess] = {}
        self._lock = threading.Lock()

    def say(self, text: str) -> None:
        with self._lock:
            self.out.write(f"[launch] {text}\n")
            self.out.flush()

    def start(self, name: str, argv: Sequence[str], env: Mapping[str, str]) -> NodeProcess:
        if name in self.processes:
            raise ValueError(f"a process named {name!r} is already running")
        log = self.log_dir / f"{name}.log" if self.log_dir else None
        process = NodeProcess(name, argv, env, self.out, self._lock, log)
        self.processes[name] = process
        self.say(f"started {name} (pid {process.pid}): {' '.join(argv)}")
        return process

    def exited(self) -> list[NodeProcess]:
        return [p for p in self.processes.values() if p.poll() is not None]

    def stop(self, order: Sequence[str]) -> list[StopResult]:
        """Stop the named processes one after the other, then any not named."""
        names = [n for n in order if n in self.processes]
        names += [n for n in self.processes if n not in names]
        results = []
        for name in names:
            result = self.processes[name].stop(self.stop_timeout)
            how = f"killed after {result.seconds:.1f} s" if result.killed else describe_exit(result.code)
            self.say(f"stopped {name}: {how}")
            results.append(result)
        return results

    def kill_all(self) -> None:
        for process in self.processes.values():
            process.signal(signal.SIGKILL)
