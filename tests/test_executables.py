"""Every executable starts the way ``ros2 run <package> <executable>`` starts it.

The ament index gives the package prefix, ``lib/<package>/<executable>`` is run as a
separate process. Nodes must come up (their node name appears on the graph) and stop
cleanly on SIGINT (Ctrl-C) with exit code 0; command-line tools must answer ``--help``.
"""

import signal
import subprocess
import sys

import pytest
from ament_index_python.packages import get_package_prefix
from ros_processes import executable, isolated_env, start, stop, wait_for

#: (package, executable) -> node name it must show on the graph, or None for a CLI tool.
EXECUTABLES = {
    ("pamplate_sim", "simulator"): "simulator",
    ("pamplate_control", "controller"): "controller",
    ("pamplate_control", "reference"): "reference",
    ("pamplate_bringup", "recorder"): "recorder",
    ("pamplate_bringup", "launch"): None,
    ("pamplate_bringup", "report"): None,
    ("pamplate_bringup", "experiments"): None,
    ("pamplate_bringup", "identify"): None,
    ("pamplate_driver", "driver"): "driver",
    ("pamplate_sim", "emulated_arduino"): None,
    ("pamplate_driver", "calibrate"): None,
}

PACKAGES = ("pamplate_sim", "pamplate_control", "pamplate_driver", "pamplate_bringup")


def _installed():
    found = set()
    for package in PACKAGES:
        try:
            lib = executable(package, "x").parent
        except Exception:  # package not built (yet): nothing installed to list
            continue
        found |= {(package, p.name) for p in lib.iterdir() if p.is_file()}
    return found


def test_table_covers_every_installed_executable():
    assert _installed() == set(EXECUTABLES)


@pytest.mark.parametrize("package, name", sorted(EXECUTABLES), ids=lambda v: str(v))
def test_runs_like_ros2_run(package, name, ros_node, tmp_path):
    assert get_package_prefix(package)
    node_name = EXECUTABLES[(package, name)]
    if node_name is None:
        result = subprocess.run([str(executable(package, name)), "--help"], capture_output=True, text=True,
                                env=isolated_env(ros_node.domain_id), timeout=60)
        assert result.returncode == 0, result.stderr
        assert "usage" in result.stdout.lower()
        return
    log = tmp_path / f"{name}.log"
    process = start(package, name, env=isolated_env(ros_node.domain_id), log=log)
    try:
        up = wait_for(lambda: node_name in ros_node.get_node_names(), timeout=30, spin=ros_node.spin_for)
        assert up, f"{node_name} never appeared on the graph:\n{log.read_text()}"
        assert process.poll() is None, log.read_text()
    finally:
        code = stop(process)
    assert code == 0, f"exit code {code} on SIGINT:\n{log.read_text()}"


SLOW_START = """
import time
from pamplate_runtime import node_runtime


def make_node():  # a design that takes long on a busy machine
    print("building", flush=True)
    time.sleep(60.0)
    raise SystemExit(3)


node_runtime.run("slow_start", make_node, args=[])
"""


def test_a_signal_during_the_start_up_ends_it_at_once(tmp_path, ros_domain):
    """Beside two CPU hogs the controller's design took longer than the tests' 10 s stop
    timeout, and a SIGINT then was acted on only once it was done: killed (-9)."""
    script = tmp_path / "slow_start.py"
    script.write_text(SLOW_START)
    process = subprocess.Popen([sys.executable, str(script)], env=isolated_env(ros_domain), stdout=subprocess.PIPE,
                               text=True)
    try:
        assert process.stdout.readline().strip() == "building"
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=30) == 0  # not 3, 60 s later
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
