"""Write rosbag2 bags (MCAP storage, metadata.yaml version 9) with the rosbags library.

No rclpy here: the recorder node hands over CDR bytes, offered QoS profiles and
receive times. rosbags' MCAP writer keeps a chunk in memory until it holds 1 MiB and
never flushes the file, so a killed recorder would lose minutes of data; BagWriter
closes the chunk and flushes the file every ``chunk_period`` instead. After a SIGKILL
everything up to the last closed chunk is on disk and :func:`recover` turns it into a
complete bag again, in place. A full disk (any OSError of the file) raises
:class:`RecordingFailed` from ``write``/``flush``; :meth:`BagWriter.salvage` then
cuts the file back to its last flushed chunk and recovers it. Completing a bag needs a
few kilobytes (metadata.yaml) that a full disk may not have, even after the cut: the
writer holds them in a reserve file from the start and frees it first.
"""

from __future__ import annotations

import io
import os
import struct
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

#: custom_data key holding the experiment configuration (YAML text) in metadata.yaml.
EXPERIMENT_KEY = "pamplate.experiment"
#: File next to metadata.yaml with the same configuration, written as soon as the bag opens.
EXPERIMENT_FILE = "experiment.yaml"
#: Space taken when the bag opens and freed to complete it (metadata.yaml, MCAP footer).
RESERVE_FILE = ".completion-reserve"
RESERVE_BYTES = 64 * 1024
_MAGIC = b"\x89MCAP0\r\n"
_FOOTER = 0x02
#: MCAP data-end record (crc 0: not computed) and a footer that says "no summary section".
_DATA_END = struct.pack("<BQI", 0x0F, 4, 0)
_EMPTY_FOOTER = struct.pack("<BQQQI", _FOOTER, 20, 0, 0, 0)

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


class RecordingFailed(OSError):
    """The bag file cannot take more (disk full, I/O error): stop writing, then :meth:`BagWriter.salvage`."""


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
        _reserve(self.path / RESERVE_FILE)
        self._writer.storage.bio.flush()
        self._flushed_size = self._writer.storage.bio.tell()  # the file's length after the last good flush
        self._last_flush = time.monotonic()

    def add_topic(self, topic: str, msgtype: str, qos_profiles: list[Qos]) -> Connection:
        connection = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                 offered_qos_profiles=qos_profiles)
        return connection

    def write(self, connection: Connection, timestamp: int, data: bytes) -> None:
        try:
            self._writer.write(connection, timestamp, data)  # into the chunk in memory, unless it is full
        except OSError as error:
            raise RecordingFailed(error.errno, f"writing {self.path} failed: {error.strerror}") from error
        self.message_count += 1
        if time.monotonic() - self._last_flush >= self.chunk_period:
            self.flush()

    def flush(self) -> None:
        """Close the pending chunk (if it holds anything) and push the file to the OS.

        RecordingFailed when the file cannot take it."""
        storage = self._writer.storage
        if storage is None:
            return
        try:
            if storage.chunk.bio.tell():
                storage.close_chunk()
                self.chunk_count += 1
            storage.bio.flush()
        except OSError as error:
            raise RecordingFailed(error.errno, f"writing {self.path} failed: {error.strerror}") from error
        self._flushed_size = storage.bio.tell()
        self._last_flush = time.monotonic()

    def salvage(self) -> Recovery:
        """After RecordingFailed: drop what did not fit, keep every flushed chunk, and complete
        the bag in place (:func:`recover`); OSError if even that does not fit."""
        storage, self._writer.storage = self._writer.storage, None
        if storage is not None:
            try:
                storage.bio.close()  # its buffer still holds what failed: the close fails the same way
            except OSError:
                pass
            os.truncate(storage.path, self._flushed_size)
        return recover(self.path)

    def close(self) -> None:
        """Write the summary section and metadata.yaml: a complete bag."""
        if self._writer.storage is not None:
            self._writer.close()
            _release(self.path)


def _reserve(path: Path) -> None:
    """Allocate RESERVE_BYTES for ``path`` (OSError now, not at the end, when the disk lacks them)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        os.posix_fallocate(fd, 0, RESERVE_BYTES)
    finally:
        os.close(fd)


def _release(bag: Path) -> None:
    (bag / RESERVE_FILE).unlink(missing_ok=True)


@dataclass(frozen=True)
class Recovery:
    path: Path
    message_count: int


def is_complete(bag: Path) -> bool:
    """The bag was closed: rosbag2 writes metadata.yaml last, after the MCAP summary."""
    return (Path(bag) / "metadata.yaml").is_file()


def mcap_file(bag: Path) -> Path:
    """The bag's one MCAP file, whatever the folder is called now."""
    found = sorted(Path(bag).glob("*.mcap"))
    if len(found) != 1:
        raise FileNotFoundError(f"{bag} holds {len(found)} .mcap files, not one: nothing to recover")
    return found[0]


def _complete_records_end(path: Path) -> int:
    """Offset just past the last complete top-level MCAP record (opcode u8, length u64, content)."""
    size = path.stat().st_size
    with path.open("rb") as stream:
        position = len(_MAGIC)
        stream.seek(position)
        while (header := stream.read(9)) and len(header) == 9:
            opcode, length = struct.unpack("<BQ", header)
            if opcode == _FOOTER or position + 9 + length > size:
                break
            position += 9 + length
            stream.seek(position)
    return position


def recover(bag: Path | str) -> Recovery:
    """Complete, in place, a bag whose recorder died or ran out of disk (no metadata.yaml,
    MCAP without summary).

    Cuts the MCAP file after its last complete record, ends it with a data-end record
    and a footer without summary (readers then scan the file, as rosbags does), and
    writes metadata.yaml from what the file holds (the mcap library's stream reader).
    Needs a few kilobytes of free space, not another copy; the folder may have been
    renamed since it was recorded.
    """
    bag = Path(bag)
    if is_complete(bag):
        raise ValueError(f"{bag} is a complete bag (it has metadata.yaml); nothing to recover")
    path = mcap_file(bag)
    _release(bag)
    end = _complete_records_end(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    times: list[int] = []
    with path.open("rb") as stream:
        try:
            for record in StreamReader(_Prefix(stream, end)).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    counts.setdefault(record.id, 0)
                elif isinstance(record, Message):
                    counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                    times.append(record.log_time)
        except (McapError, EOFError, struct.error, ValueError):
            pass  # the end of the complete records
    with path.open("r+b") as stream:
        stream.truncate(end)
        stream.seek(end)
        stream.write(_DATA_END + _EMPTY_FOOTER + _MAGIC)
        stream.flush()
        os.fsync(stream.fileno())
    custom = {}
    experiment = bag / EXPERIMENT_FILE
    if experiment.is_file():
        custom[EXPERIMENT_KEY] = experiment.read_text()
    custom["pamplate.recovered"] = f"recorder did not close the bag; {len(times)} messages recovered from {path.name}"
    topics = [{
        "topic_metadata": {
            "name": channel.topic,
            "type": schemas[channel.schema_id].name if channel.schema_id in schemas else "",
            "serialization_format": channel.message_encoding,
            "offered_qos_profiles": dump_qos_v9(parse_qos(channel.metadata.get("offered_qos_profiles", "[]"))),
            "type_description_hash": "",
        },
        "message_count": counts[channel_id],
    } for channel_id, channel in channels.items()]
    start = min(times, default=0)
    duration = max(times, default=0) - start
    span = {"starting_time": {"nanoseconds_since_epoch": start}, "duration": {"nanoseconds": duration},
            "message_count": len(times)}
    metadata = {"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": "mcap", "relative_file_paths": [path.name],
        "duration": span["duration"], "starting_time": span["starting_time"], "message_count": len(times),
        "topics_with_message_count": topics, "compression_format": "", "compression_mode": "",
        "files": [{"path": path.name, **span}], "custom_data": custom, "ros_distro": "rosbags",
    }}
    staged = bag / "metadata.yaml.tmp"
    staged.write_text(yaml.safe_dump(metadata, sort_keys=False))
    os.replace(staged, bag / "metadata.yaml")
    return Recovery(bag, len(times))


class _Prefix(io.RawIOBase):
    """The first ``end`` bytes of ``stream``: the reader stops at the cut, not in the tail."""

    def __init__(self, stream, end: int) -> None:
        self._stream, self._left = stream, end

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        data = self._stream.read(min(len(buffer), self._left))
        self._left -= len(data)
        buffer[:len(data)] = data
        return len(data)
