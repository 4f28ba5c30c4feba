"""The ``rosbag2`` metadata record that rosbag2 Jazzy's MCAP storage writes when a bag is closed.

``MCAPStorage::update_metadata`` (rosbag2_storage_mcap, Jazzy) writes an MCAP Metadata record named
``rosbag2`` with one key, ``serialized_metadata``: the YAML of ``rosbag2_storage::BagMetadata``
(``YAML::convert<BagMetadata>::encode``, bag metadata version 9; the map that metadata.yaml nests
under ``rosbag2_bagfile_information``). ``ros2 bag info`` and ``ros2 bag play`` read the bag's
version, ros_distro and per-topic QoS from it; without it they assume version 8 and a foreign bag.
Per topic: name, type, serialization format, the offered QoS profiles as a YAML sequence (version 9)
and the type description hash, with the topic's message count.
"""

from __future__ import annotations

from dataclasses import dataclass

import yaml

METADATA_NAME = "rosbag2"
METADATA_KEY = "serialized_metadata"
BAG_VERSION = 9
ROS_DISTRO = "jazzy"


@dataclass
class TopicRecord:
    """What the bag holds for one topic."""

    name: str
    type_name: str
    serialization_format: str
    offered_qos_yaml: str  # the channel metadata text (a YAML sequence)
    type_hash: str
    message_count: int = 0


def serialized_metadata(file_name: str, topics: list[TopicRecord], first_ns: int | None, last_ns: int | None,
                        message_count: int) -> str:
    """The ``serialized_metadata`` YAML text (BagMetadata, version 9) of one finished MCAP file."""
    start = first_ns or 0
    duration = (last_ns - first_ns) if first_ns is not None and last_ns is not None else 0
    topic_entries = [{
        "topic_metadata": {
            "name": t.name,
            "type": t.type_name,
            "serialization_format": t.serialization_format,
            "offered_qos_profiles": yaml.safe_load(t.offered_qos_yaml) or [],
            "type_description_hash": t.type_hash,
        },
        "message_count": t.message_count,
    } for t in topics]
    doc = {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": message_count,
        "topics_with_message_count": topic_entries,
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": message_count}],
        "custom_data": None,
        "ros_distro": ROS_DISTRO,
    }
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)
