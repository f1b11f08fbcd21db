"""The launcher's process management, with small stand-in processes (no ROS needed).

Prefixed logs, stop in the given order with a bounded wait then a kill, a dead
process reported with its reason, and no process outliving a killed launcher.
"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from pamplate_bringup.processes import Supervisor, describe_exit, node_environment
from ros_processes import alive, wait_for

#: A stand-in node: prints, and on SIGINT notes its name in a file and exits 0 after a moment.
NODE = textwrap.dedent("""
    import signal, sys, time
    name, notes = sys.argv[1], sys.argv[2]
    def stop(*_):
        with open(notes, "a") as f:
            f.write(f"{name} {time.monotonic()}\\n")
        time.sleep(0.2)
        sys.exit(0)
    signal.signal(signal.SIGINT, stop)
    print(f"hello from {name}", flush=True)
    print("second line", file=sys.stderr, flush=True)
    while True:
        time.sleep(0.05)
""")
STUBBORN = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"


@pytest.fixture
def supervisor(tmp_path):
    out = io.StringIO()
    sup = Supervisor(out=out, log_dir=tmp_path, stop_timeout=5.0)
    yield sup
    sup.kill_all()


def test_log_lines_are_prefixed_with_the_node_name(supervisor, tmp_path):
    supervisor.start("alpha", [sys.executable, "-c", NODE, "alpha", str(tmp_path / "notes")], os.environ)
    assert wait_for(lambda: "[alpha] second line" in supervisor.out.getvalue(), timeout=20)
    supervisor.stop(["alpha"])
    lines = supervisor.out.getvalue().splitlines()
    assert "[alpha] hello from alpha" in lines
    assert "[alpha] second line" in lines
    assert "hello from alpha" in (tmp_path / "alpha.log").read_text()


def test_stop_goes_in_order_one_after_the_other(supervisor, tmp_path):
    notes = tmp_path / "notes"
    names = ("driver", "reference", "controller")
    processes = [supervisor.start(n, [sys.executable, "-c", NODE, n, str(notes)], os.environ)
                 for n in names]
    greeted = lambda: all(f"[{n}] hello from {n}" in supervisor.out.getvalue() for n in names)  # noqa: E731
    assert wait_for(greeted, timeout=20)
    results = supervisor.stop(["controller", "reference", "driver"])
    assert [r.name for r in results] == ["controller", "reference", "driver"]
    assert all(r.code == 0 and not r.killed for r in results)
    entries = [line.split() for line in notes.read_text().splitlines()]
    assert [name for name, _ in entries] == ["controller", "reference", "driver"]
    times = [float(t) for _, t in entries]
    # Each got its SIGINT only after the one before had exited (each takes 0.2 s to stop).
    assert times[1] - times[0] >= 0.2 and times[2] - times[1] >= 0.2
    assert not any(alive(p.pid) for p in processes)


def test_a_process_ignoring_sigint_is_killed_after_the_bounded_wait(tmp_path):
    supervisor = Supervisor(out=io.StringIO(), stop_timeout=0.5)
    process = supervisor.start("stubborn", [sys.executable, "-c", STUBBORN], os.environ)
    assert wait_for(lambda: "[stubborn] up" in supervisor.out.getvalue(), timeout=20)
    started = time.monotonic()
    (result,) = supervisor.stop(["stubborn"])
    assert result.killed and result.code == -signal.SIGKILL
    assert time.monotonic() - started < 3.0
    assert not alive(process.pid)
    assert "stopped stubborn: killed after" in supervisor.out.getvalue()


def test_a_dead_process_is_noticed_with_its_reason(supervisor):
    supervisor.start("crasher", [sys.executable, "-c", "print('bad parameter: rate', flush=True); raise SystemExit(3)"],
                     os.environ)
    assert wait_for(lambda: supervisor.exited(), timeout=20)
    (dead,) = supervisor.exited()
    dead.finish()
    assert dead.name == "crasher" and describe_exit(dead.poll()) == "exit code 3"
    assert "bad parameter: rate" in dead.tail
    assert describe_exit(-signal.SIGKILL) == "killed by SIGKILL"


def test_nodes_die_with_a_killed_launcher(tmp_path):
    """Even a SIGKILLed launcher leaves nothing behind: its nodes get SIGTERM from the kernel."""
    script = textwrap.dedent("""
        import os, sys, time
        from pamplate_bringup.processes import Supervisor
        sup = Supervisor()
        child = sup.start("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"], os.environ)
        print("child", child.pid, flush=True)
        time.sleep(60)
    """)
    launcher = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                                start_new_session=True)
    try:
        line = ""
        while not line.startswith("child"):
            line = launcher.stdout.readline()
            assert line, "the stand-in launcher ended early"
        child = int(line.split()[1])
        assert alive(child)
        os.killpg(launcher.pid, signal.SIGKILL)
        launcher.wait(timeout=10)
        assert wait_for(lambda: not alive(child), timeout=10), f"pid {child} outlived its launcher"
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
            launcher.wait()


def test_discovery_stays_on_loopback_unless_the_user_widens_it():
    assert node_environment({})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert node_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
