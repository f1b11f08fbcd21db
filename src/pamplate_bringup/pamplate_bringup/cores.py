"""How many CPUs the rigs on this machine need (no rclpy).

Each rig's real-time nodes (simulator or driver, controller: SCHED_FIFO) need a core of
their own, and the normally scheduled rest (reference, recorder, launcher, the ROS
tools) one more between them: with fewer, the real-time threads of the rigs take turns
on the same cores and the rest only gets what RT throttling leaves it (docs/control.md,
"Two rigs on one machine").
"""

from __future__ import annotations

from pathlib import Path

#: The executables that run SCHED_FIFO by default, and the one every rig has exactly once.
REALTIME_EXECUTABLES = ("pamplate_sim/simulator", "pamplate_driver/driver", "pamplate_control/controller")
RIG_EXECUTABLE = "pamplate_control/controller"
CORES_PER_RIG = 1
SHARED_CORES = 1


def cores_needed(rigs: int) -> int:
    return rigs * CORES_PER_RIG + SHARED_CORES


def running_rigs(proc: Path = Path("/proc")) -> int:
    """Rigs already running on this machine: their controller processes."""
    count = 0
    for entry in proc.iterdir():
        if entry.name.isdigit():
            try:
                command = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:  # gone meanwhile, or not ours to read
                continue
            count += any(part.endswith(f"lib/{RIG_EXECUTABLE}".encode()) for part in command[:2])
    return count


def core_warning(rigs: int, cores: int) -> str | None:
    """What to tell the user when ``cores`` CPUs are too few for ``rigs`` rigs, else None."""
    needed = cores_needed(rigs)
    if cores >= needed:
        return None
    return (
        f"{rigs} rig{'s' if rigs > 1 else ''} on this machine need {needed} CPUs "
        f"({CORES_PER_RIG} per rig for its real-time nodes, {SHARED_CORES} for the rest), {cores} available: "
        "the loops will miss periods and normal processes may starve; run fewer rigs, "
        "or give one realtime_priority 0 (docs/control.md, Two rigs on one machine)"
    )
