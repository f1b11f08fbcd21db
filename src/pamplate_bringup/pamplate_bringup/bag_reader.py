"""Read a pamplate bag into :class:`ExperimentData` with the rosbags reader (no ROS)."""

from __future__ import annotations

from pathlib import Path

import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from pamplate_bringup.bag_writer import EXPERIMENT_FILE, EXPERIMENT_KEY
from pamplate_bringup.experiment_data import ExperimentBuilder, ExperimentData


def read_bag(path: Path | str) -> tuple[ExperimentData, str | None]:
    """The experiment's arrays and its stored configuration (YAML text, None if absent).

    The message definitions come from the bag itself, so a bag recorded with another
    version of the messages still reads.
    """
    path = Path(path)
    builder = ExperimentBuilder()
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, timestamp, raw in reader.messages():
            builder.add(connection.topic, reader.deserialize(raw, connection.msgtype), timestamp)
    return builder.build(), stored_configuration(path)


def stored_configuration(path: Path) -> str | None:
    """experiment.yaml next to metadata.yaml, else the copy in metadata.yaml's custom_data."""
    config_file = path / EXPERIMENT_FILE
    if config_file.is_file():
        return config_file.read_text()
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return (meta.get("custom_data") or {}).get(EXPERIMENT_KEY)
