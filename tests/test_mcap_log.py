"""MCAP logging: rosbag2-format round trips, an independent decoder (rosbags), shutdown by signal."""

import array
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped
from mcap.reader import make_reader
from rclpy.qos import QoSPresetProfiles, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from hetfluid_ros.io import mcap_read, msg_defs
from hetfluid_ros.io.mcap_log import (
    McapRecorder,
    RecorderClosedError,
    offered_qos_yaml,
    parse_offered_qos,
)

SEPARATOR = "=" * 80
SIGNAL_TIMEOUT_S = 10.0

SENSOR_DATA_QOS_YAML = (
    "- history: keep_last\n"
    "  depth: 5\n"
    "  reliability: best_effort\n"
    "  durability: volatile\n"
    "  deadline:\n    sec: 0\n    nsec: 0\n"
    "  lifespan:\n    sec: 0\n    nsec: 0\n"
    "  liveliness: system_default\n"
    "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
    "  avoid_ros_namespace_conventions: false"
)


# -- sample messages (float32 fields hold values float32 represents exactly) -------------------

def _header(step: int) -> Header:
    return Header(stamp=Time(sec=step, nanosec=1000 * step), frame_id="world")


def _cloud(step: int) -> PointCloud2:
    xyz = np.random.default_rng(step).normal(size=(50, 3)).astype(np.float32)
    fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
              for i, name in enumerate("xyz")]
    return PointCloud2(header=_header(step), height=1, width=len(xyz), fields=fields, is_bigendian=False,
                       point_step=12, row_step=12 * len(xyz), data=xyz.tobytes(), is_dense=True)


def _poses(step: int) -> PoseArray:
    poses = [Pose(position=Point(x=0.1 * i + step, y=-2.0, z=1e-3 * i)) for i in range(4)]
    return PoseArray(header=_header(step), poses=poses)


def _markers(step: int) -> MarkerArray:
    marker = Marker(header=_header(step), ns="bodies", id=step, type=Marker.SPHERE_LIST, action=Marker.ADD,
                    lifetime=Duration(sec=1, nanosec=5), color=ColorRGBA(r=0.5, g=0.25, b=1.0, a=1.0),
                    points=[Point(x=float(i), y=0.5, z=step * 0.3) for i in range(3)],
                    colors=[ColorRGBA(r=0.125, a=1.0)] * 3, text="teapot")
    return MarkerArray(markers=[marker, Marker(header=_header(step), ns="static", action=Marker.DELETEALL)])


def _diagnostics(step: int) -> DiagnosticArray:
    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name="hetfluid/step", message="slow substep",
                              hardware_id="cuda:0", values=[KeyValue(key="dt_s", value=f"{1e-4 * step:.6f}")])
    return DiagnosticArray(header=_header(step), status=[status])


def _clock(step: int) -> Clock:
    return Clock(clock=Time(sec=step, nanosec=250))


def _command(step: int) -> PoseStamped:
    return PoseStamped(header=_header(step), pose=Pose(position=Point(x=1.0, y=2.0, z=3.0 + step)))


TOPICS = {  # topic: (type name, qos, message factory)
    "/hetfluid/particles": ("sensor_msgs/msg/PointCloud2", "sensor_data", _cloud),
    "/hetfluid/body_poses": ("geometry_msgs/msg/PoseArray", "default", _poses),
    "/hetfluid/markers": ("visualization_msgs/msg/MarkerArray", "default", _markers),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", "default", _diagnostics),
    "/clock": ("rosgraph_msgs/msg/Clock", "default", _clock),
    "/hetfluid/cmd/body_pose": ("geometry_msgs/msg/PoseStamped", "default", _command),
}
STEPS = 5
RUN_METADATA = {"scene": "dam_break", "device": "cpu", "version": "0.1.0"}


def _record_all(path, compression="zstd"):
    """Record every topic STEPS times; returns {topic: [(log_time_ns, message)]} as written."""
    written = {topic: [] for topic in TOPICS}
    with McapRecorder(path, compression=compression) as recorder:
        for topic, (type_name, qos, _) in TOPICS.items():
            recorder.add_topic(topic, type_name, qos)
        recorder.add_metadata("hetfluid", RUN_METADATA)
        for step in range(STEPS):
            for offset, (topic, (_, _, make)) in enumerate(TOPICS.items()):
                log_time_ns = 1_000_000_000 + step * 1_000_000 + offset
                message = make(step)
                recorder.write(topic, message, log_time_ns)
                written[topic].append((log_time_ns, message))
    assert recorder.stats.messages_written == STEPS * len(TOPICS)
    return written


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "all_topics.mcap"
    return path, _record_all(path)


# -- schema texts ---------------------------------------------------------------------------------

def _installed_msg(type_name: str) -> str:
    package, folder, name = msg_defs.split_type_name(type_name)
    path = os.path.join(sys.prefix, "share", package, folder, name + ".msg")
    with open(path, encoding="utf-8", newline="") as handle:
        return handle.read()


def test_full_text_is_laid_out_as_rosbag2_writes_it():
    section = f"\n{SEPARATOR}\nMSG: {{}}\n{{}}".format
    expected = (_installed_msg("sensor_msgs/msg/PointCloud2")
                + section("sensor_msgs/PointField", _installed_msg("sensor_msgs/msg/PointField"))
                + section("std_msgs/Header", _installed_msg("std_msgs/msg/Header"))
                + section("builtin_interfaces/Time", _installed_msg("builtin_interfaces/msg/Time")))
    assert msg_defs.full_text("sensor_msgs/msg/PointCloud2") == expected
    assert msg_defs.full_text(PointCloud2) == expected
    assert msg_defs.full_text("sensor_msgs/PointCloud2") == expected


def test_full_text_lists_each_dependency_once():
    markers = msg_defs.full_text(MarkerArray).splitlines()
    sections = [line for line in markers if line.startswith("MSG: ")]
    assert len(sections) == len(set(sections))
    assert {"MSG: visualization_msgs/Marker", "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time",
            "MSG: builtin_interfaces/Duration", "MSG: geometry_msgs/Point"} <= set(sections)
    assert all(markers[markers.index(line) - 1] == SEPARATOR for line in sections)


def test_unknown_type_is_a_clear_error():
    with pytest.raises(LookupError, match="no_such_msgs/msg/Nothing"):
        msg_defs.message_class("no_such_msgs/msg/Nothing")
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        msg_defs.full_text("PointCloud2")


# -- QoS text ---------------------------------------------------------------------------------------

def test_offered_qos_yaml_matches_rosbag2_and_parses_back():
    assert offered_qos_yaml(QoSPresetProfiles.SENSOR_DATA.value) == SENSOR_DATA_QOS_YAML
    for preset in QoSPresetProfiles:
        assert parse_offered_qos(offered_qos_yaml(preset.value)) == [preset.value]
    # Bags of metadata version <= 8 (Humble) stored the policies as integers.
    humble = SENSOR_DATA_QOS_YAML.replace("keep_last", "1").replace("best_effort", "2").replace(
        "volatile", "2").replace("system_default", "0")
    assert parse_offered_qos(humble) == [QoSPresetProfiles.SENSOR_DATA.value]


# -- round trip ------------------------------------------------------------------------------------

@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_round_trip_in_rosbag2_layout(tmp_path, compression):
    path = tmp_path / "round_trip.mcap"
    written = _record_all(path, compression)

    with open(path, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {compression}
    assert {s.name: s.encoding for s in summary.schemas.values()} == {
        type_name: "ros2msg" for type_name, _, _ in TOPICS.values()}
    for schema in summary.schemas.values():
        assert schema.data.decode() == msg_defs.full_text(schema.name)
    cloud_schema = next(s for s in summary.schemas.values() if s.name == "sensor_msgs/msg/PointCloud2")
    assert f"\n{SEPARATOR}\nMSG: std_msgs/Header\n" in cloud_schema.data.decode()
    assert f"\n{SEPARATOR}\nMSG: sensor_msgs/PointField\n" in cloud_schema.data.decode()
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
    particles = next(c for c in summary.channels.values() if c.topic == "/hetfluid/particles")
    assert particles.metadata["offered_qos_profiles"] == SENSOR_DATA_QOS_YAML

    topics = {info.topic: info for info in mcap_read.list_topics(path)}
    assert {t: (i.type_name, i.message_count) for t, i in topics.items()} == {
        t: (type_name, STEPS) for t, (type_name, _, _) in TOPICS.items()}
    assert topics["/clock"].offered_qos == [QoSPresetProfiles.DEFAULT.value]
    assert mcap_read.read_metadata(path) == {"hetfluid": RUN_METADATA}

    decoded = {topic: [] for topic in TOPICS}
    for topic, type_name, log_time_ns, message in mcap_read.iter_messages(path):
        assert type_name == TOPICS[topic][0]
        decoded[topic].append((log_time_ns, message))
    assert decoded == written
    assert [m.topic for m in mcap_read.iter_messages(path, topics=["/clock"])] == ["/clock"] * STEPS


# -- independent decoder -----------------------------------------------------------------------------

def _assert_same(ros_value, other, where):
    """Compare an rclpy value with the rosbags-decoded value of the same field."""
    if hasattr(ros_value, "get_fields_and_field_types"):
        for field in ros_value.get_fields_and_field_types():
            _assert_same(getattr(ros_value, field), getattr(other, field), f"{where}.{field}")
    elif isinstance(ros_value, list) and ros_value and hasattr(ros_value[0], "get_fields_and_field_types"):
        assert len(ros_value) == len(other), where
        for index, (mine, theirs) in enumerate(zip(ros_value, other)):
            _assert_same(mine, theirs, f"{where}[{index}]")
    elif isinstance(ros_value, (list, array.array, np.ndarray)):
        np.testing.assert_array_equal(np.asarray(ros_value), np.asarray(other), err_msg=where)
    elif isinstance(ros_value, bytes):  # a 'byte' field: rclpy gives b'\x01', rosbags gives 1
        assert ros_value == bytes([other]), where
    else:
        assert ros_value == other, where


def test_rosbags_decodes_every_message_from_the_schemas_in_the_file(recording):
    path, written = recording
    expected = {topic: iter(messages) for topic, messages in written.items()}
    count = 0
    with RosbagsReader(path) as reader:  # rosbags' own MCAP parser, not the mcap package
        typestores = {}
        for connection in reader.connections:
            assert connection.ext.serialization_format == "cdr"
            assert connection.msgdef.format.name == "MSG"
            types = get_types_from_msg(connection.msgdef.data, connection.msgtype)
            sections = [line[5:] for line in connection.msgdef.data.splitlines() if line.startswith("MSG: ")]
            # Every type comes from the text in the file, none from rosbags' built-in stores.
            assert set(types) == {connection.msgtype, *map(msg_defs.canonical_type_name, sections)}
            typestore = get_typestore(Stores.EMPTY)
            typestore.register(types)
            typestores[connection.id] = typestore
            qos = connection.ext.offered_qos_profiles
            assert len(qos) == 1
            expected_reliability = "BEST_EFFORT" if connection.topic == "/hetfluid/particles" else "RELIABLE"
            assert qos[0].reliability.name == expected_reliability
        for connection, log_time_ns, raw in reader.messages():
            decoded = typestores[connection.id].deserialize_cdr(raw, connection.msgtype)
            expected_time, expected_message = next(expected[connection.topic])
            assert log_time_ns == expected_time
            _assert_same(expected_message, decoded, connection.topic)
            count += 1
    assert count == STEPS * len(TOPICS)


# -- queue and API contract -----------------------------------------------------------------------

def test_full_queue_blocks_briefly_then_grows_and_drops_nothing(tmp_path):
    path = tmp_path / "slow_disk.mcap"
    cloud = _cloud(0)
    size = len(cloud.data) + 200
    recorder = McapRecorder(path, max_queue_bytes=size, max_block_s=0.02)
    # Stall the writer thread's disk writes until disk_free is set: the queue fills deterministically.
    disk_free = threading.Event()
    real_add_message = recorder._writer.add_message

    def slow_add_message(*args, **kwargs):
        disk_free.wait(SIGNAL_TIMEOUT_S)
        real_add_message(*args, **kwargs)

    recorder._writer.add_message = slow_add_message
    recorder.add_topic("/cloud", PointCloud2, "sensor_data")
    for step in range(4):
        recorder.write("/cloud", cloud, step)
    stats = recorder.stats
    assert stats.blocked_writes >= 2 and stats.over_limit_writes >= 2 and stats.blocked_s > 0.0
    assert stats.queue_high_water_messages >= 3
    disk_free.set()
    recorder.close()
    assert recorder.stats.messages_written == 4 and recorder.stats.messages_queued == 0
    assert [t.message_count for t in mcap_read.list_topics(path)] == [4]


def test_misuse_raises_clear_errors(tmp_path):
    path = tmp_path / "contract.mcap"
    recorder = McapRecorder(path)
    with pytest.raises(ValueError, match="qos"):
        recorder.add_topic("/cloud", PointCloud2, "very_reliable")
    with pytest.raises(ValueError, match="'/'"):
        recorder.add_topic("cloud", PointCloud2, "sensor_data")
    with pytest.raises(ValueError, match="offered_qos_profiles"):
        recorder.add_topic("/cloud", PointCloud2, "sensor_data", {"offered_qos_profiles": "[]"})
    recorder.add_topic("/cloud", PointCloud2, QoSProfile(depth=3, reliability=ReliabilityPolicy.BEST_EFFORT))
    recorder.add_topic("/cloud", "sensor_msgs/PointCloud2", "sensor_data")  # same type: no-op
    with pytest.raises(ValueError, match="PointCloud2"):
        recorder.add_topic("/cloud", Clock, "default")
    with pytest.raises(ValueError, match="add_topic"):
        recorder.write("/unknown", _clock(0), 0)
    with pytest.raises(TypeError, match="PointCloud2"):
        recorder.write("/cloud", _clock(0), 0)
    with pytest.raises(ValueError, match="log_time_ns"):
        recorder.write("/cloud", _cloud(0), -1)
    with pytest.raises(TypeError, match="metadata"):
        recorder.add_metadata("hetfluid", {"steps": 3})
    recorder.close()
    recorder.close()  # idempotent
    with pytest.raises(RecorderClosedError):
        recorder.write("/cloud", _cloud(0), 0)
    with pytest.raises(FileExistsError):
        McapRecorder(path)


@pytest.mark.parametrize("closed_before_put", [True, False], ids=["before_put", "after_put"])
def test_close_overtaking_a_write_never_loses_it_silently(tmp_path, closed_before_put):
    """A signal handler's close() may run at any point of write(); simulate the two that matter."""
    recorder = McapRecorder(tmp_path / "overtaken.mcap")
    recorder.add_topic("/clock", Clock, "default")
    recorder.write("/clock", _clock(0), 0)
    real_queue = recorder._queue

    class HandlerFiresDuringPut:  # the writer thread keeps reading real_queue
        def put(self, item):
            is_message = hasattr(item, "log_time_ns")
            if is_message and closed_before_put:
                recorder.close()
            real_queue.put(item)
            if is_message and not closed_before_put:
                recorder.close()

        def empty(self):
            return real_queue.empty()

    recorder._queue = HandlerFiresDuringPut()
    if closed_before_put:
        with pytest.raises(RecorderClosedError, match="not recorded"):
            recorder.write("/clock", _clock(1), 1)
    else:
        recorder.write("/clock", _clock(1), 1)
    recorded = [m.log_time_ns for m in mcap_read.iter_messages(recorder.path)]
    assert recorded == ([0] if closed_before_put else [0, 1])


# -- shutdown by signal and at interpreter exit ---------------------------------------------------

HELPER = textwrap.dedent("""
    import signal, sys
    import numpy as np
    from sensor_msgs.msg import PointCloud2
    from hetfluid_ros.io.mcap_log import McapRecorder

    path, mode, ready_after = sys.argv[1], sys.argv[2], int(sys.argv[3])
    recorder = McapRecorder(path)
    recorder.add_topic("/cloud", PointCloud2, "sensor_data")

    def shut_down(signum, frame):  # what the node's handler does
        recorder.close()
        print("closed", recorder.stats.messages_written, flush=True)
        sys.exit(0)

    if mode == "handler":
        signal.signal(signal.SIGTERM, shut_down)
        signal.signal(signal.SIGINT, shut_down)
    cloud = PointCloud2(height=1, width=25000, point_step=12, row_step=300000,
                        data=np.ones(300000, np.uint8).tobytes())
    step = 0
    while True:
        recorder.write("/cloud", cloud, step)
        step += 1
        if step == ready_after:
            print("ready", flush=True)
            if mode == "exit_without_close":
                break
""")


def _run_helper(tmp_path, mode, ready_after, signum=None):
    script = tmp_path / "recorder_helper.py"
    script.write_text(HELPER)
    path = tmp_path / f"{mode}.mcap"
    child = subprocess.Popen([sys.executable, str(script), str(path), mode, str(ready_after)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == "ready\n"  # blocks until the child has written enough
        if signum is not None:
            child.send_signal(signum)
        stdout, stderr = child.communicate(timeout=SIGNAL_TIMEOUT_S)
    finally:
        child.kill()
    return path, child.returncode, stdout, stderr


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_handler_close_leaves_a_complete_file(tmp_path, signum):
    path, returncode, stdout, stderr = _run_helper(tmp_path, "handler", 20, signum)
    assert returncode == 0, stderr
    messages_written = int(stdout.split()[-1])
    (topic,) = mcap_read.list_topics(path)
    assert topic.message_count == messages_written >= 20
    assert sum(1 for _ in mcap_read.iter_messages(path)) == messages_written
    with RosbagsReader(path) as reader:
        assert reader.message_count == messages_written


def test_keyboard_interrupt_without_handler_is_finished_at_exit(tmp_path):
    path, _, _, stderr = _run_helper(tmp_path, "no_handler", 20, signal.SIGINT)
    assert "KeyboardInterrupt" in stderr
    (topic,) = mcap_read.list_topics(path)
    assert topic.message_count >= 20
    assert sum(1 for _ in mcap_read.iter_messages(path)) == topic.message_count


def test_recorder_left_open_is_finished_at_exit(tmp_path):
    path, returncode, _, stderr = _run_helper(tmp_path, "exit_without_close", 7)
    assert returncode == 0, stderr
    assert [t.message_count for t in mcap_read.list_topics(path)] == [7]


# -- durability: what a killed process leaves -----------------------------------------------------

def _wait_until(predicate, what):
    deadline = time.monotonic() + SIGNAL_TIMEOUT_S
    while not predicate():
        assert time.monotonic() < deadline, f"{what} never reached the file"
        time.sleep(0.01)  # polling another thread's file writes: there is nothing to wait on


def test_open_chunk_reaches_the_os_within_the_flush_interval(tmp_path):
    """Without close(), a written message is readable from the file within flush_interval_s."""
    path = tmp_path / "open.mcap"
    recorder = McapRecorder(path, flush_interval_s=0.2)
    try:
        recorder.add_topic("/clock", Clock, "default")
        recorder.add_metadata("hetfluid", RUN_METADATA)
        _wait_until(lambda: mcap_read.read_metadata(path) == {"hetfluid": RUN_METADATA}, "the metadata")
        recorder.write("/clock", _clock(0), 5)
        written = time.monotonic()
        _wait_until(lambda: mcap_read.check(path).report.messages == 1, "the message")
        assert time.monotonic() - written < 0.2 + 0.5  # the interval, plus scheduling slack
        check = mcap_read.check(path)
        assert not check.complete and check.report.last_log_time_ns == 5
        assert [m.log_time_ns for m in mcap_read.iter_messages(path)] == [5]
    finally:
        recorder.close()
    assert mcap_read.check(path).complete


def test_flush_interval_must_be_positive(tmp_path):
    for bad in (0, -1.0, float("inf"), float("nan"), "1"):
        with pytest.raises(ValueError, match="flush_interval_s"):
            McapRecorder(tmp_path / f"bad_{bad}.mcap", flush_interval_s=bad)


def test_a_full_chunk_reaches_the_os_at_once(tmp_path):
    """A chunk closed by size is flushed to the OS without waiting for the time bound."""
    path = tmp_path / "full_chunks.mcap"
    recorder = McapRecorder(path, chunk_size_bytes=4096, flush_interval_s=3600.0)
    try:
        recorder.add_topic("/cloud", PointCloud2, "sensor_data")
        for step in range(12):  # ~1.3 KB each: a chunk closes every few messages
            recorder.write("/cloud", _cloud(step), step)
        _wait_until(lambda: mcap_read.check(path).report.chunks >= 2, "the full chunks")
        report = mcap_read.check(path).report
        assert 0 < report.messages < 12 and report.last_log_time_ns < 11  # the open chunk is not written yet
    finally:
        recorder.close()
