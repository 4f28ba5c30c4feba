"""MCAP recording in the rosbag2 layout, written on a background thread.

A file written here is what ``ros2 bag record -s mcap`` on Jazzy would have written for the same
messages: header profile ``ros2``; one schema per message type, encoding ``ros2msg``, holding the
complete message definition (see ``msg_defs``); one channel per topic, message encoding ``cdr``,
with channel metadata ``offered_qos_profiles`` (YAML, as rosbag2_storage/src/rosbag2_storage/qos.cpp
encodes it for bag metadata version 9) and ``topic_type_hash``; compressed chunks with message
indexes and a summary section, so any MCAP/ROS 2 reader (rosbags, Foxglove) can decode it.

Durability: the file is never more than ``flush_interval_s`` (default 1 s) behind. The writer closes
the open chunk on that time bound as well as on its size, and hands the bytes to the OS after each
chunk (full or timed) and after each metadata record, so a killed process (SIGKILL, a crash)
leaves every chunk closed up to the last second, plus the header, schemas, channels and metadata:
everything ``mcap_read`` / ``hetfluid-replay --recover`` need. The summary is written only by
close(). The OS still holds the bytes in its page cache: a power loss may cost more (no fsync).
"""

import atexit
import dataclasses
import os
import queue
import threading
import time
from collections.abc import Mapping
from numbers import Integral
from pathlib import Path
from typing import Any, NamedTuple

import mcap
import yaml
from mcap.writer import CompressionType, Writer
from rclpy.duration import Duration
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSLivelinessPolicy,
    QoSPresetProfiles,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.serialization import serialize_message

from hetfluid_ros.io import bag_metadata, msg_defs, tf_message

PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"

_COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
_RESERVED_CHANNEL_KEYS = ("offered_qos_profiles", "topic_type_hash")
_NANOSECONDS_PER_SECOND = 1_000_000_000
_UINT64_MAX = 2**64 - 1
_FULL_QUEUE_POLL_S = 0.001


class RecorderError(RuntimeError):
    """The background writer failed (e.g. disk full); the file is incomplete."""


class RecorderClosedError(RuntimeError):
    """A write or registration was attempted after close(): it was not recorded."""


# ---------------------------------------------------------------------------------------------
# QoS <-> the YAML text of the channel metadata 'offered_qos_profiles'


def _duration_yaml(name: str, duration: Duration) -> list[str]:
    # rmw_time_t {sec, nsec}; rclpy's infinite duration (2**63-1 ns) becomes RMW_DURATION_INFINITE.
    seconds, nanoseconds = divmod(duration.nanoseconds, _NANOSECONDS_PER_SECOND)
    return [f"  {name}:", f"    sec: {seconds}", f"    nsec: {nanoseconds}"]


def offered_qos_yaml(qos: QoSProfile) -> str:
    """The ``offered_qos_profiles`` text for one publisher, exactly as rosbag2 Jazzy dumps it.

    yaml-cpp block style of a one-item sequence, policies as rmw short names (metadata version 9),
    durations as ``{sec, nsec}``, no trailing newline.
    """
    lines = [
        f"- history: {QoSHistoryPolicy(qos.history).short_key}",
        f"  depth: {qos.depth}",
        f"  reliability: {QoSReliabilityPolicy(qos.reliability).short_key}",
        f"  durability: {QoSDurabilityPolicy(qos.durability).short_key}",
        *_duration_yaml("deadline", qos.deadline),
        *_duration_yaml("lifespan", qos.lifespan),
        f"  liveliness: {QoSLivelinessPolicy(qos.liveliness).short_key}",
        *_duration_yaml("liveliness_lease_duration", qos.liveliness_lease_duration),
        f"  avoid_ros_namespace_conventions: {'true' if qos.avoid_ros_namespace_conventions else 'false'}",
    ]
    return "\n".join(lines)


def _policy(enum_type: type, value: int | str) -> Any:
    # Version 9 writes short names ('reliable'), versions <= 8 wrote the enum integers.
    return enum_type(value) if isinstance(value, int) else enum_type[value.upper()]


def _duration(node: Mapping[str, int]) -> Duration:
    return Duration(nanoseconds=node["sec"] * _NANOSECONDS_PER_SECOND + node["nsec"])


def parse_offered_qos(text: str) -> list[QoSProfile]:
    """QoS profiles from an ``offered_qos_profiles`` text (bag metadata version 9, or <= 8)."""
    profiles = []
    for item in yaml.safe_load(text) or []:
        profiles.append(QoSProfile(
            history=_policy(QoSHistoryPolicy, item["history"]),
            depth=item["depth"],
            reliability=_policy(QoSReliabilityPolicy, item["reliability"]),
            durability=_policy(QoSDurabilityPolicy, item["durability"]),
            deadline=_duration(item["deadline"]),
            lifespan=_duration(item["lifespan"]),
            liveliness=_policy(QoSLivelinessPolicy, item["liveliness"]),
            liveliness_lease_duration=_duration(item["liveliness_lease_duration"]),
            avoid_ros_namespace_conventions=item["avoid_ros_namespace_conventions"],
        ))
    return profiles


def _resolve_qos(qos: str | QoSProfile) -> QoSProfile:
    if isinstance(qos, QoSProfile):
        return qos
    if isinstance(qos, str) and qos.upper() in QoSPresetProfiles.__members__:
        return QoSPresetProfiles.get_from_short_key(qos)
    raise ValueError(
        f"qos must be a rclpy QoSProfile or one of {QoSPresetProfiles.short_keys()}, got {qos!r}"
    )


# ---------------------------------------------------------------------------------------------
# The recorder


class _ChannelRequest(NamedTuple):
    topic: str
    type_name: str
    schema_text: str
    metadata: dict[str, str]


class _MessageRequest(NamedTuple):
    topic: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


class _MetadataRequest(NamedTuple):
    name: str
    data: dict[str, str]


_CLOSE = object()


@dataclasses.dataclass(frozen=True)
class RecorderStats:
    """A snapshot of a recorder's counters."""

    messages_written: int
    """Messages handed to the MCAP writer."""
    bytes_written: int
    """Serialized (CDR) payload of those messages [bytes], before chunk compression."""
    messages_queued: int
    """Messages accepted by write() and not yet written."""
    queue_high_water_messages: int
    """Most messages waiting at once."""
    queue_high_water_bytes: int
    """Most payload waiting at once [bytes]."""
    blocked_writes: int
    """write() calls that found the queue full and waited for the writer."""
    blocked_s: float
    """Total time write() calls spent waiting [s]."""
    over_limit_writes: int
    """Writes queued beyond max_queue_bytes because the writer did not catch up in max_block_s."""


class McapRecorder:
    """Records ROS messages to one MCAP file; the writing happens on a background thread.

    ``write()`` serializes the message on the caller's thread and only enqueues bytes: the
    simulation never waits on the disk. Serializing there is cheap (rclpy's C serializer; large
    arrays are copied once) and it is what makes the record exact: the caller may reuse or mutate
    the message object as soon as write() returns.

    Full queue: the queue is bounded by payload bytes (``max_queue_bytes``). A write() that finds
    it full waits, up to ``max_block_s``, for the writer to catch up (counted in
    ``stats.blocked_writes`` / ``stats.blocked_s``); if the writer is still behind, the message is
    queued anyway beyond the bound (counted in ``stats.over_limit_writes``). No message is
    dropped for lack of space: a node that sees ``over_limit_writes`` grow produces faster than
    its disk writes. If the writer thread fails (disk full), the rest of the queue is discarded
    and every later write() and close() raises RecorderError.

    Shutdown contract: ``close()`` drains the queue, writes the summary and footer and closes the
    file; it is idempotent and may be called from a signal handler (SIGINT/SIGTERM), from another
    thread or from ``__exit__`` - it takes no lock the writer thread needs, so it cannot deadlock
    against an interrupted write(). A write() that a signal handler's close() overtook raises
    RecorderClosedError instead of being lost silently. A recorder still open at interpreter exit
    is closed by an atexit hook; only SIGKILL or os._exit leave a file without its summary, and
    such a file still holds every chunk flushed up to ``flush_interval_s`` before the end.
    The node installs SIGINT/SIGTERM handlers (or relies on rclpy's) that lead to close().

    Thread safety: write(), add_topic() and add_metadata() may be called from several threads.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        compression: str = "zstd",
        chunk_size_bytes: int = 1024 * 1024,
        max_queue_bytes: int = 256 * 1024 * 1024,
        max_block_s: float = 0.5,
        flush_interval_s: float = 1.0,
        bag_metadata: bool = False,
    ) -> None:
        """Create the file (refusing to overwrite one) and start the writer thread.

        Args:
            path: the .mcap file to create; its folder must exist.
            compression: chunk compression, 'zstd' (default) or 'lz4'.
            chunk_size_bytes: uncompressed size at which a chunk is closed [bytes].
            max_queue_bytes: payload that may wait for the writer before write() waits [bytes].
            max_block_s: longest a write() waits for queue space before queuing past the bound [s].
            flush_interval_s: longest a written message waits in an open chunk before the chunk is
                closed and flushed to the OS [s]; bounds what a killed process loses. Smaller values
                cost compression (zstd works per chunk).
            bag_metadata: at close, also write the ``rosbag2`` metadata record (``serialized_metadata``:
                bag version 9, ros_distro, topics with QoS and message counts) that rosbag2's MCAP storage
                writes, so ``ros2 bag info`` treats the file as its own (:mod:`.bag_metadata`).
        """
        if compression not in _COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSIONS)}, got {compression!r}")
        for name, value in (("chunk_size_bytes", chunk_size_bytes), ("max_queue_bytes", max_queue_bytes)):
            if not isinstance(value, Integral) or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not max_block_s >= 0.0:
            raise ValueError(f"max_block_s must be >= 0, got {max_block_s!r}")
        if not (isinstance(flush_interval_s, (int, float)) and 0.0 < flush_interval_s < float("inf")):
            raise ValueError(f"flush_interval_s must be a positive number of seconds, got {flush_interval_s!r}")
        self.path = Path(path)
        self._max_queue_bytes = int(max_queue_bytes)
        self._max_block_s = float(max_block_s)
        self._flush_interval_s = float(flush_interval_s)
        self._bag_metadata = bool(bag_metadata)
        # writer-thread state for the rosbag2 record: topic -> TopicRecord; first/last log time
        self._bag_topics: dict[str, bag_metadata.TopicRecord] = {}
        self._bag_times: list = [None, None]

        self._file = open(self.path, "xb")  # owned, and closed, by the writer thread
        self._writer = Writer(
            self._file, chunk_size=int(chunk_size_bytes), compression=_COMPRESSIONS[compression]
        )
        self._writer.start(profile=PROFILE, library=f"hetfluid_ros; mcap-python/{mcap.__version__}")
        self._file.flush()  # an MCAP file from the first moment, even if the process dies now

        # SimpleQueue.put is reentrant (safe inside a signal handler) and needs no Python lock.
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        # Producer-side state; reentrant so that close() in a signal handler can take it even when
        # the interrupted main thread holds it. The writer thread never takes it.
        self._producer_lock = threading.RLock()
        self._closed = False
        self._topics: dict[str, tuple[str, type]] = {}  # topic -> (type name, message class)
        self._enqueued_messages = 0
        self._enqueued_bytes = 0
        self._high_water_messages = 0
        self._high_water_bytes = 0
        self._blocked_writes = 0
        self._blocked_s = 0.0
        self._over_limit_writes = 0
        # Writer-thread state: written by that thread only, read by anyone.
        self._retired_messages = 0  # taken off the queue, written or (after an error) discarded
        self._retired_bytes = 0
        self._written_messages = 0
        self._written_bytes = 0
        self._error: BaseException | None = None

        self._thread = threading.Thread(target=self._run, name=f"mcap-writer {self.path.name}", daemon=True)
        self._thread.start()
        # Daemon thread + atexit: interpreter exit does not wait on a forgotten recorder, and the
        # hook (run while daemon threads still live) finishes its file.
        atexit.register(self.close)

    # -- public API ---------------------------------------------------------------------------

    def add_topic(
        self,
        topic: str,
        msg_type: str | type,
        qos: str | QoSProfile,
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        """Register a topic: its schema (once per type) and its channel.

        Args:
            topic: fully qualified topic name, e.g. '/hetfluid/particles'.
            msg_type: 'pkg/msg/Type' (or 'pkg/Type') or the generated message class.
            qos: the profile the topic is published with: a rclpy QoSProfile or a preset short key
                ('sensor_data', 'default', 'system_default', ...). For a recorded input command,
                pass the subscription's profile.
            metadata: extra channel metadata (str -> str); the keys 'offered_qos_profiles' and
                'topic_type_hash' are written by the recorder and may not be given.

        Re-adding a topic with the same type is a no-op; with another type it raises ValueError.
        """
        if not isinstance(topic, str) or not topic.startswith("/"):
            raise ValueError(f"topic must be a fully qualified name starting with '/', got {topic!r}")
        type_name = msg_defs.canonical_type_name(
            msg_type if isinstance(msg_type, str) else msg_defs.type_name_of(msg_type)
        )
        msg_class = msg_defs.message_class(type_name)
        schema_text = msg_defs.full_text(type_name)
        channel_metadata = _string_map("metadata", metadata or {})
        reserved = sorted(set(channel_metadata) & set(_RESERVED_CHANNEL_KEYS))
        if reserved:
            raise ValueError(f"metadata may not set {reserved}: the recorder writes them")
        channel_metadata = {
            "offered_qos_profiles": offered_qos_yaml(_resolve_qos(qos)),
            "topic_type_hash": msg_defs.type_hash(type_name),
            **channel_metadata,
        }
        with self._producer_lock:
            self._raise_if_unusable()
            known = self._topics.get(topic)
            if known is not None:
                if known[0] != type_name:
                    raise ValueError(f"topic {topic!r} was added with type {known[0]}, not {type_name}")
                return
            self._topics[topic] = (type_name, msg_class)
            self._queue.put(_ChannelRequest(topic, type_name, schema_text, channel_metadata))

    def write(self, topic: str, msg: Any, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Serialize ``msg`` (on this thread) and queue it for the file.

        Args:
            topic: a topic registered with add_topic().
            msg: an instance of the topic's message class.
            log_time_ns: when the message was published or applied [ns], the time replay orders by
                (ROS clock of the node: wall time, or sim time with use_sim_time).
            publish_time_ns: the message's own publish time [ns]; defaults to log_time_ns.
        """
        entry = self._topics.get(topic)
        if entry is None:
            raise ValueError(f"topic {topic!r} was not added with add_topic()")
        if type(msg) is not entry[1]:
            got = f"{type(msg).__module__}.{type(msg).__name__}"
            raise TypeError(f"topic {topic!r} records {entry[0]}, got {got}")
        data = tf_message.serialize(msg) if type(msg) is tf_message.TFMessageData else serialize_message(msg)
        self.write_serialized(topic, data, log_time_ns, publish_time_ns)

    def write_serialized(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Queue an already CDR-serialized message (e.g. from a raw=True subscription); see write()."""
        if topic not in self._topics:
            raise ValueError(f"topic {topic!r} was not added with add_topic()")
        log_time_ns = _timestamp_ns("log_time_ns", log_time_ns)
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        publish_time_ns = _timestamp_ns("publish_time_ns", publish_time_ns)
        data = bytes(data)
        self._raise_if_unusable()
        self._wait_for_queue_space(len(data))
        with self._producer_lock:
            self._raise_if_unusable()
            self._enqueued_messages += 1
            self._enqueued_bytes += len(data)
            self._high_water_messages = max(self._high_water_messages, self._queued_messages())
            self._high_water_bytes = max(self._high_water_bytes, self._queued_bytes())
            self._queue.put(_MessageRequest(topic, data, log_time_ns, publish_time_ns))
            # Holding the lock, only a signal handler on this thread can have closed us meanwhile.
            # If it did so before the put, the writer thread is gone and the message sits behind
            # the end marker, alone in the queue; if after, the message was written.
            if self._closed and not self._queue.empty():
                raise RecorderClosedError(
                    f"recorder {self.path} was closed during write(); the message was not recorded"
                )

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an MCAP metadata record, e.g. ``add_metadata('hetfluid', {'scene': 'dam_break'})``."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"metadata name must be a non-empty string, got {name!r}")
        request = _MetadataRequest(name, _string_map(f"metadata record {name!r}", data))
        with self._producer_lock:
            self._raise_if_unusable()
            self._queue.put(request)

    def close(self) -> None:
        """Write everything queued, finish the file (summary, footer) and close it.

        Idempotent and safe from a signal handler or another thread; blocks until the file is
        complete. Raises RecorderError if the writer thread failed.
        """
        with self._producer_lock:
            first_call = not self._closed
            self._closed = True
        if first_call:
            self._queue.put(_CLOSE)
            atexit.unregister(self.close)
        self._thread.join()
        if self._error is not None:
            raise RecorderError(f"writing {self.path} failed: {self._error!r}") from self._error

    @property
    def stats(self) -> RecorderStats:
        """A snapshot of the counters (see RecorderStats)."""
        with self._producer_lock:
            return RecorderStats(
                messages_written=self._written_messages,
                bytes_written=self._written_bytes,
                messages_queued=self._queued_messages(),
                queue_high_water_messages=self._high_water_messages,
                queue_high_water_bytes=self._high_water_bytes,
                blocked_writes=self._blocked_writes,
                blocked_s=self._blocked_s,
                over_limit_writes=self._over_limit_writes,
            )

    def __enter__(self) -> "McapRecorder":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- producer side ------------------------------------------------------------------------

    def _queued_messages(self) -> int:
        return self._enqueued_messages - self._retired_messages

    def _queued_bytes(self) -> int:
        return self._enqueued_bytes - self._retired_bytes

    def _raise_if_unusable(self) -> None:
        if self._error is not None:
            raise RecorderError(f"writing {self.path} failed: {self._error!r}") from self._error
        if self._closed:
            raise RecorderClosedError(f"recorder {self.path} is closed")

    def _wait_for_queue_space(self, size: int) -> None:
        def full() -> bool:
            queued = self._queued_bytes()
            return queued > 0 and queued + size > self._max_queue_bytes

        if not full():
            return
        # Polling with sleep holds no lock, so a signal handler's close() can always proceed.
        start = time.monotonic()
        while full() and time.monotonic() - start < self._max_block_s and self._thread.is_alive():
            time.sleep(_FULL_QUEUE_POLL_S)
        with self._producer_lock:
            self._blocked_writes += 1
            self._blocked_s += time.monotonic() - start
            if full():
                self._over_limit_writes += 1

    # -- writer thread ------------------------------------------------------------------------

    def _run(self) -> None:
        requests = self._queue
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        flush_by: float | None = None  # monotonic deadline for the oldest message not yet flushed
        while True:
            timeout = None if flush_by is None else max(0.0, flush_by - time.monotonic())
            try:
                request = requests.get(timeout=timeout)
            except queue.Empty:
                request = None
            if request is _CLOSE:
                break
            if request is not None and self._error is None:
                try:
                    position = self._file.tell()
                    self._handle(request, schema_ids, channel_ids)
                    if self._file.tell() != position:  # a full chunk or a metadata record: on to the OS now
                        self._file.flush()
                    if isinstance(request, _MessageRequest) and flush_by is None:
                        flush_by = time.monotonic() + self._flush_interval_s
                except Exception as error:  # reported by the next write() and by close()
                    self._error = error
            if isinstance(request, _MessageRequest):
                self._retired_bytes += len(request.data)
                self._retired_messages += 1
            if flush_by is not None and time.monotonic() >= flush_by:
                flush_by = None
                if self._error is None:
                    try:
                        self._writer.flush()  # closes the open chunk, writes it and flushes the file
                    except Exception as error:  # reported by the next write() and by close()
                        self._error = error
        try:
            if self._error is None and self._bag_metadata:
                self._write_bag_metadata()
            if self._error is None:
                self._writer.finish()
        except Exception as error:  # reported by close()
            self._error = error
        finally:
            self._file.close()

    def _write_bag_metadata(self) -> None:
        first, last = self._bag_times
        text = bag_metadata.serialized_metadata(self.path.name, list(self._bag_topics.values()), first, last,
                                                self._written_messages)
        self._writer.add_metadata(bag_metadata.METADATA_NAME, {bag_metadata.METADATA_KEY: text})

    def _handle(self, request: Any, schema_ids: dict[str, int], channel_ids: dict[str, int]) -> None:
        if isinstance(request, _MessageRequest):
            self._writer.add_message(
                channel_ids[request.topic], request.log_time_ns, request.data, request.publish_time_ns
            )
            self._written_messages += 1
            self._written_bytes += len(request.data)
            self._bag_topics[request.topic].message_count += 1
            t = request.log_time_ns
            first, last = self._bag_times
            self._bag_times = [t if first is None else min(first, t), t if last is None else max(last, t)]
        elif isinstance(request, _ChannelRequest):
            if request.type_name not in schema_ids:
                schema_ids[request.type_name] = self._writer.register_schema(
                    request.type_name, SCHEMA_ENCODING, request.schema_text.encode("utf-8")
                )
            channel_ids[request.topic] = self._writer.register_channel(
                request.topic, MESSAGE_ENCODING, schema_ids[request.type_name], request.metadata
            )
            self._bag_topics[request.topic] = bag_metadata.TopicRecord(
                request.topic, request.type_name, MESSAGE_ENCODING, request.metadata["offered_qos_profiles"],
                request.metadata["topic_type_hash"])
        else:
            self._writer.add_metadata(request.name, request.data)


def _timestamp_ns(name: str, value: int) -> int:
    if not isinstance(value, Integral) or isinstance(value, bool):
        raise TypeError(f"{name} must be an integer number of nanoseconds, got {value!r}")
    if not 0 <= value <= _UINT64_MAX:
        raise ValueError(f"{name} must be in [0, 2**64) ns, got {value}")
    return int(value)


def _string_map(name: str, data: Mapping[str, str]) -> dict[str, str]:
    if not isinstance(data, Mapping):
        raise TypeError(f"{name} must be a mapping of str to str, got {type(data).__name__}")
    bad = [key for key, value in data.items() if not isinstance(key, str) or not isinstance(value, str)]
    if bad:
        raise TypeError(f"{name} must map str to str; bad entries for keys {bad!r}")
    return dict(data)
