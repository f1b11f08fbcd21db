"""The launcher warns when the machine has fewer CPUs than its rigs need (issue 13, item 8):
a core per rig for its real-time nodes, one for the normally scheduled rest."""

from __future__ import annotations

from pathlib import Path

import pytest

from pamplate_bringup import cores


@pytest.mark.parametrize(
    "rigs, cpus, warned", [(1, 2, False), (2, 2, True), (2, 3, False), (1, 1, True), (3, 4, False)]
)
def test_a_warning_when_the_cpus_are_too_few(rigs, cpus, warned):
    warning = cores.core_warning(rigs, cpus)
    assert (warning is not None) == warned
    if warned:
        assert f"need {rigs + 1} CPUs" in warning and f"{cpus} available" in warning


def _process(proc: Path, pid: int, *argv: str) -> None:
    (proc / str(pid)).mkdir()
    (proc / str(pid) / "cmdline").write_bytes(b"\0".join(a.encode() for a in argv) + b"\0")


def test_running_rigs_are_counted_by_their_controllers(tmp_path):
    prefix = "/ws/install/pamplate_control/lib/pamplate_control"
    _process(tmp_path, 10, "/usr/bin/python3", f"{prefix}/controller", "--ros-args", "-r", "__ns:=/rig1")
    _process(tmp_path, 11, f"{prefix}/controller")  # started directly (shebang)
    _process(tmp_path, 12, "/usr/bin/python3", f"{prefix}/reference")
    _process(tmp_path, 13, "/usr/bin/python3", "-m", "pytest", "tests/test_controller.py")
    (tmp_path / "sys").mkdir()  # not a process
    assert cores.running_rigs(tmp_path) == 2


def test_this_machine_can_be_read():
    assert cores.running_rigs() >= 0
