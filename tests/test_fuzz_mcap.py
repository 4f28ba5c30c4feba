"""Property-based tests (hypothesis) of the recording reader: random bytes, truncations, byte flips.

Whatever the file holds, the reader path (mcap_read, the replay's setup and --recover, the CLIs) gives a
result, possibly partial with a warning, or a RecordingError / exit code 2 with one line; never a
parser's exception. Truncations recover exactly the chunks that lie wholly before the cut; flipped
bytes never make up a message that was not recorded (chunks carry CRCs).
"""

import contextlib
import io
import json
import os
import struct

import numpy as np
import pytest
from geometry_msgs.msg import Point, Pose, PoseArray
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Header as HeaderRecord
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header
from builtin_interfaces.msg import Time

from hetfluid_ros.cli import render, replay
from hetfluid_ros.io import mcap_read
from hetfluid_ros.io.mcap_log import McapRecorder
from hetfluid_ros.io.mcap_recover import recover
from hetfluid_ros.io.mcap_scan import MAGIC, McapScanner, RecordingError

def _header_record() -> bytes:
    builder = RecordBuilder()
    HeaderRecord(profile="ros2", library="fuzz").write(builder)
    return builder.end()


HEADER = MAGIC + _header_record()  # a valid start: the scanner then reads random records
# well-framed records of every known kind with random content: the record parsers themselves
RECORDS = st.tuples(st.sampled_from(sorted(int(op) for op in Opcode)), st.binary(max_size=300)).map(
    lambda r: struct.pack("<BQ", r[0], len(r[1])) + r[1])
FUZZ = settings(max_examples=60, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
TOPICS = {"cloud": "/hetfluid/fluid/points", "poses": "/hetfluid/bodies/poses", "clock": "/clock"}
FRAMES = 30


def _cloud(step: int) -> PointCloud2:
    rng = np.random.default_rng(step)
    cols = rng.normal(size=(40, 5)).astype(np.float32)
    fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
              for i, n in enumerate(("x", "y", "z", "density", "speed"))]
    return PointCloud2(header=Header(stamp=Time(nanosec=step * 1000), frame_id="world"), height=1, width=40,
                       fields=fields, point_step=20, row_step=800, data=cols.tobytes(), is_dense=True)


def _write_recording(path) -> list[tuple[str, int, bytes]]:
    """A small recording in the node's layout with many chunks; returns (topic, log time, CDR bytes)."""
    from rclpy.serialization import serialize_message

    written = []
    with McapRecorder(path, chunk_size_bytes=1500) as rec:
        rec.add_topic(TOPICS["cloud"], PointCloud2, "sensor_data")
        rec.add_topic(TOPICS["poses"], PoseArray, "default")
        rec.add_topic(TOPICS["clock"], Clock, "default")
        rec.add_metadata("hetfluid", {"scene": "no-such-scene.yaml", "device": "cpu", "frame_dt_ns": "1000",
                                      "parameters": json.dumps({"solver.spacing": 0.03}),
                                      "solver_overrides": "{}", "topics": json.dumps(TOPICS)})
        for frame in range(FRAMES):
            t = frame * 1000
            msgs = [(TOPICS["clock"], Clock(clock=Time(nanosec=t))),
                    (TOPICS["poses"], PoseArray(poses=[Pose(position=Point(x=float(frame)))]))]
            if frame % 3 == 0:
                msgs.append((TOPICS["cloud"], _cloud(frame)))
            for topic, msg in msgs:
                rec.write(topic, msg, t)
                written.append((topic, t, serialize_message(msg)))
        rec.add_metadata("hetfluid.summary", {"frames": str(FRAMES)})
    return written


class _Valid(dict):
    def __repr__(self):  # hypothesis prints its arguments: not the whole file
        return "<the valid recording>"


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    path = tmp / "valid.mcap"
    sent = _write_recording(path)
    # the bytes the recorder wrote, which recovery must give back: a second serialisation of the same
    # message may differ in its CDR padding (rclpy leaves those bytes uninitialised), so it is no reference
    written = _raw_messages(path)
    assert [(topic, t) for topic, t, _ in written] == [(topic, t) for topic, t, _ in sent]
    assert all(len(a) == len(b) for (_, _, a), (_, _, b) in zip(written, sent))
    data = path.read_bytes()
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    chunk_indexes = summary.chunk_indexes
    run_metadata = next(m for m in summary.metadata_indexes if m.name == "hetfluid")
    scanner = McapScanner(path)
    per_chunk = [sum(1 for r in b.records if type(r).__name__ == "Message") for b in scanner.blocks()
                 if b.start_time_ns is not None]
    assert len(per_chunk) == len(chunk_indexes) >= 5
    chunk_ends = [(c.chunk_start_offset + c.chunk_length, n) for c, n in zip(chunk_indexes, per_chunk)]
    assert run_metadata.offset + run_metadata.length <= chunk_indexes[0].chunk_start_offset  # written first
    header_end = len(MAGIC) + 9 + int.from_bytes(data[len(MAGIC) + 1:len(MAGIC) + 9], "little")
    return _Valid(tmp=tmp, data=data, written=written, chunk_ends=chunk_ends, header_end=header_end,
                  metadata_end=run_metadata.offset + run_metadata.length)


def _raw_messages(path) -> list[tuple[str, int, bytes]]:
    """(topic, log time, bytes) of a complete file, read by the mcap library."""
    with open(path, "rb") as stream:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(stream).iter_messages(log_time_order=False)]


def _read_everything(path, tmp) -> dict:
    """Every reader entry point on one file; each must return or raise RecordingError."""
    results = {}
    for name, call in (("check", lambda: mcap_read.check(path)),
                       ("topics", lambda: mcap_read.list_topics(path)),
                       ("metadata", lambda: mcap_read.read_metadata(path)),
                       ("range", lambda: mcap_read.log_time_range(path)),
                       ("messages", lambda: list(mcap_read.iter_messages(path))),
                       ("setup", lambda: replay.recording_setup(path))):
        try:
            results[name] = call()
        except RecordingError as error:
            assert str(error), name
            results[name] = error
    out = tmp / "recovered.mcap"
    if out.exists():
        out.unlink()
    try:
        results["recover"] = recover(path, out)
    except RecordingError as error:
        assert not out.exists()  # nothing half-written is left behind
        results["recover"] = error
    else:
        assert mcap_read.check(out).complete
        with open(out, "rb") as stream:
            assert make_reader(stream).get_summary().statistics.message_count == results["recover"].messages_written
        results["recovered"] = _raw_messages(out)
    return results


def _fuzzed(valid, data: bytes):
    path = valid["tmp"] / "fuzzed.mcap"
    path.write_bytes(data)
    return path


@FUZZ
@given(data=st.one_of(st.binary(max_size=3000),
                      st.binary(max_size=3000).map(lambda b: MAGIC + b),
                      st.binary(max_size=3000).map(lambda b: MAGIC + b"\x01" + b),
                      st.binary(max_size=3000).map(lambda b: HEADER + b),
                      st.lists(RECORDS, max_size=12).map(lambda rs: HEADER + b"".join(rs))))
def test_random_bytes_give_a_result_or_a_recording_error(valid, data):
    results = _read_everything(_fuzzed(valid, data), valid["tmp"])
    if not data.startswith(MAGIC):
        assert all(isinstance(r, RecordingError) for r in results.values())


@FUZZ
@given(fraction=st.floats(min_value=0.0, max_value=1.0))
def test_a_truncated_file_recovers_every_chunk_before_the_cut(valid, fraction):
    cut = int(round(fraction * len(valid["data"])))
    results = _read_everything(_fuzzed(valid, valid["data"][:cut]), valid["tmp"])
    if cut < valid["header_end"]:  # not even the header record: not a recording
        assert all(isinstance(r, RecordingError) for r in results.values())
        return
    if cut == len(valid["data"]):
        assert results["check"].complete
        assert results["recovered"] == valid["written"]
        return
    check = results["check"]
    assert not check.complete and check.warning().count("\n") == 0 and "recovered" in check.warning()
    whole_chunks = sum(n for end, n in valid["chunk_ends"] if end <= cut)
    assert check.report.messages == whole_chunks
    assert [(m.topic, m.log_time_ns) for m in results["messages"]] == [(t, lt) for t, lt, _ in
                                                                        valid["written"][:whole_chunks]]
    if cut >= valid["metadata_end"]:  # the run's metadata, written at the start, survives any later cut
        assert results["setup"]["meta"]["device"] == "cpu"
        assert results["recovered"] == valid["written"][:whole_chunks]


@FUZZ
@given(flips=st.lists(st.tuples(st.floats(min_value=0.0, max_value=1.0, exclude_max=True),
                                st.integers(min_value=1, max_value=255)), min_size=1, max_size=8))
def test_flipped_bytes_never_invent_a_message(valid, flips):
    data = bytearray(valid["data"])
    for where, mask in flips:
        data[int(where * len(data))] ^= mask
    results = _read_everything(_fuzzed(valid, bytes(data)), valid["tmp"])
    original = set(valid["written"])
    if "recovered" in results:
        assert set(results["recovered"]) <= original
    if isinstance(results["messages"], list):
        assert {(m.topic, m.log_time_ns) for m in results["messages"]} <= {(t, lt) for t, lt, _ in original}


def _cli(main, argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue()


@settings(FUZZ, max_examples=25)
@given(cut=st.floats(min_value=0.0, max_value=1.0), flip=st.integers(min_value=0, max_value=2**20))
def test_the_tools_end_in_one_line_and_exit_code_2_or_succeed(valid, cut, flip):
    data = bytearray(valid["data"][:int(cut * len(valid["data"]))])
    if data and flip % 2:
        data[flip % len(data)] ^= 0x5A
    path = _fuzzed(valid, bytes(data))
    for name in ("out.mcap", "out.png"):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(valid["tmp"] / name)
    for tool, main, argv in (
            ("hetfluid-replay", replay.main, ["--recover", str(path), str(valid["tmp"] / "out.mcap")]),
            ("hetfluid-render", render.main, [str(path), "--out", str(valid["tmp"] / "out.png"), "--width", "32"])):
        code, err = _cli(main, argv)
        assert code in (0, 2), err
        lines = err.splitlines()
        assert "Traceback" not in err
        assert all(line.startswith((f"{tool}: warning: ", f"{tool}: error: ")) for line in lines), err
        assert len(lines) <= 2 and sum(line.startswith(f"{tool}: error: ") for line in lines) == (code == 2), err
        if code == 2:
            assert lines[-1].startswith(f"{tool}: error: ")


def test_a_damaged_chunk_of_a_complete_file_is_an_error_and_recovery_skips_only_it(valid):
    data = bytearray(valid["data"])
    (first_end, first_count), (second_end, second_count) = valid["chunk_ends"][:2]
    data[(first_end + second_end) // 2] ^= 0xFF  # inside the second chunk's compressed data
    path = _fuzzed(valid, bytes(data))
    with pytest.raises(RecordingError, match="damaged.*--recover"):
        list(mcap_read.iter_messages(path))
    out = valid["tmp"] / "salvaged.mcap"
    if out.exists():
        out.unlink()
    result = recover(path, out)
    assert result.report.chunks_skipped == 1 and result.messages_without_channel == 0
    kept = valid["written"][:first_count] + valid["written"][first_count + second_count:]
    assert _raw_messages(out) == kept


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
                    max_leaves=6)
METADATA_VALUE = st.one_of(st.text(max_size=20), JSON.map(json.dumps),
                           st.dictionaries(st.sampled_from(sorted(TOPICS)), JSON, max_size=3).map(json.dumps))


@settings(FUZZ, max_examples=40)
@given(meta=st.dictionaries(st.sampled_from(["scene", "device", "parameters", "solver_overrides", "topics",
                                             "frame_dt_ns", "scene_yaml"]), METADATA_VALUE))
def test_any_run_metadata_gives_a_setup_or_a_recording_error(valid, meta):
    """The metadata record lies outside the CRC-checked chunks: whatever it says, the tools stay clean."""
    path = valid["tmp"] / "odd_metadata.mcap"
    if path.exists():
        path.unlink()
    with McapRecorder(path) as rec:
        rec.add_topic(TOPICS["cloud"], PointCloud2, "sensor_data")
        rec.add_metadata("hetfluid", meta)
        rec.write(TOPICS["cloud"], _cloud(0), 0)
    try:
        setup = replay.recording_setup(path)
    except RecordingError as error:
        assert str(error)
    else:
        assert all(isinstance(setup[k], dict) for k in ("parameters", "overrides", "topics"))
    png = valid["tmp"] / "odd.png"
    code, err = _cli(render.main, [str(path), "--out", str(png), "--width", "32", "--overwrite"])
    assert code in (0, 2) and "Traceback" not in err and len(err.splitlines()) <= 1, err
