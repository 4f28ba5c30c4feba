"""Rewriting what is readable of an unfinished or damaged MCAP file as a complete, indexed one.

The output has the input's profile, schemas, channels (with their metadata: QoS, type hash), metadata
records, attachments and every message of every sound chunk, with its log time, publish time and
sequence, in file order; then a summary section, so that ``mcap``'s reader, rosbags, ``ros2 bag`` and
Foxglove open it. A metadata record ``recovery`` says where it came from and what was lost.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from hetfluid_ros.io.mcap_scan import McapScanner, ScanReport, read_trusted_summary

RECOVERY_METADATA_NAME = "recovery"


@dataclasses.dataclass(frozen=True)
class RecoveryResult:
    """What a recovery read and wrote."""

    report: ScanReport
    """The scan of the input (what was readable, where and why it stopped)."""
    messages_written: int
    messages_without_channel: int
    """Messages left out because their channel record was in a damaged chunk (and no intact summary
    repeats it)."""


class _Copier:
    """Feeds scanned records to an mcap Writer, renumbering schemas and channels as it registers them."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schema_ids: dict[int, int] = {0: 0}  # id 0: a channel without a schema
        self.channel_ids: dict[int, int] = {}
        self.messages_written = 0
        self.messages_without_channel = 0

    def add(self, record) -> None:
        w = self.writer
        if isinstance(record, Schema):
            if record.id not in self.schema_ids:  # a repeated schema record is the same schema
                self.schema_ids[record.id] = w.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel):
            if record.id not in self.channel_ids and record.schema_id in self.schema_ids:
                self.channel_ids[record.id] = w.register_channel(
                    record.topic, record.message_encoding, self.schema_ids[record.schema_id], dict(record.metadata))
        elif isinstance(record, Message):
            channel_id = self.channel_ids.get(record.channel_id)
            if channel_id is None:
                self.messages_without_channel += 1
                return
            w.add_message(channel_id, record.log_time, record.data, record.publish_time, record.sequence)
            self.messages_written += 1
        elif isinstance(record, Metadata):
            w.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            w.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)


def recover(in_path: str | os.PathLike, out_path: str | os.PathLike) -> RecoveryResult:
    """Write ``out_path`` (which must not exist) from the readable part of ``in_path``; see the module doc.

    Raises:
        RecordingError: the input is not an MCAP file (nothing is written then).
        FileExistsError: ``out_path`` exists.
    """
    out_path = Path(out_path)
    if out_path.exists() or out_path.is_symlink():
        raise FileExistsError(f"{out_path} exists; refusing to overwrite it")
    scanner = McapScanner(in_path)
    blocks = scanner.blocks()
    header = next(blocks).records[0]  # the scan starts with the header or raises RecordingError, before OUT exists
    stream = open(out_path, "xb")
    try:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile, library=f"{header.library}; recovered by hetfluid_ros")
        copier = _Copier(writer)
        summary = read_trusted_summary(in_path)  # a complete file's schemas and channels outlive a damaged chunk
        for record in [*summary.schemas.values(), *summary.channels.values()] if summary else []:
            copier.add(record)
        for block in blocks:
            for record in block.records:
                copier.add(record)
        report = scanner.report
        writer.add_metadata(RECOVERY_METADATA_NAME, {
            "source": os.fspath(in_path), "source_bytes": str(report.size),
            "readable_bytes": str(report.readable_bytes), "messages": str(copier.messages_written),
            "chunks": str(report.chunks), "chunks_skipped": str(report.chunks_skipped),
            "last_log_time_ns": "" if report.last_log_time_ns is None else str(report.last_log_time_ns),
            "stop_reason": report.stop_reason})
        writer.finish()
    except BaseException:
        stream.close()
        out_path.unlink()  # never leave a half-written output that looks like a result
        raise
    stream.close()
    return RecoveryResult(scanner.report, copier.messages_written, copier.messages_without_channel)
