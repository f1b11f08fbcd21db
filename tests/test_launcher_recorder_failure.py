"""The launcher and a recorder that stopped recording (disk full, exit RECORDING_FAILED):
the rig goes on, said once; any other node that dies still ends the run."""

from __future__ import annotations

import io

import pytest
from pamplate_bringup.launcher import Launch, RunFailed
from pamplate_bringup.processes import Supervisor
from pamplate_bringup.recorder_node import RECORDING_FAILED
from pamplate_bringup.scenario import Scenario


class ExitedProcess:
    def __init__(self, name: str, code: int):
        self.name, self.code, self.tail, self.finished = name, code, ["last line"], 0

    def poll(self) -> int:
        return self.code

    def finish(self) -> None:
        self.finished += 1


def launch_with(tmp_path, *processes) -> tuple[Launch, io.StringIO]:
    out = io.StringIO()
    supervisor = Supervisor(out=out)
    supervisor.processes = {p.name: p for p in processes}
    return Launch([], tmp_path, tmp_path, Scenario("test"), supervisor, {}), out


def test_a_recorder_out_of_disk_leaves_the_rig_running_and_is_said_once(tmp_path):
    launch, out = launch_with(tmp_path, ExitedProcess("recorder", RECORDING_FAILED))
    launch._check_alive()
    launch._check_alive()
    assert launch.recording_failed
    assert out.getvalue().count("stopped recording") == 1


@pytest.mark.parametrize("name, code", [("recorder", 3), ("controller", RECORDING_FAILED), ("simulator", 1)])
def test_any_other_exit_still_ends_the_run(tmp_path, name, code):
    launch, _ = launch_with(tmp_path, ExitedProcess(name, code))
    with pytest.raises(RunFailed, match=name):
        launch._check_alive()
