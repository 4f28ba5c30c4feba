"""The hetfluid node in its own process, talked to from this one over ROS (own ROS_DOMAIN_ID, conftest).

One node runs for the whole module on a tiny scene; the tests run in file order and the last one
stops it with SIGINT, then decodes its MCAP with rosbags and resimulates it bit for bit.
Every wait has a timeout and polls the executor; nothing waits on a bare sleep.
"""

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker, MarkerArray

from hetfluid_ros.io import convert, mcap_read, tf_message
from test_node_requests import TEAPOT, TINY_SCENE, marker

START_TIMEOUT_S = 120.0  # includes Warp kernel compilation on a machine without a cache
WAIT_S = 30.0
MAX_SPHERES = 3000


class Client:
    """A test-side ROS node collecting every message of the hetfluid node's outputs."""

    def __init__(self):
        self.proc = None  # the node's process, once started
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("hetfluid_test_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clouds, self.poses, self.status, self.markers = [], [], [], []
        self.odometry, self.wrenches, self.clock, self.tf, self.diagnostics = [], [], [], [], []
        n = self.node
        n.create_subscription(PointCloud2, "/hetfluid/fluid/points", self.clouds.append, qos_profile_sensor_data)
        n.create_subscription(PoseArray, "/hetfluid/bodies/poses", self.poses.append, 500)
        n.create_subscription(MarkerArray, "/hetfluid/bodies/markers", self.markers.append, 500)
        n.create_subscription(DiagnosticArray, "/hetfluid/status", self.status.append, QoSProfile(depth=500))
        n.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, QoSProfile(depth=500))
        n.create_subscription(Odometry, "/hetfluid/bodies/odometry", self.odometry.append, 1000)
        n.create_subscription(WrenchStamped, "/hetfluid/bodies/wrenches", self.wrenches.append, 1000)
        n.create_subscription(Clock, "/clock", self.clock.append, qos_profile_sensor_data)  # as use_sim_time does
        if tf_message.HAVE_TF2_MSGS:
            n.create_subscription(tf_message.TFMessage, "/tf", self.tf.append, 100)
        self.spawn = n.create_publisher(MarkerArray, "/hetfluid/spawn", QoSProfile(depth=100))
        self.fluid = n.create_publisher(Marker, "/hetfluid/fluid/add", QoSProfile(depth=100))
        self.reset = n.create_client(Trigger, "/hetfluid/reset")
        self.pause = n.create_client(SetBool, "/hetfluid/pause")
        self.step = n.create_client(Trigger, "/hetfluid/step")
        self.params = n.create_client(SetParameters, "/hetfluid/set_parameters")

    def wait_for(self, predicate, timeout=WAIT_S, what="condition"):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            if self.proc is not None and self.proc.poll() is not None:
                raise AssertionError(f"the node exited ({self.proc.returncode}) while waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)
        raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")

    def call(self, client, request, timeout=WAIT_S):
        assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), f"service {client.srv_name} did not answer"
        return future.result()

    def sim_statuses(self):
        return [s for a in self.status for s in a.status if s.name == "hetfluid: simulation"]

    def frame(self) -> int:
        sts = self.sim_statuses()
        return int(convert.diagnostic_values(sts[-1])["frame"]) if sts else -1

    def request_results(self, target):
        return [convert.diagnostic_values(s) for a in self.status for s in a.status
                if s.name.startswith("hetfluid: request") and convert.diagnostic_values(s)["target"] == target]

    def wait_result(self, target):
        return self.wait_for(lambda: self.request_results(target), what=f"a status entry for {target}")[-1]

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("node")
    scene = tmp / "tiny.yaml"
    scene.write_text(TINY_SCENE)
    mcap = tmp / "run.mcap"
    log = open(tmp / "node.log", "w")
    cmd = [sys.executable, "-m", "hetfluid_ros.ros.node", "--ros-args", "-p", f"scene:={scene}",
           "-p", "device:=cpu", "-p", "real_time_factor:=1.0", "-p", f"mcap.path:={mcap}",
           "-p", "publish.status_rate:=10.0", "-p", f"max_spheres_per_body:={MAX_SPHERES}"]
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ), cwd=tmp)
    client = Client()
    client.proc = proc
    try:
        client.wait_for(lambda: client.clouds and client.sim_statuses() or proc.poll() is not None,
                        START_TIMEOUT_S, "the node's first cloud and status")
        assert proc.poll() is None, (tmp / "node.log").read_text()
        yield {"proc": proc, "client": client, "mcap": mcap, "scene": scene, "tmp": tmp}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        client.close()
        log.close()


def _bodies(setup) -> bool:
    sts = setup["client"].sim_statuses()
    return convert.diagnostic_values(sts[-1])["rigid_bodies_available"] == "true"


def test_outputs_reach_another_process(setup):
    c = setup["client"]
    # a stepped frame's cloud (frame 0's densities are not evaluated before the first step)
    cloud = c.wait_for(lambda: [m for m in c.clouds if convert.ns_from_time(m.header.stamp) > 0], what="a cloud")[-1]
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "density", "speed", "intensity"]
    assert cloud.header.frame_id == "world" and cloud.width > 50
    cols = convert.cloud_to_numpy(cloud)
    assert all(np.isfinite(v).all() for v in cols.values())
    assert 500 < float(np.median(cols["density"])) < 1500
    c.wait_for(lambda: c.poses, what="poses")
    assert c.poses[-1].header.frame_id == "world"
    values = convert.diagnostic_values(c.sim_statuses()[-1])
    for key in ("steps_per_s", "real_time_factor", "fluid_particles", "bodies", "active_bodies", "broad_phase_ms",
                "dt_s", "frame"):
        assert key in values, key
    assert int(values["fluid_particles"]) == cloud.width
    f0 = c.frame()
    c.wait_for(lambda: c.frame() > f0, what="the frame counter to advance")


def test_fluid_box_is_added(setup):
    c = setup["client"]
    n0 = c.clouds[-1].width
    c.fluid.publish(marker(ns="fluid", pos=(0.3, 0.15, 0.25), scale=(0.09, 0.09, 0.09), text="vz=-0.5"))
    r = c.wait_result("fluid")
    assert r["accepted"] == "true", r
    c.wait_for(lambda: c.clouds[-1].width > n0, what="a larger cloud")


def test_bad_parameters_are_refused_with_a_reason(setup):
    c = setup["client"]

    def set_param(name, value: ParameterValue):
        return c.call(c.params, SetParameters.Request(parameters=[Parameter(name=name, value=value)])).results[0]

    r = set_param("publish.cloud_rate", ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-3.0))
    assert not r.successful and r.reason
    r = set_param("solver.viscosity", ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=1.0))
    assert not r.successful and "read-only" in r.reason.lower()
    r = set_param("publish.poses_rate", ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=60.0))
    assert r.successful


def test_spawn_appears_in_poses_within_one_output_frame(setup):
    c = setup["client"]
    assert _bodies(setup)
    c.spawn.publish(MarkerArray(markers=[marker(ns="crate", id_=1, pos=(0.3, 0.15, 0.3), scale=(0.06, 0.06, 0.06),
                                                text="density=500")]))
    r = c.wait_result("crate/1")
    assert r["accepted"] == "true", r
    frame = int(r["frame"])
    next_stamp = None

    def pose_after():
        nonlocal next_stamp
        later = [p for p in c.poses if convert.ns_from_time(p.header.stamp) > frame * _frame_dt_ns(c)]
        if later:
            next_stamp = later[0]
        return later

    c.wait_for(pose_after, what="poses after the spawn")
    first = next_stamp
    assert convert.ns_from_time(first.header.stamp) == (frame + 1) * _frame_dt_ns(c)
    assert len(first.poses) == 1
    assert abs(first.poses[0].position.x - 0.3) < 0.05
    c.wait_for(lambda: any(m.ns == "crate" and m.id == 1 and m.type == Marker.CUBE
                           for a in c.markers for m in a.markers), what="the crate's marker")
    # a mesh that is not watertight (the discretiser fills it robustly), by file:// URI
    c.spawn.publish(MarkerArray(markers=[marker(Marker.MESH_RESOURCE, ns="pot", id_=1, pos=(0.15, 0.15, 0.3),
                                                scale=(0.015,) * 3, mesh="file://" + str(TEAPOT))]))
    r = c.wait_result("pot/1")
    assert r["accepted"] == "true", r
    c.wait_for(lambda: any(len(p.poses) == 2 and convert.ns_from_time(p.header.stamp) > int(r["frame"]) *
                           _frame_dt_ns(c) for p in c.poses), what="two bodies in the poses")
    c.wait_for(lambda: [f"{m.ns}/{m.id}" for m in c.markers[-1].markers[1:]] == ["crate/1", "pot/1"],
               what="markers in body order")


def test_body_frames_odometry_wrenches_and_clock_reach_another_process(setup):
    c = setup["client"]
    names = ["crate/1", "pot/1"]  # the bodies spawned above, in body order; root namespace: frame = name
    poses = {convert.ns_from_time(p.header.stamp): p for p in c.poses}

    def by_stamp(msgs):
        out = {}
        for m in msgs:
            out.setdefault(convert.ns_from_time(m.header.stamp), []).append(m)
        return out

    def odometry_at():  # frames for which both bodies' odometry, wrenches and poses have arrived
        odo, wr = by_stamp(c.odometry), by_stamp(c.wrenches)
        return [(s, ms, wr[s]) for s, ms in sorted(odo.items()) if [m.child_frame_id for m in ms] == names
                and s in poses and len(poses[s].poses) == 2 and len(wr.get(s, ())) == 2]

    def settled():
        poses.update({convert.ns_from_time(p.header.stamp): p for p in c.poses})
        return len(odometry_at()) >= 3

    c.wait_for(settled, what="odometry of both bodies")
    for stamp, msgs, wrenches in odometry_at():
        for m, p in zip(msgs, poses[stamp].poses):
            assert m.header.frame_id == "world"
            assert m.pose.pose == p  # the world's pose of that frame, bit for bit
            tw = m.twist.twist
            assert all(math.isfinite(v) for v in (tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.z))
        assert [w.header.frame_id for w in wrenches] == names  # in the body's own frame
        assert all(math.isfinite(w.wrench.force.z) and math.isfinite(w.wrench.torque.x) for w in wrenches)
    if tf_message.HAVE_TF2_MSGS:  # an apt-installed ROS: /tf is published too
        c.wait_for(lambda: c.tf, what="/tf")
        for msg in c.tf:
            stamp = convert.ns_from_time(msg.transforms[0].header.stamp) if msg.transforms else None
            if stamp in poses and len(msg.transforms) == len(poses[stamp].poses):
                for t, p in zip(msg.transforms, poses[stamp].poses):
                    assert t.header.frame_id == "world" and t.child_frame_id in names
                    assert (t.transform.translation.x, t.transform.rotation.w) == (p.position.x, p.orientation.w)
    # /clock (on by default): the timeline of every stamp, one tick per frame, never backwards
    clocks = [convert.ns_from_time(m.clock) for m in c.clock]
    assert len(clocks) >= 5 and clocks == sorted(clocks)
    assert all(t % _frame_dt_ns(c) == 0 for t in clocks)
    assert max(poses) <= clocks[-1] + 10 * _frame_dt_ns(c)
    # /diagnostics carries what ~/status does, for the aggregator and rqt_robot_monitor
    c.wait_for(lambda: any(s.name == "hetfluid: simulation" for a in c.diagnostics for s in a.status),
               what="/diagnostics")


def _frame_dt_ns(c) -> int:
    return int(round(1e9 / 60.0))  # the tiny scene's frame_dt (default 1/60 s); stamps are frame * this


BAD_REQUESTS = {
    1: (dict(pos=(0.1, math.nan, 0.1)), "finite"),
    2: (dict(quat=(0, 0, math.inf, 1)), "finite"),
    3: (dict(scale=(0.1, 0.0, 0.1)), "scale must be positive"),
    4: (dict(scale=(0.1, -0.1, 0.1)), "scale must be positive"),
    5: (dict(type_=Marker.ARROW), "type ARROW"),
    6: (dict(type_=Marker.MESH_RESOURCE, mesh="file:///no/such/mesh.obj"), "no such file"),
    7: (dict(type_=Marker.MESH_RESOURCE, mesh="GARBAGE"), "garbage.obj"),  # a garbage file, made by the test
    8: (dict(frame="base_link"), "world frame"),
    9: (dict(text="density==3 static"), "text"),
    10: (dict(scale=(0.3, 0.3, 0.3), text="sphere_radius=0.002"), "spheres"),
}


def test_bad_requests_are_rejected_while_stepping_continues(setup):
    c = setup["client"]
    garbage = setup["tmp"] / "garbage.obj"
    garbage.write_bytes(b"v 1 2\nf 9 9 9\n\x00\xff\xfe binary junk" * 20)
    n_bodies = len(c.poses[-1].poses) if c.poses else 0
    width = c.clouds[-1].width
    markers = []
    for k, (kwargs, _) in BAD_REQUESTS.items():
        kwargs = dict(kwargs)
        if kwargs.get("mesh") == "GARBAGE":
            kwargs["mesh"] = "file://" + str(garbage)
        markers.append(marker(ns="bad", id_=k, pos=kwargs.pop("pos", (0.3, 0.15, 0.3)), **kwargs))
    f0 = c.frame()
    c.spawn.publish(MarkerArray(markers=markers))
    for k, (_, reason) in BAD_REQUESTS.items():
        r = c.wait_result(f"bad/{k}")
        assert r["accepted"] == "false", (k, r)
        assert reason.lower() in r["reason"].lower(), (k, r["reason"])
    c.wait_for(lambda: c.frame() > f0 + 5, what="stepping to continue")
    assert len(c.poses[-1].poses) == n_bodies
    assert abs(c.clouds[-1].width - width) == 0


def test_pause_step_and_reset_services(setup):
    c = setup["client"]
    r = c.call(c.step, Trigger.Request())
    assert not r.success and "not paused" in r.message
    assert c.call(c.pause, SetBool.Request(data=True)).success
    c.wait_for(lambda: convert.diagnostic_values(c.sim_statuses()[-1])["paused"] == "true", what="paused status")
    f0 = c.frame()
    r = c.call(c.step, Trigger.Request())
    assert r.success and f"frame {f0 + 1}" in r.message, (f0, r.message)
    r = c.call(c.step, Trigger.Request())
    assert r.success and f"frame {f0 + 2}" in r.message
    c.wait_for(lambda: c.frame() == f0 + 2, what="status of the stepped frame")
    n_before = c.clouds[-1].width
    r = c.call(c.reset, Trigger.Request())
    assert r.success and "scene restored" in r.message
    c.wait_for(lambda: c.clouds[-1].width < n_before, what="the reset cloud")  # the added fluid box is gone
    assert c.call(c.pause, SetBool.Request(data=False)).success
    f1 = c.frame()
    c.wait_for(lambda: c.frame() > f1 + 3, what="running again")


def test_sigint_finishes_the_recording_which_rosbags_decodes_and_resimulates(setup, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from hetfluid_ros.cli.replay import compare_recordings, resimulate

    c, proc, mcap = setup["client"], setup["proc"], setup["mcap"]
    # a body moving at the end makes the comparison meaningful
    c.spawn.publish(MarkerArray(markers=[marker(Marker.SPHERE, ns="ball", id_=3, pos=(0.1, 0.15, 0.3),
                                                scale=(0.05,) * 3, text="vx=0.5")]))
    c.wait_result("ball/3")
    f = c.frame()
    c.wait_for(lambda: c.frame() > f + 10, what="frames after the last spawn")
    c.proc = None  # exiting is expected from here on
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=WAIT_S) == 0, (setup["tmp"] / "node.log").read_text()
    topics = {t.topic: t.message_count for t in mcap_read.list_topics(mcap)}
    for name in ("/hetfluid/fluid/points", "/hetfluid/bodies/poses", "/hetfluid/status", "/hetfluid/spawn",
                 "/hetfluid/fluid/add", "/hetfluid/reset", "/tf", "/hetfluid/bodies/odometry",
                 "/hetfluid/bodies/wrenches", "/clock"):
        assert topics[name] > 0, name
    # the rosbag2 record that rosbag2's MCAP storage writes, beside the project's own
    meta = mcap_read.read_metadata(mcap)
    assert "hetfluid" in meta
    bag = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert bag["version"] == 9 and bag["ros_distro"] == "jazzy" and bag["storage_identifier"] == "mcap"
    assert bag["message_count"] == sum(topics.values())
    by_name = {t["topic_metadata"]["name"]: t for t in bag["topics_with_message_count"]}
    assert {n: t["message_count"] for n, t in by_name.items()} == topics
    tf_meta = by_name["/tf"]["topic_metadata"]
    assert tf_meta["type"] == "tf2_msgs/msg/TFMessage" and tf_meta["type_description_hash"].startswith("RIHS01_")
    assert by_name["/hetfluid/fluid/points"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    wet = [m.message.wrench.force for m in mcap_read.iter_messages(mcap, ["/hetfluid/bodies/wrenches"])]
    assert any(f.z != 0.0 for f in wet)  # some body was in the water at some frame
    tfs = [m.message for m in mcap_read.iter_messages(mcap, ["/tf"])]
    assert {t.child_frame_id for m in tfs for t in m.transforms} >= {"crate/1", "pot/1", "ball/3"}
    decoded = 0
    with Reader(mcap) as reader:
        stores = {}
        for conn in reader.connections:
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            stores[conn.id] = store
        for conn, log_time, raw in reader.messages():
            msg = stores[conn.id].deserialize_cdr(raw, conn.msgtype)
            if conn.topic == "/hetfluid/bodies/poses":
                assert all(math.isfinite(p.position.x) for p in msg.poses)
            if conn.topic == "/tf":
                assert all(t.header.frame_id == "world" for t in msg.transforms)
            decoded += 1
    assert decoded == sum(topics.values())
    out = tmp_path / "resim.mcap"
    summary = resimulate(mcap, out)
    assert summary["requests"] == topics["/hetfluid/spawn"] + topics["/hetfluid/fluid/add"] + topics["/hetfluid/reset"]
    diff = compare_recordings(mcap, out)
    assert diff["equal"], diff["message"]
    assert diff["compared"] > 20


@pytest.mark.parametrize("args, reason", [
    (["-p", "real_time_factor:=-1.0"], "real_time_factor"),
    (["-p", "scene:=no_such_scene"], "no_such_scene"),
    (["-p", "solver.eos:=ideal_gas"], "solver.eos: must be one of"),
    (["-p", "device:=gpu7"], "device"),
])
def test_bad_startup_parameters_exit_with_a_reason(args, reason, tmp_path):
    r = subprocess.run([sys.executable, "-m", "hetfluid_ros.ros.node", "--ros-args", "-p", "device:=cpu", *args],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2, r.stdout + r.stderr
    assert reason in r.stderr, r.stderr


def test_sigterm_also_leaves_a_complete_recording(tmp_path):
    scene = tmp_path / "tiny.yaml"
    scene.write_text(TINY_SCENE)
    mcap, log_path = tmp_path / "term.mcap", tmp_path / "node.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "hetfluid_ros.ros.node", "--ros-args", "-p", f"scene:={scene}",
                                 "-p", "device:=cpu", "-p", f"mcap.path:={mcap}", "-p", "real_time_factor:=0.0"],
                                stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            while "fluid particles on cpu" not in log_path.read_text() and time.monotonic() < deadline:
                assert proc.poll() is None, log_path.read_text()
                try:  # poll the log, bounded; returns at once if the node exits
                    proc.wait(timeout=0.1)
                except subprocess.TimeoutExpired:
                    pass
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=WAIT_S) == 0, log_path.read_text()
        finally:
            if proc.poll() is None:
                proc.kill()
    summary = mcap_read.read_metadata(mcap)["hetfluid.summary"]
    topics = {t.topic: t.message_count for t in mcap_read.list_topics(mcap)}  # needs the summary section
    assert topics["/hetfluid/bodies/poses"] == int(summary["frames"]) + 1
