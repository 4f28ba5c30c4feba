"""Reading an MCAP file record by record, bounded and tolerant: what is left of an unfinished or damaged file.

A recording cut short (``kill -9``, power loss, full disk) has no summary and no footer, and usually ends
inside a record; ``mcap``'s seeking reader and rosbags refuse such a file. This scanner walks the data
section from the start, as the MCAP CLI's ``recover`` and rosbag2's fallback scan do, and keeps every
record that is whole and sound:

- Each record's length is checked against the bytes left in the file before anything is read, so a
  truncated or corrupted length never makes the reader allocate or read past the end.
- A chunk is kept only if it decompresses to its declared size and matches its CRC (when it has one);
  a chunk whose framing is sound but whose content is not is skipped, and the scan goes on after it.
- The scan stops at the first record that is cut off, has an unknown opcode or cannot be parsed
  (from there on the framing cannot be trusted). It never raises for the file's content, except
  :class:`RecordingError` when the file is not an MCAP file at all or its header record is not whole.

The complete file's summary section is trusted only when the footer's CRC confirms it
(:func:`read_trusted_summary`).
"""

from __future__ import annotations

import dataclasses
import io
import os
import struct
import zlib
from collections.abc import Iterator
from typing import Any, BinaryIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
    Statistics,
)

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, content length
_FOOTER_SIZE = _RECORD_HEAD.size + 8 + 8 + 4
RECORD_SIZE_LIMIT = 1 << 30
"""Largest record the scanner loads [bytes]; a longer one is taken as a corrupted length."""
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
# What parsing a record's content can raise; every other exception is a bug, not a bad file.
_PARSE_ERRORS = (McapError, struct.error, ValueError)


class RecordingError(ValueError):
    """The file cannot be read as a recording; the message names the file and the reason."""


@dataclasses.dataclass
class ScanReport:
    """What a scan found; filled in while the scan runs, final once it ends."""

    path: str
    size: int
    """File size [bytes]."""
    complete: bool = False
    """The file ends with a footer and the closing magic (it was closed properly)."""
    messages: int = 0
    """Messages read (whole chunks plus messages outside chunks)."""
    chunks: int = 0
    """Chunks read and verified."""
    chunks_skipped: int = 0
    """Chunks with sound framing but damaged content (CRC, size, compression), left out."""
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    """Latest log time among the messages read [ns]."""
    readable_bytes: int = 0
    """Offset where the readable part of the file ends [bytes]."""
    stop_reason: str = ""
    """Why the scan ended before a footer ('' for a complete file)."""
    problems: list[str] = dataclasses.field(default_factory=list)
    """One line per skipped (damaged) chunk."""

    def _count(self, messages: list[Message]) -> None:
        for message in messages:
            self.messages += 1
            t = message.log_time
            self.first_log_time_ns = t if self.first_log_time_ns is None else min(self.first_log_time_ns, t)
            self.last_log_time_ns = t if self.last_log_time_ns is None else max(self.last_log_time_ns, t)

    def describe(self) -> str:
        """One line: what was recovered, up to which log time, and why the rest is missing."""
        until = "" if self.last_log_time_ns is None else f" up to log time {self.last_log_time_ns / 1e9:.3f} s"
        skipped = f", {self.chunks_skipped} damaged chunks skipped" if self.chunks_skipped else ""
        end = "" if self.complete else f"; {self.stop_reason}"
        return (f"{self.path}: recovered {self.messages} messages in {self.chunks} chunks{until}"
                f"{skipped} (first {self.readable_bytes} of {self.size} bytes readable){end}")


@dataclasses.dataclass
class Block:
    """A run of records in file order: a chunk's content, or one record outside any chunk."""

    start_time_ns: int | None
    """No message of the block is logged before this [ns] (a chunk's message_start_time); None for a
    block without messages."""
    records: list[Any]


@dataclasses.dataclass
class TrustedSummary:
    """The summary section of a complete file, confirmed by the footer's CRC (or written without one)."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    statistics: Statistics | None


class _StopScan(Exception):
    """Internal: the record at hand cannot be trusted, and nothing after it either."""


class _StrictStream(ReadDataStream):
    """A ReadDataStream over bytes that refuses short reads (the mcap one returns what is there)."""

    def read(self, length: int) -> bytes:
        if length < 0:
            raise EndOfFile()
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def _stream(data: bytes) -> _StrictStream:
    return _StrictStream(io.BytesIO(data))


def _parse(opcode: int, content: bytes) -> Any:
    stream = _stream(content)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(content))
    record = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata,
              Opcode.ATTACHMENT: Attachment, Opcode.HEADER: Header, Opcode.FOOTER: Footer,
              Opcode.CHUNK: Chunk, Opcode.STATISTICS: Statistics}[opcode].read(stream)
    if stream.count > len(content):  # cannot happen with strict reads; a guard for the invariant
        raise EndOfFile()
    return record


def _decompress(chunk: Chunk) -> bytes:
    if chunk.uncompressed_size > RECORD_SIZE_LIMIT:
        raise ValueError(f"declared uncompressed size {chunk.uncompressed_size} exceeds the limit")
    if chunk.compression == "zstd":
        try:  # streaming: the output grows with the data, never with a declared (maybe corrupt) size
            data = zstandard.ZstdDecompressor().decompressobj().decompress(chunk.data)
        except zstandard.ZstdError as error:
            raise ValueError(f"zstd: {error}") from error
    elif chunk.compression == "lz4":
        import lz4.frame

        try:
            data = lz4.frame.decompress(chunk.data)
        except RuntimeError as error:  # lz4 reports corrupt frames as RuntimeError
            raise ValueError(f"lz4: {error}") from error
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"decompressed to {len(data)} bytes, not the declared {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("CRC mismatch")
    return data


def _chunk_records(chunk: Chunk) -> list[Any]:
    data = _decompress(chunk)
    records, pos = [], 0
    while pos < len(data):
        if len(data) - pos < _RECORD_HEAD.size:
            raise ValueError("record header cut off inside the chunk")
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        pos += _RECORD_HEAD.size
        if length > len(data) - pos:
            raise ValueError("record runs past the end of the chunk")
        if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            records.append(_parse(opcode, data[pos:pos + length]))
        pos += length
    return records


class McapScanner:
    """Scans one MCAP file; iterate :meth:`blocks`, then read :attr:`report`.

    Args:
        path: the file.
        decode_chunks: decompress and verify chunks (needed for messages, schemas and channels); without
            it chunks are stepped over unread, which is enough for metadata and the file's shape.
    """

    def __init__(self, path: str | os.PathLike, decode_chunks: bool = True) -> None:
        self.path = os.fspath(path)
        self.decode_chunks = decode_chunks
        self.report = ScanReport(self.path, 0)

    def blocks(self) -> Iterator[Block]:
        """The file's records outside the summary section, in file order, as far as they are readable.

        Raises:
            RecordingError: the path is not a readable file, or it does not start like an MCAP file.
        """
        try:
            stream = open(self.path, "rb")
        except OSError as error:
            raise RecordingError(f"{self.path}: cannot open: {error.strerror or error}") from error
        with stream:
            self.report.size = size = os.fstat(stream.fileno()).st_size
            _check_magic(stream, size, self.path)
            yield from self._scan(stream, size)

    def run(self) -> ScanReport:
        """Scan the whole file for its report alone (see :meth:`blocks` for what raises)."""
        for _ in self.blocks():
            pass
        return self.report

    def _stop(self, pos: int, reason: str) -> None:
        if pos == len(MAGIC):  # not even the header record: nothing says what the file is
            raise RecordingError(f"{self.path}: an MCAP file without a readable header record ({reason})")
        self.report.readable_bytes = pos
        self.report.stop_reason = reason

    def _scan(self, stream: BinaryIO, size: int) -> Iterator[Block]:
        report = self.report
        pos = len(MAGIC)
        in_summary = False
        while True:
            if size - pos < _RECORD_HEAD.size:
                return self._stop(pos, "the file ends without a footer (the recording was not closed)"
                                  if pos == size else f"a record header is cut off at byte {pos}")
            stream.seek(pos)
            opcode, length = _RECORD_HEAD.unpack(stream.read(_RECORD_HEAD.size))
            body = pos + _RECORD_HEAD.size
            if opcode not in _KNOWN_OPCODES:
                return self._stop(pos, f"unknown record opcode 0x{opcode:02x} at byte {pos} (damaged file)")
            if length > size - body:
                return self._stop(pos, f"the {Opcode(opcode).name.lower()} record at byte {pos} is cut off "
                                       f"({length} bytes declared, {size - body} left)")
            if length > RECORD_SIZE_LIMIT:
                return self._stop(pos, f"the record at byte {pos} declares {length} bytes (damaged length)")
            if pos == len(MAGIC) and opcode != Opcode.HEADER:
                return self._stop(pos, f"a {Opcode(opcode).name.lower()} record comes first")
            end = body + length
            if opcode == Opcode.FOOTER:
                stream.seek(end)
                if size - end == len(MAGIC) and stream.read(len(MAGIC)) == MAGIC:
                    report.complete = True
                    report.readable_bytes = size
                    return None
                return self._stop(pos, f"the footer at byte {pos} is not followed by the closing magic")
            if opcode == Opcode.DATA_END:
                in_summary = True  # what follows repeats the data section's schemas/channels: not yielded
            elif in_summary:
                pass
            elif opcode == Opcode.CHUNK and not self.decode_chunks:
                report.chunks += 1
            elif opcode in (Opcode.CHUNK, Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE,
                            Opcode.METADATA, Opcode.ATTACHMENT):
                try:
                    block = self._read_block(stream, pos, opcode, length)
                except _StopScan as stop:
                    return self._stop(pos, str(stop))
                if block is not None:
                    yield block
            # message indexes, chunk indexes and the like in the data section are derived data: stepped over
            pos = end
            report.readable_bytes = pos

    def _read_block(self, stream: BinaryIO, pos: int, opcode: int, length: int) -> Block | None:
        """The block of one record; None for a skipped chunk. Raises _StopScan when the framing is lost."""
        content = stream.read(length)
        try:
            record = _parse(opcode, content)
        except _PARSE_ERRORS as error:
            if opcode == Opcode.CHUNK:
                return self._skip_chunk(pos, f"unparseable chunk header ({error or type(error).__name__})")
            raise _StopScan(f"the {Opcode(opcode).name.lower()} record at byte {pos} cannot be parsed (damaged)")
        if opcode != Opcode.CHUNK:
            if opcode == Opcode.MESSAGE:
                self.report._count([record])
                return Block(record.log_time, [record])
            return Block(None, [record])
        try:
            records = _chunk_records(record)
        except _PARSE_ERRORS as error:
            return self._skip_chunk(pos, str(error) or type(error).__name__)
        self.report.chunks += 1
        self.report._count([r for r in records if isinstance(r, Message)])
        return Block(record.message_start_time, records)

    def _skip_chunk(self, pos: int, why: str) -> None:
        self.report.chunks_skipped += 1
        self.report.problems.append(f"the chunk at byte {pos} is damaged ({why})")
        return None


def _check_magic(stream: BinaryIO, size: int, path: str) -> None:
    if size == 0:
        raise RecordingError(f"{path}: the file is empty")
    if stream.read(len(MAGIC)) != MAGIC:
        raise RecordingError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")


def read_trusted_summary(path: str | os.PathLike) -> TrustedSummary | None:
    """The summary of a complete file if the footer's CRC confirms it; None for any other file.

    Reads only the end of the file: the footer, then the summary section it points to.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            if size < 2 * len(MAGIC) + _FOOTER_SIZE:
                return None
            stream.seek(size - len(MAGIC) - _FOOTER_SIZE)
            tail = stream.read(_FOOTER_SIZE + len(MAGIC))
            opcode, length = _RECORD_HEAD.unpack_from(tail)
            if tail[-len(MAGIC):] != MAGIC or opcode != Opcode.FOOTER or length != _FOOTER_SIZE - _RECORD_HEAD.size:
                return None
            footer = _parse(Opcode.FOOTER, tail[_RECORD_HEAD.size:_FOOTER_SIZE])
            footer_pos = size - len(MAGIC) - _FOOTER_SIZE
            if not len(MAGIC) <= footer.summary_start < footer_pos:
                return None
            stream.seek(footer.summary_start)
            data = stream.read(footer_pos - footer.summary_start)
    except OSError:
        return None
    except _PARSE_ERRORS:
        return None
    if footer.summary_crc:
        crc = zlib.crc32(tail[:_FOOTER_SIZE - 4], zlib.crc32(data))  # summary + footer up to its crc field
        if crc != footer.summary_crc:
            return None
    return _parse_summary(data)


def _parse_summary(data: bytes) -> TrustedSummary | None:
    schemas, channels, statistics = {}, {}, None
    pos = 0
    try:
        while pos < len(data):
            opcode, length = _RECORD_HEAD.unpack_from(data, pos)
            pos += _RECORD_HEAD.size
            if length > len(data) - pos:
                return None
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.STATISTICS):
                record = _parse(opcode, data[pos:pos + length])
                if opcode == Opcode.SCHEMA:
                    schemas[record.id] = record
                elif opcode == Opcode.CHANNEL:
                    channels[record.id] = record
                else:
                    statistics = record
            pos += length
    except _PARSE_ERRORS:
        return None
    return TrustedSummary(schemas, channels, statistics)
