"""The node in this process (own rclpy context), to inject failures: NaN state, divergence, mesh load."""

import math
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import UInt32
from std_srvs.srv import SetBool, Trigger

from hetfluid_ros.io import convert
from hetfluid_ros.ros.node import HetfluidNode
from hetfluid_ros.sim.world import SimulationDiverged
from test_node_requests import TINY_SCENE

WAIT_S = 30.0


@pytest.fixture
def running(tmp_path):
    scene = tmp_path / "tiny.yaml"
    scene.write_text(TINY_SCENE)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = HetfluidNode(context=ctx, parameter_overrides=[
        Parameter("scene", value=str(scene)), Parameter("device", value="cpu"),
        Parameter("publish.status_rate", value=20.0), Parameter("real_time_factor", value=1.0)])
    client = rclpy.create_node("inprocess_client", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(client)
    got = {"clouds": [], "status": []}
    client.create_subscription(PointCloud2, "/hetfluid/fluid/points", got["clouds"].append, qos_profile_sensor_data)
    client.create_subscription(DiagnosticArray, "/hetfluid/status", got["status"].append, QoSProfile(depth=500))

    def wait_for(pred, what):
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            if pred():
                return
            ex.spin_once(timeout_sec=0.05)
        raise AssertionError(f"timed out waiting for {what}")

    try:
        yield node, client, ex, got, wait_for
    finally:
        node.stop()
        node.destroy_node()
        client.destroy_node()
        rclpy.shutdown(context=ctx)


def _sim(got):
    return [s for a in got["status"] for s in a.status if s.name == "hetfluid: simulation"]


def test_a_non_finite_frame_is_skipped_and_reported(running):
    node, client, ex, got, wait_for = running
    wait_for(lambda: got["clouds"], "a first cloud")
    world = node.runner.world
    real_densities = world.densities

    def poisoned():
        rho = real_densities()
        rho[0] = math.nan
        return rho

    world.densities = poisoned  # read by the output builder only, so the physics stays healthy
    n_status = len(got["status"])
    wait_for(lambda: any(s.level == DiagnosticStatus.ERROR and "not published" in s.message
                         for a in got["status"][n_status:] for s in a.status), "an error status")
    seen = len(got["clouds"])
    frame = node.runner.frame_index
    wait_for(lambda: node.runner.frame_index > frame + 5, "stepping to continue")
    ex.spin_once(timeout_sec=0.1)
    # at most one cloud was in flight when the poison went in; none after
    assert len(got["clouds"]) <= seen + 1
    for c in got["clouds"]:
        assert all(np.isfinite(v).all() for v in convert.cloud_to_numpy(c).values())
    del world.densities
    wait_for(lambda: len(got["clouds"]) > seen + 2, "clouds again")


def test_divergence_waits_for_reset(running):
    node, client, ex, got, wait_for = running
    wait_for(lambda: _sim(got), "a first status")
    runner = node.runner
    real_step = runner.world.step_frame

    def diverge(*a, **k):
        raise SimulationDiverged("injected for the test")

    runner.world.step_frame = diverge
    wait_for(lambda: any(s.level == DiagnosticStatus.ERROR and "injected" in s.message for s in _sim(got)),
             "the divergence status")
    frame = runner.frame_index
    del runner.world.step_frame
    assert real_step is not None
    n = len(got["status"])
    wait_for(lambda: len(got["status"]) > n + 3, "statuses while waiting")
    assert runner.frame_index == frame  # no stepping until ~/reset
    pause, step = client.create_client(SetBool, "/hetfluid/pause"), client.create_client(Trigger, "/hetfluid/step")
    for cli, req in ((pause, SetBool.Request(data=True)), (step, Trigger.Request()),
                     (pause, SetBool.Request(data=False))):
        assert cli.wait_for_service(timeout_sec=WAIT_S)
        future = cli.call_async(req)
        ex.spin_until_future_complete(future, timeout_sec=WAIT_S)
        if cli is step:
            assert not future.result().success and "reset" in future.result().message
    reset = client.create_client(Trigger, "/hetfluid/reset")
    assert reset.wait_for_service(timeout_sec=WAIT_S)
    future = reset.call_async(Trigger.Request())
    ex.spin_until_future_complete(future, timeout_sec=WAIT_S)
    assert future.result().success
    wait_for(lambda: runner.frame_index > frame + 3, "stepping after the reset")
    assert node.error is None


def test_an_input_bag_replayed_drives_a_running_node(running, tmp_path):
    import os
    import subprocess
    import sys

    from std_msgs.msg import Empty
    from visualization_msgs.msg import MarkerArray

    from hetfluid_ros.ros.recording import SessionRecorder, default_topics
    from test_node_requests import marker

    node, client, ex, got, wait_for = running
    bag = tmp_path / "inputs.mcap"
    dt_ns = node.runner.frame_dt_ns
    rec = SessionRecorder(str(bag), default_topics(), {"scene": "x", "parameters": {}, "solver_overrides": {}},
                          outputs=(), requests=("spawn", "fluid_add", "reset"))
    rec.request("spawn", MarkerArray(markers=[marker(ns="replayed", id_=5, pos=(0.2, 0.15, 0.3))]), 1)
    rec.request("fluid_add", marker(pos=(0.3, 0.15, 0.2), scale=(0.06, 0.06, 0.06)), 10 * dt_ns + 1)
    rec.request("reset", Empty(), 30 * dt_ns + 1)
    rec.close()

    def results(target):
        return [convert.diagnostic_values(s) for a in got["status"] for s in a.status
                if s.name.startswith("hetfluid: request") and convert.diagnostic_values(s)["target"] == target]

    proc = subprocess.Popen([sys.executable, "-m", "hetfluid_ros.cli.replay", str(bag), "--inputs-only", "--quiet"],
                            env=dict(os.environ))
    try:
        wait_for(lambda: results("world"), "the replayed reset")
        assert proc.wait(timeout=WAIT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert results("replayed/5")[0]["accepted"] == "true"
    assert results("fluid")[0]["accepted"] == "true"
    frames = [int(results(t)[0]["frame"]) for t in ("replayed/5", "fluid", "world")]
    assert frames == sorted(frames) and frames[2] > frames[0]  # applied in recorded order, paced
    assert node.runner.body_count() == 0  # the reset removed the replayed body


def test_status_keeps_its_wall_clock_rate_while_a_frame_is_slow(running):
    node, client, ex, got, wait_for = running
    wait_for(lambda: _sim(got), "a first status")
    world = node.runner.world
    real_step = world.step_frame
    slow = {"left": 1}

    def slow_step(*a, **k):  # one frame that takes 1 s of wall time (status period: 50 ms)
        if slow["left"]:
            slow["left"] -= 1
            time.sleep(1.0)
        return real_step(*a, **k)

    world.step_frame = slow_step
    wait_for(lambda: not slow["left"], "the slow frame to start")
    n = len(got["status"])
    wait_for(lambda: node._in_step_since is None and node.runner.frame_index > 0, "the slow frame to end")
    during = [s for a in got["status"][n:] for s in a.status if s.name == "hetfluid: simulation"]
    ticks = [s for s in during if "in progress" in s.message]
    assert len(ticks) >= 3, [s.message for s in during]
    assert all("steps_per_s" in convert.diagnostic_values(s) for s in ticks)  # the same keys as every entry
    del world.step_frame


def test_step_frames_topic_steps_n_frames_while_paused(running):
    """~/step_frames: StepSimulation(N) without simulation_interfaces; the result is a ~/status entry."""
    node, client, ex, got, wait_for = running
    wait_for(lambda: _sim(got), "a first status")
    pub = client.create_publisher(UInt32, "/hetfluid/step_frames", QoSProfile(depth=10))
    wait_for(lambda: pub.get_subscription_count() > 0, "the node's ~/step_frames subscription")

    def results():
        return [convert.diagnostic_values(s) for a in got["status"] for s in a.status
                if s.name.startswith("hetfluid: request step")]
    pub.publish(UInt32(data=2))  # running: refused
    wait_for(lambda: results(), "a refusal")
    assert results()[-1]["accepted"] == "false" and "not paused" in results()[-1]["reason"]
    node.set_paused(True)
    time.sleep(0.2)  # a frame in flight finishes
    frame = node.runner.frame_index
    pub.publish(UInt32(data=5))
    wait_for(lambda: len(results()) == 2, "the steps' result")
    r = results()[-1]
    assert r["accepted"] == "true" and "stepped 5 frames" in r["reason"], r
    assert int(r["frame"]) == frame + 5 == node.runner.frame_index
    time.sleep(0.2)
    assert node.runner.frame_index == frame + 5  # and stays paused


def test_the_cloud_queue_drops_the_oldest_cloud_and_never_blocks():
    import threading

    from hetfluid_ros.ros.cloud_publisher import CloudPublisher, CloudSnapshot

    gate, emitted = threading.Event(), []

    def emit(key, msg, record, stamp):
        gate.wait(WAIT_S)  # a publisher that cannot keep up
        emitted.append(stamp)

    pub = CloudPublisher(emit, depth=2)
    x = np.zeros((4, 3), np.float32)
    snaps = [CloudSnapshot(k, "world", x, np.ones(4, np.float32), x, 1, None) for k in range(6)]
    pub.submit(snaps[0])
    deadline = time.monotonic() + WAIT_S
    while not pub._busy and time.monotonic() < deadline:  # the worker holds snapshot 0
        time.sleep(0.01)
    for s in snaps[1:]:
        pub.submit(s)  # returns at once although the worker is stuck
    assert pub.dropped == 3  # 1, 2, 3 dropped: the queue keeps the newest two
    gate.set()
    pub.stop()
    assert emitted == [0, 4, 5] and pub.published == 3 and pub.error is None
