"""Write rosbag2 bags (MCAP storage, metadata.yaml version 9) with the rosbags library.

No rclpy here: the recorder node hands over CDR bytes, offered QoS profiles and
receive times. rosbags' MCAP writer keeps a chunk in memory until it holds 1 MiB and
never flushes the file, so a killed recorder would lose minutes of data; BagWriter
closes the chunk and flushes the file every ``chunk_period`` instead. After a SIGKILL
everything up to the last closed chunk is on disk and :func:`recover` turns it into a
complete bag again.
"""

from __future__ import annotations

import os
import shutil
import struct
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

#: custom_data key holding the experiment configuration (YAML text) in metadata.yaml.
EXPERIMENT_KEY = "pamplate.experiment"
#: File next to metadata.yaml with the same configuration, written as soon as the bag opens.
EXPERIMENT_FILE = "experiment.yaml"
#: Suffix the unreadable original MCAP file gets when :func:`recover` replaces it.
TRUNCATED_SUFFIX = ".truncated"

_NS = 1_000_000_000


def typestore_with(msg_dirs: Iterable[tuple[str, Path]]) -> Typestore:
    """The ROS 2 Jazzy types plus the ``.msg`` files of each (package, msg directory)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for package, msg_dir in msg_dirs:
        for path in sorted(Path(msg_dir).glob("*.msg")):
            types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
    store.register(types)
    return store


def _time(nanoseconds: int) -> QosTime:
    return QosTime(nanoseconds // _NS, nanoseconds % _NS)


def offered_qos(profile) -> Qos:
    """An rclpy QoSProfile (as discovery reports a publisher's) as a rosbags Qos.

    rclpy's policy enums and rosbags' share the rmw values, so they map by value.
    """
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_time(profile.deadline.nanoseconds),
        lifespan=_time(profile.lifespan.nanoseconds),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_time(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


class BagWriter:
    """A rosbag2 bag being written; each closed chunk is flushed to the file at once."""

    def __init__(self, path: Path | str, typestore: Typestore, chunk_period: float = 0.5,
                 custom_data: Mapping[str, str] | None = None):
        if not chunk_period > 0:
            raise ValueError(f"chunk_period must be > 0 s, got {chunk_period}")
        self.path = Path(path)
        self.typestore = typestore
        self.chunk_period = chunk_period
        self.message_count = 0
        self.chunk_count = 0
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        self._last_flush = time.monotonic()

    def add_topic(self, topic: str, msgtype: str, qos_profiles: list[Qos]) -> Connection:
        connection = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                 offered_qos_profiles=qos_profiles)
        return connection

    def write(self, connection: Connection, timestamp: int, data: bytes) -> None:
        self._writer.write(connection, timestamp, data)
        self.message_count += 1
        if time.monotonic() - self._last_flush >= self.chunk_period:
            self.flush()

    def flush(self) -> None:
        """Close the pending chunk (if it holds anything) and push the file to the OS."""
        storage = self._writer.storage
        if storage is None:
            return
        if storage.chunk.bio.tell():
            storage.close_chunk()
            self.chunk_count += 1
        storage.bio.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the summary section and metadata.yaml: a complete bag."""
        if self._writer.storage is not None:
            self._writer.close()


@dataclass(frozen=True)
class Recovery:
    path: Path
    message_count: int


def is_complete(bag: Path) -> bool:
    """The bag was closed: rosbag2 writes metadata.yaml last, after the MCAP summary."""
    return (Path(bag) / "metadata.yaml").is_file()


def recover(bag: Path | str, typestore: Typestore | None = None) -> Recovery:
    """Rebuild a bag whose recorder died (no metadata.yaml, MCAP without summary).

    Reads the MCAP stream record by record up to the first incomplete one (the mcap
    library's stream reader), and writes those messages as a complete bag in place.
    The original file is kept as ``<name>.mcap.truncated``.
    """
    bag = Path(bag)
    if is_complete(bag):
        raise ValueError(f"{bag} is a complete bag (it has metadata.yaml); nothing to recover")
    original = bag / f"{bag.name}.mcap"
    if not original.is_file():
        raise FileNotFoundError(f"{bag} holds no {original.name} to recover")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    with original.open("rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except (McapError, EOFError, struct.error, ValueError):
            pass  # the record the kill interrupted: everything before it is kept
    store = typestore or get_typestore(Stores.ROS2_JAZZY)
    for schema in schemas.values():
        if schema.name not in store.fielddefs:
            store.register(get_types_from_msg(schema.data.decode(), schema.name))
    custom = {}
    experiment = bag / EXPERIMENT_FILE
    if experiment.is_file():
        custom[EXPERIMENT_KEY] = experiment.read_text()
    custom["pamplate.recovered"] = (
        f"recorder did not close the bag; {len(messages)} messages recovered from {original.name}")
    staging = bag / ".recovering" / bag.name
    shutil.rmtree(staging.parent, ignore_errors=True)
    writer = BagWriter(staging, store, custom_data=custom)
    connections = {}
    for channel_id, channel in channels.items():
        qos = parse_qos(channel.metadata.get("offered_qos_profiles", "[]"))
        connections[channel_id] = writer.add_topic(channel.topic, schemas[channel.schema_id].name, qos)
    for message in sorted(messages, key=lambda m: m.log_time):
        writer.write(connections[message.channel_id], message.log_time, message.data)
    writer.close()
    os.replace(original, original.with_name(original.name + TRUNCATED_SUFFIX))
    os.replace(staging / original.name, original)
    os.replace(staging / "metadata.yaml", bag / "metadata.yaml")
    shutil.rmtree(staging.parent)
    return Recovery(bag, len(messages))
