"""Reading recordings written by ``McapRecorder`` (or by rosbag2's MCAP storage).

Messages are decoded with rclpy's own deserializer into the generated message classes, imported
by the type name stored in each channel's schema.
"""

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

from mcap.reader import make_reader
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message

from hetfluid_ros.io import msg_defs
from hetfluid_ros.io.mcap_log import MESSAGE_ENCODING, parse_offered_qos


class RecordedMessage(NamedTuple):
    """One decoded message of a recording."""

    topic: str
    type_name: str
    """e.g. 'sensor_msgs/msg/PointCloud2'."""
    log_time_ns: int
    """When the message was recorded [ns]; recordings are read in this order."""
    message: Any
    """The rclpy message instance."""


@dataclass(frozen=True)
class TopicInfo:
    """What a recording holds for one topic."""

    topic: str
    type_name: str
    message_count: int
    offered_qos: list[QoSProfile]
    """The profiles the topic was published with (channel metadata 'offered_qos_profiles')."""
    channel_metadata: dict[str, str]
    """All channel metadata, as stored."""


def _summary(reader: Any, path: str | os.PathLike) -> Any:
    summary = reader.get_summary()
    if summary is None:
        raise ValueError(f"{os.fspath(path)} has no summary section: the recording was not closed")
    return summary


def list_topics(path: str | os.PathLike) -> list[TopicInfo]:
    """The topics of a recording with their types, message counts and QoS, sorted by topic."""
    with open(path, "rb") as stream:
        summary = _summary(make_reader(stream), path)
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    topics = []
    for channel_id, channel in summary.channels.items():
        topics.append(TopicInfo(
            topic=channel.topic,
            type_name=summary.schemas[channel.schema_id].name,
            message_count=counts.get(channel_id, 0),
            offered_qos=parse_offered_qos(channel.metadata.get("offered_qos_profiles", "")),
            channel_metadata=dict(channel.metadata),
        ))
    return sorted(topics, key=lambda info: info.topic)


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """The recording's MCAP metadata records, by name (a later record of the same name wins)."""
    with open(path, "rb") as stream:
        return {record.name: dict(record.metadata) for record in make_reader(stream).iter_metadata()}


def iter_messages(
    path: str | os.PathLike, topics: Iterable[str] | None = None
) -> Iterator[RecordedMessage]:
    """Decode the messages of a recording in log-time order, optionally of some topics only."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        selected = None if topics is None else list(topics)
        for schema, channel, message in reader.iter_messages(topics=selected, log_time_order=True):
            if channel.message_encoding != MESSAGE_ENCODING or schema is None:
                raise ValueError(
                    f"topic {channel.topic!r} holds {channel.message_encoding!r} messages; only "
                    f"{MESSAGE_ENCODING!r} with a schema can be decoded"
                )
            msg_class = msg_defs.message_class(schema.name)
            decoded = deserialize_message(message.data, msg_class)
            yield RecordedMessage(channel.topic, schema.name, message.log_time, decoded)
