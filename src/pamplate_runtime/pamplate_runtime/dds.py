"""Which DDS transports the pamplate nodes use (environment only, no rclpy).

Fast DDS's shared-memory transport, on by default, stalls a node whenever another
participant joins: the first sample sent to the newcomer opens its shared-memory port,
and opening runs a health check that sleeps a third of ``healthy_check_timeout_ms``
(333 ms) until the newcomer's watchdog has answered, with the participant's send lock
held, so every publisher of the node waits (measured with ``perf sched``: the
simulator's thread blocked 330 ms in ``__lll_lock_wait`` while its discovery thread
slept in ``SharedMemTransport::find_port``, once per ``ros2 topic echo``). UDP over
loopback has no such wait. rmw_fastrtps adds the shared-memory transport for
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` whatever the profile says, so that range is
given as the installed profile ``fastdds_loopback.xml`` (the same discovery, UDP only)
under ``SYSTEM_DEFAULT``; for ``SUBNET`` Fast DDS's own ``FASTDDS_BUILTIN_TRANSPORTS``
says UDP. Tools keep their defaults: they reach the nodes over UDP.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
PROFILES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
BUILTIN_TRANSPORTS = "FASTDDS_BUILTIN_TRANSPORTS"
#: ``default`` keeps Fast DDS's transports (shared memory included) for the nodes.
OPT_OUT = "PAMPLATE_DDS_TRANSPORT"
FAST_DDS = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
#: [B] the UDP receive buffer that fastdds_loopback.xml asks for. With Linux's default
#: (net.core.rmem_default, 208 KiB) a node descheduled for some tens of ms lost datagrams:
#: the kernel's RcvbufErrors rose by 40-107 per 20 s lock-step demo run and the bag missed
#: samples; with 4 MiB, 0 in the same runs. The kernel caps it at net.core.rmem_max.
RECEIVE_BUFFER = 4 * 1024 * 1024
RMEM_MAX = Path("/proc/sys/net/core/rmem_max")


def udp_only(environ: Mapping[str, str], loopback_profile: Path) -> tuple[dict[str, str], str]:
    """The environment changes that keep a node's participant off shared memory, and
    why (one line for the log). Nothing changes when the user chose otherwise: another
    RMW, a Fast DDS profile of their own, ``PAMPLATE_DDS_TRANSPORT=default``, or a
    discovery range that is not LOCALHOST or SUBNET."""
    if environ.get(OPT_OUT, "") == "default":
        return {}, f"DDS transports: Fast DDS defaults ({OPT_OUT}=default)"
    if environ.get("RMW_IMPLEMENTATION", "") not in FAST_DDS:
        return {}, f"DDS transports: those of {environ['RMW_IMPLEMENTATION']}"
    chosen = [name for name in PROFILES if environ.get(name)]
    if chosen:
        return {}, f"DDS transports: the profile in {chosen[0]} ({environ[chosen[0]]})"
    discovery = environ.get(RANGE, "") or "SUBNET"  # rcl's default when unset
    if discovery == "LOCALHOST":
        changes = {RANGE: "SYSTEM_DEFAULT", PROFILES[0]: str(loopback_profile)}
        return changes, f"DDS transports: UDP on loopback, no shared memory ({loopback_profile.name})"
    if discovery == "SUBNET":
        if environ.get(BUILTIN_TRANSPORTS):
            return {}, f"DDS transports: {BUILTIN_TRANSPORTS}={environ[BUILTIN_TRANSPORTS]}"
        return {BUILTIN_TRANSPORTS: "UDPv4"}, f"DDS transports: UDP, no shared memory ({BUILTIN_TRANSPORTS}=UDPv4)"
    return {}, f"DDS transports: Fast DDS defaults ({RANGE}={discovery})"


def receive_buffer_warning(rmem_max: int) -> str | None:
    """What to tell the user when the kernel would cap the profile's receive buffer."""
    if rmem_max >= RECEIVE_BUFFER:
        return None
    return (f"net.core.rmem_max is {rmem_max} B, below the {RECEIVE_BUFFER} B DDS receive buffer of "
            f"fastdds_loopback.xml: a busy node may lose samples (sudo sysctl -w net.core.rmem_max={RECEIVE_BUFFER})")
