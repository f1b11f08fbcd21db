"""The driver's command-line tools behave like tools: ``driver --help`` answers without
starting a node, a driver without a board says so (once, not per retry), and the
emulated Arduino runs as a background job, with stdin closed or a terminal it does not
own, and removes its symlink when terminated."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ros_processes import executable, isolated_env, next_domain, start, stop, wait_for

EMULATOR = str(executable("pamplate_sim", "emulated_arduino"))

#: Runs EMULATOR as a background job of a terminal: a session of its own with a pty as its
#: controlling terminal, the job in its own process group (not the terminal's foreground),
#: stdin on the terminal, as ``emulated_arduino ... &`` in an interactive shell.
BACKGROUND_JOB = r"""
import fcntl, os, select, subprocess, sys, termios
master, slave = os.openpty()
os.setsid()
fcntl.ioctl(slave, termios.TIOCSCTTY, 0)
job = subprocess.Popen(sys.argv[1:], stdin=slave, stdout=slave, stderr=slave, process_group=0)
print(job.pid, flush=True)
while job.poll() is None:
    if select.select([master], [], [], 0.2)[0]:
        os.read(master, 4096)
sys.exit(job.returncode)
"""


def state(pid: int) -> str:
    """The process's state letter (R, S, T for stopped ...)."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


def test_driver_help_prints_usage_and_starts_nothing():
    result = subprocess.run([str(executable("pamplate_driver", "driver")), "--help"], capture_output=True, text=True,
                            env=isolated_env(next_domain()), timeout=60)
    assert result.returncode == 0, result.stderr
    assert "usage: driver" in result.stdout and "--ros-args" in result.stdout
    assert "opening" not in result.stdout + result.stderr  # no node came up


def test_driver_without_a_board_warns_once_not_per_retry(tmp_path):
    log = tmp_path / "driver.log"
    port = tmp_path / "no-board"
    process = start("pamplate_driver", "driver", "--ros-args", "-p", f"serial.port:={port}",
                    "-p", "serial.reconnect_period:=0.1", env=isolated_env(next_domain()), log=log)
    try:
        assert wait_for(lambda: "not open" in log.read_text(), timeout=30), log.read_text()
        time.sleep(2.0)  # 20 more attempts
    finally:
        assert stop(process) == 0
    warnings = [line for line in log.read_text().splitlines() if f"port {port} not open" in line]
    assert len(warnings) == 1, warnings
    assert "No such file" in warnings[0] and "retrying every 0.1 s" in warnings[0]


@pytest.mark.parametrize("stdin", ["devnull", "closed"])
def test_emulator_runs_without_stdin_and_removes_its_link_on_sigterm(tmp_path, stdin):
    link = tmp_path / "ttyEMU"
    command = [EMULATOR, "--link", str(link)]
    if stdin == "closed":
        command = ["sh", "-c", 'exec "$0" "$@" 0<&-', *command]
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, env=isolated_env(next_domain()), start_new_session=True)
    try:
        assert wait_for(link.is_symlink, timeout=30), process.stderr.read() if process.poll() is not None else ""
        time.sleep(1.0)
        assert process.poll() is None, process.stderr.read()
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert not link.is_symlink()


def test_emulator_runs_as_a_background_job_of_a_terminal(tmp_path):
    link = tmp_path / "ttyEMU"
    shell = subprocess.Popen([sys.executable, "-c", BACKGROUND_JOB, EMULATOR, "--link", str(link)],
                             stdout=subprocess.PIPE, text=True, env=isolated_env(next_domain()))
    job = int(shell.stdout.readline())
    try:
        assert wait_for(link.is_symlink, timeout=30)
        time.sleep(1.5)  # a read of the terminal from the background would have stopped it by now
        assert state(job) != "T", "stopped: it read the terminal from the background (SIGTTIN)"
        assert shell.poll() is None
        subprocess.run(["kill", "-TERM", str(job)], check=True)
        assert shell.wait(timeout=10) == 0
    finally:
        if shell.poll() is None:
            subprocess.run(["kill", "-KILL", str(job)], check=False)
            shell.wait()
    assert not link.is_symlink()
