"""Reading recordings written by ``McapRecorder`` (or by rosbag2's MCAP storage), finished or not.

Messages are decoded with rclpy's own deserializer into the generated message classes, imported
by the type name stored in each channel's schema.

Every file goes through the bounded scanner of :mod:`.mcap_scan`, so a file cut short by a crash
reads as far as its last whole chunk, and a damaged or foreign file ends in :class:`RecordingError`
(a ValueError naming the file and the reason), never in a parser's exception. :func:`check` tells
a complete file from an unfinished one and describes what an unfinished one still holds; tools
print :meth:`FileCheck.warning`. A complete file whose summary is intact but one of whose chunks is
damaged raises RecordingError on reading (``hetfluid-replay --recover`` salvages the rest).
"""

import heapq
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

import yaml
from mcap.records import Channel, Message, Metadata, Schema
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message

from hetfluid_ros.io import msg_defs, tf_message
from hetfluid_ros.io.mcap_log import MESSAGE_ENCODING, parse_offered_qos
from hetfluid_ros.io.mcap_scan import McapScanner, RecordingError, ScanReport, read_trusted_summary

__all__ = ["FileCheck", "RecordedMessage", "RecordingError", "TopicInfo", "check", "iter_messages",
           "list_topics", "log_time_range", "read_metadata"]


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


@dataclass(frozen=True)
class FileCheck:
    """Whether a recording is complete; for one that is not, what a scan recovers from it."""

    complete: bool
    """Closed properly: footer, intact summary and sound record framing (chunks are verified when read)."""
    report: ScanReport | None
    """The scan of a file that is not complete (None for a complete one, which is not scanned)."""
    damaged: bool = False
    """The file was closed (it has a footer) but some of it is unreadable: not merely unfinished."""

    def warning(self) -> str | None:
        """One line for stderr about an incomplete file; None for a complete one."""
        if self.complete:
            return None
        if self.damaged:
            return f"damaged recording ('hetfluid-replay --recover' salvages what is readable): {self.report.describe()}"
        return f"unfinished recording, reading what is recoverable: {self.report.describe()}"


def check(path: str | os.PathLike) -> FileCheck:
    """Check a recording: cheap for a closed file (footer, summary CRC, record framing; no chunk is
    decompressed), a full scan of any other.

    Raises:
        RecordingError: missing, unreadable, empty or not an MCAP file.
    """
    closed = read_trusted_summary(path) is not None
    # a closed file's data section must hold together too; its chunks are verified when they are read
    if closed and McapScanner(path, decode_chunks=False).run().complete:
        return FileCheck(True, None)
    report = McapScanner(path).run()
    return FileCheck(False, report, damaged=closed or report.complete)


def log_time_range(path: str | os.PathLike) -> tuple[int, int] | tuple[None, None]:
    """(first, last) log time of the recording's messages [ns]; (None, None) without messages."""
    summary = read_trusted_summary(path)
    if summary is not None and summary.statistics is not None:
        stats = summary.statistics
        return (stats.message_start_time, stats.message_end_time) if stats.message_count else (None, None)
    report = McapScanner(path).run()
    return report.first_log_time_ns, report.last_log_time_ns


def _offered_qos(channel: Channel) -> list[QoSProfile]:
    try:
        return parse_offered_qos(channel.metadata.get("offered_qos_profiles", ""))
    except (yaml.YAMLError, LookupError, TypeError, ValueError, AttributeError):
        return []  # not rosbag2's layout (a foreign writer): republish falls back to a default profile


def _topic_infos(schemas: dict[int, Schema], channels: dict[int, Channel], counts: dict[int, int]) -> list[TopicInfo]:
    topics = []
    for channel_id, channel in channels.items():
        schema = schemas.get(channel.schema_id)
        topics.append(TopicInfo(
            topic=channel.topic,
            type_name=schema.name if schema is not None else "",
            message_count=counts.get(channel_id, 0),
            offered_qos=_offered_qos(channel),
            channel_metadata=dict(channel.metadata),
        ))
    return sorted(topics, key=lambda info: info.topic)


def list_topics(path: str | os.PathLike) -> list[TopicInfo]:
    """The topics of a recording with their types, message counts and QoS, sorted by topic.

    A complete file answers from its summary; an unfinished one is scanned, and counts what it holds.
    """
    summary = read_trusted_summary(path)
    if summary is not None and summary.statistics is not None:
        return _topic_infos(summary.schemas, summary.channels, dict(summary.statistics.channel_message_counts))
    schemas, channels, counts = {}, {}, {}
    for block in McapScanner(path).blocks():
        for record in block.records:
            if isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
    return _topic_infos(schemas, channels, counts)


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """The recording's MCAP metadata records, by name (a later record of the same name wins)."""
    metadata = {}
    for block in McapScanner(path, decode_chunks=False).blocks():  # metadata lies outside chunks
        for record in block.records:
            if isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
    return metadata


def iter_messages(
    path: str | os.PathLike, topics: Iterable[str] | None = None
) -> Iterator[RecordedMessage]:
    """Decode the messages of a recording in log-time order, optionally of some topics only.

    Order: exact for files whose chunks start in time order (every recorder writes them so); messages of
    one chunk are sorted, and a message is held back until no later chunk can hold an earlier one.

    Raises:
        RecordingError: not an MCAP file; a complete file (intact summary) with a damaged chunk or record;
            a message that cannot be decoded (its type is not installed, or its bytes do not match its schema).
    """
    selected = None if topics is None else set(topics)
    summary = read_trusted_summary(path)  # seeds schemas and channels: a damaged first chunk loses none
    schemas = dict(summary.schemas) if summary else {}
    channels = dict(summary.channels) if summary else {}
    scanner = McapScanner(path)
    pending: list[tuple[int, int, Message]] = []  # (log time, file order, message)
    order = 0
    for block in scanner.blocks():
        if summary is not None and scanner.report.chunks_skipped:
            raise RecordingError(f"{os.fspath(path)}: {scanner.report.problems[0]}; "
                                 "hetfluid-replay --recover salvages the rest")
        if block.start_time_ns is not None:
            while pending and pending[0][0] < block.start_time_ns:
                yield _decode(path, schemas, channels, heapq.heappop(pending)[2])
        for record in block.records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is not None and (selected is None or channel.topic in selected):
                    heapq.heappush(pending, (record.log_time, order, record))
                    order += 1
    if summary is not None and not scanner.report.complete:  # the summary promised more than is readable
        raise RecordingError(f"{os.fspath(path)}: {scanner.report.stop_reason}; "
                             "hetfluid-replay --recover salvages the rest")
    while pending:
        yield _decode(path, schemas, channels, heapq.heappop(pending)[2])


def _decode(path, schemas: dict[int, Schema], channels: dict[int, Channel], message: Message) -> RecordedMessage:
    channel = channels[message.channel_id]
    schema = schemas.get(channel.schema_id)
    if channel.message_encoding != MESSAGE_ENCODING or schema is None:
        raise RecordingError(
            f"{os.fspath(path)}: topic {channel.topic!r} holds {channel.message_encoding!r} messages; only "
            f"{MESSAGE_ENCODING!r} with a schema can be decoded"
        )
    try:
        msg_class = msg_defs.message_class(schema.name)
    except (LookupError, ValueError) as error:
        raise RecordingError(f"{os.fspath(path)}: topic {channel.topic!r}: {error}") from error
    try:
        if msg_class is tf_message.TFMessageData:  # no tf2_msgs installed: parsed here
            decoded = tf_message.deserialize(message.data)
        else:
            decoded = deserialize_message(message.data, msg_class)
    except (RuntimeError, ValueError) as error:  # rclpy's RMWError: the bytes do not match the type
        raise RecordingError(f"{os.fspath(path)}: a {schema.name} message on {channel.topic!r} at log time "
                             f"{message.log_time} ns cannot be decoded") from error
    return RecordedMessage(channel.topic, schema.name, message.log_time, decoded)
