"""A recording node killed with SIGKILL: its file loses at most about a second and recovers completely.

The node runs in its own process (own ROS_DOMAIN_ID, conftest) at real-time pace with /clock on; this
process notes, for every /clock message, the simulated time and the wall time it arrived. After the
kill, the last recovered log time is compared with both clocks: simulated time lost, and wall time
between the arrival of the last recovered frame and the kill. Every wait has a timeout.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from mcap.reader import make_reader
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock

from hetfluid_ros.cli import replay
from hetfluid_ros.io import convert, mcap_read
from test_node_requests import TINY_SCENE

START_TIMEOUT_S = 120.0  # includes Warp kernel compilation on a machine without a cache
RECORD_WALL_S = 3.5  # the kill's phase against the 1 s flushes varies with discovery time, run to run
FLUSH_INTERVAL_S = 1.0  # the node's default (mcap.flush_interval_s)
LOSS_BOUND_S = 1.5  # the flush interval plus the writer's and the kill's latency


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    """Run a recording node for RECORD_WALL_S of wall time after its first frame, then SIGKILL it."""
    tmp = tmp_path_factory.mktemp("crash")
    scene = tmp / "tiny.yaml"
    scene.write_text(TINY_SCENE)
    mcap = tmp / "killed.mcap"
    cmd = [sys.executable, "-m", "hetfluid_ros.ros.node", "--ros-args", "-p", f"scene:={scene}",
           "-p", "device:=cpu", "-p", "real_time_factor:=1.0", "-p", f"mcap.path:={mcap}",
           "-p", "publish_clock:=true", "-p", "max_spheres_per_body:=3000"]
    log = open(tmp / "node.log", "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ), cwd=tmp)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("crash_test_clock", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    arrivals = []  # (simulated time [ns], wall time of arrival [s, monotonic])
    node.create_subscription(Clock, "/clock", lambda m: arrivals.append((convert.ns_from_time(m.clock),
                                                                           time.monotonic())),
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def spin_until(predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert proc.poll() is None, f"the node exited while waiting for {what}:\n" + (tmp / "node.log").read_text()
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            executor.spin_once(timeout_sec=0.05)

    try:
        spin_until(lambda: arrivals, START_TIMEOUT_S, "the node's first /clock")
        first_wall = arrivals[0][1]
        spin_until(lambda: time.monotonic() - first_wall >= RECORD_WALL_S, RECORD_WALL_S + 30, "recording time")
        proc.send_signal(signal.SIGKILL)
        kill_wall = time.monotonic()
        proc.wait(timeout=10)
        # /clock messages already in flight were published before the kill: take them too
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        log.close()
    assert proc.returncode == -signal.SIGKILL
    return {"mcap": mcap, "tmp": tmp, "arrivals": arrivals, "kill_wall": kill_wall}


def test_killed_recording_loses_at_most_about_a_second(killed_run):
    check = mcap_read.check(killed_run["mcap"])
    assert not check.complete and "unfinished recording" in check.warning()
    report = check.report
    assert report.chunks >= 2 and report.messages > 0
    last_ns = report.last_log_time_ns
    arrivals = killed_run["arrivals"]
    sim_at_kill_ns = arrivals[-1][0]  # the node's simulated time when it died (at least)
    sim_lost_s = (sim_at_kill_ns - last_ns) / 1e9
    # wall time from the moment the last recovered frame was live to the kill
    published_wall = min(wall for stamp, wall in arrivals if stamp >= last_ns)
    wall_lost_s = killed_run["kill_wall"] - published_wall
    print(f"\nkill -9 after {arrivals[-1][1] - arrivals[0][1]:.2f} s: {report.messages} messages in "
          f"{report.chunks} chunks recovered, last log time {last_ns / 1e9:.3f} s; simulated time at the kill "
          f"{sim_at_kill_ns / 1e9:.3f} s: lost {sim_lost_s:.3f} s simulated, {wall_lost_s:.3f} s wall")
    assert 0.0 <= sim_lost_s <= LOSS_BOUND_S
    assert wall_lost_s <= LOSS_BOUND_S
    # the run's description was written at the start, so the unfinished file still resimulates
    setup = replay.recording_setup(killed_run["mcap"])
    assert setup["meta"]["device"] == "cpu" and setup["summary"] == {}
    assert setup["parameters"]["mcap.flush_interval_s"] == FLUSH_INTERVAL_S


def test_recovered_file_is_complete_and_decodes_everywhere(killed_run, capsys):
    out = killed_run["tmp"] / "recovered.mcap"
    assert replay.main(["--recover", str(killed_run["mcap"]), str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "warning: unfinished recording" in captured.err
    report = mcap_read.check(killed_run["mcap"]).report
    assert f"recovered {report.messages} messages" in captured.out

    assert mcap_read.check(out).complete
    with open(out, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_count == report.messages and summary.chunk_indexes
    counts = {t.topic: t.message_count for t in mcap_read.list_topics(out)}
    assert counts["/clock"] > 0 and counts["/hetfluid/fluid/points"] > 0 and counts["/hetfluid/bodies/poses"] > 0

    decoded = 0
    with AnyReader([Path(out)]) as reader:  # rosbags' own parser, types from the schemas in the file
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            decoded += 1
    assert decoded == report.messages
    # the same messages as the unfinished file, in the same order
    original = [(m.topic, m.log_time_ns) for m in mcap_read.iter_messages(killed_run["mcap"])]
    assert [(m.topic, m.log_time_ns) for m in mcap_read.iter_messages(out)] == original
    assert mcap_read.read_metadata(out)["recovery"]["stop_reason"] == report.stop_reason
    # and the recovered file is not overwritten by a second recovery
    assert replay.main(["--recover", str(killed_run["mcap"]), str(out)]) == 2
    assert "exists" in capsys.readouterr().err
