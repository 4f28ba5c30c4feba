"""Budgets and failures through the running node (in this process, own rclpy context and ROS domain):
a request over budget or failing inside the world is a rejected request on ~/status, and stepping
goes on; a failing frame stops with an ERROR status until ~/reset; unheld fluid is a WARN."""

import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from hetfluid_ros.io import convert
from hetfluid_ros.ros.node import HetfluidNode
from hetfluid_ros.ros.recording import REQUEST_QOS
from test_node_requests import TINY_SCENE, marker

WAIT_S = 30.0


class Session:
    """A node on a scene file, a client publishing requests and collecting ~/status."""

    def __init__(self, tmp_path, scene_text=TINY_SCENE, **params):
        scene = tmp_path / "scene.yaml"
        scene.write_text(scene_text)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        overrides = [Parameter("scene", value=str(scene)), Parameter("device", value="cpu"),
                     Parameter("publish.status_rate", value=20.0), Parameter("real_time_factor", value=1.0)]
        overrides += [Parameter(k.replace("__", "."), value=v) for k, v in params.items()]
        self.node = HetfluidNode(context=self.ctx, parameter_overrides=overrides)
        self.client = rclpy.create_node("budget_client", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(self.client)
        self.status = []
        self.client.create_subscription(DiagnosticArray, "/hetfluid/status", self.status.append, QoSProfile(depth=500))
        self.fluid = self.client.create_publisher(Marker, "/hetfluid/fluid/add", REQUEST_QOS)
        self.spawn = self.client.create_publisher(MarkerArray, "/hetfluid/spawn", REQUEST_QOS)

    def wait_for(self, pred, what, timeout=WAIT_S):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return
            self.ex.spin_once(timeout_sec=0.02)
        raise AssertionError(f"timed out waiting for {what}")

    def requests(self, kind):
        return [s for a in self.status for s in a.status if s.name.startswith(f"hetfluid: request {kind}")]

    def named(self, name):
        return [s for a in self.status for s in a.status if s.name == name]

    def publish(self, pub, msg):
        self.wait_for(lambda: pub.get_subscription_count() > 0, "the node's subscription")
        pub.publish(msg)

    def close(self):
        self.node.stop()
        self.node.destroy_node()
        self.client.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def session(tmp_path):
    made = []

    def make(**kwargs):
        made.append(Session(tmp_path, **kwargs))
        return made[-1]

    yield make
    for s in made:
        s.close()


def test_a_huge_fluid_box_is_rejected_and_stepping_goes_on(session):
    s = session()
    world = s.node.runner.world
    s.wait_for(lambda: s.named("hetfluid: simulation"), "a first status")
    count = world.state.count
    for side in (20.0, 1000.0):
        frame = s.node.runner.frame_index
        n = len(s.requests("fluid_add"))
        t0 = time.monotonic()
        s.publish(s.fluid, marker(pos=(side / 2, side / 2, side / 2), scale=(side, side, side)))
        s.wait_for(lambda: len(s.requests("fluid_add")) > n, f"the rejection of the {side:g} m box", timeout=1.0)
        elapsed = time.monotonic() - t0
        [r] = s.requests("fluid_add")[n:]
        values = convert.diagnostic_values(r)
        assert r.level == DiagnosticStatus.ERROR and values["accepted"] == "false", r.message
        assert "max_particles=5,000,000" in r.message and "budget.max_particles" in r.message, r.message
        assert world.state.count == count
        s.wait_for(lambda: s.node.runner.frame_index > frame + 5, "stepping to continue")
        print(f"{side:g} m box: rejection on ~/status {elapsed * 1e3:.0f} ms after publishing")
    assert s.node.error is None and s.node._thread.is_alive()


def test_node_budget_parameters(session):
    s = session(budget__max_particles=2000, budget__max_bodies=1, max_spheres_per_body=500)
    assert s.node.get_parameter("budget.max_particles").value == 2000
    assert s.node.runner.world.budget.max_bodies == 1
    s.publish(s.fluid, marker(pos=(0.2, 0.15, 0.3), scale=(0.3, 0.3, 0.3)))  # 1000 particles: over 2000 in all
    s.wait_for(lambda: s.requests("fluid_add"), "the fluid result")
    assert "max_particles=2,000" in s.requests("fluid_add")[0].message
    ball = dict(type_=Marker.SPHERE, scale=(0.06, 0.06, 0.06))
    s.publish(s.spawn, MarkerArray(markers=[marker(ns="a", **ball), marker(ns="b", pos=(0.3, 0.15, 0.3), **ball)]))
    s.wait_for(lambda: len(s.requests("spawn")) >= 2, "the spawn results")
    first, second = s.requests("spawn")[:2]
    assert first.level == DiagnosticStatus.OK and "max_bodies=1" in second.message
    assert s.node.runner.world.body_names() == ["a/1"]


def test_a_failing_request_is_rejected_not_fatal(session):
    s = session()
    world = s.node.runner.world

    def broken(*args, **kwargs):
        raise MemoryError("injected")

    world.add_fluid_box = broken  # as if an estimate were wrong
    s.publish(s.fluid, marker(pos=(0.3, 0.15, 0.2), scale=(0.06, 0.06, 0.06)))
    s.wait_for(lambda: s.requests("fluid_add"), "the failed request")
    [r] = s.requests("fluid_add")
    assert r.level == DiagnosticStatus.ERROR and "failed: MemoryError: injected" in r.message
    del world.add_fluid_box
    frame = s.node.runner.frame_index
    s.wait_for(lambda: s.node.runner.frame_index > frame + 3, "stepping after the failure")
    assert s.node._thread.is_alive() and s.node.error is None


def test_a_failing_frame_stops_with_an_error_until_reset(session):
    s = session()
    world = s.node.runner.world

    def broken(*args, **kwargs):
        raise RuntimeError("injected step failure")

    world.step_frame = broken
    s.wait_for(lambda: any(st.level == DiagnosticStatus.ERROR and "step failed: RuntimeError" in st.message
                           for st in s.named("hetfluid: simulation")), "the error status")
    frame = s.node.runner.frame_index
    n = len(s.status)
    s.wait_for(lambda: len(s.status) > n + 3, "statuses while stopped")
    assert s.node.runner.frame_index == frame and s.node._thread.is_alive()
    assert all(st.level == DiagnosticStatus.ERROR for st in s.named("hetfluid: simulation")[-3:])
    del world.step_frame
    reset = s.client.create_client(Trigger, "/hetfluid/reset")
    assert reset.wait_for_service(timeout_sec=WAIT_S)
    future = reset.call_async(Trigger.Request())
    s.ex.spin_until_future_complete(future, timeout_sec=WAIT_S)
    assert future.result().success
    s.wait_for(lambda: s.node.runner.frame_index > frame + 3, "stepping after the reset")


def test_unheld_fluid_is_a_warning(session):
    s = session(scene_text=TINY_SCENE.replace("fluid:\n", "fluid:\n  - box: {lo: [1.0, 1.0, 0.0], hi: [1.06, 1.06, 0.06]}\n"))
    assert len(s.node.scene.warnings) == 1
    s.wait_for(lambda: any(st.level == DiagnosticStatus.WARN and "fluid[0]" in st.message
                           for st in s.named("hetfluid: scene")), "the scene warning on ~/status")
    s.publish(s.fluid, marker(pos=(2.0, 2.0, 0.2), scale=(0.06, 0.06, 0.06)))  # far outside the tank
    s.publish(s.fluid, marker(pos=(0.3, 0.15, 0.2), scale=(0.06, 0.06, 0.06)))  # inside it
    s.wait_for(lambda: len(s.requests("fluid_add")) >= 2, "both fluid results")
    outside, inside = s.requests("fluid_add")[:2]
    assert outside.level == DiagnosticStatus.WARN and "accepted: added 8 particles" in outside.message
    assert "8 of 8 fluid particles are in no tank" in convert.diagnostic_values(outside)["warning"]
    assert inside.level == DiagnosticStatus.OK


def test_a_garbage_mesh_has_a_real_reason(session, tmp_path):
    s = session()
    garbage = tmp_path / "garbage.obj"
    garbage.write_bytes(b"\x00\xff not a mesh \x13" * 50)
    s.publish(s.spawn, MarkerArray(markers=[marker(Marker.MESH_RESOURCE, ns="bad", mesh="file://" + str(garbage),
                                                   scale=(0.02,) * 3)]))
    s.wait_for(lambda: s.requests("spawn"), "the mesh rejection")
    [r] = s.requests("spawn")
    assert r.level == DiagnosticStatus.ERROR and "No module named" not in r.message
    assert "garbage.obj" in r.message and ("no triangles" in r.message or "cannot read" in r.message), r.message


def test_a_scene_over_budget_stops_the_node_at_start(tmp_path):
    import os
    import subprocess
    import sys

    huge = tmp_path / "huge.yaml"
    huge.write_text("fluid:\n  - box: {lo: [0, 0, 0], hi: [1000, 1000, 1000]}\n")
    r = subprocess.run([sys.executable, "-m", "hetfluid_ros.ros.node", "--ros-args", "-p", f"scene:={huge}",
                        "-p", "device:=cpu"], capture_output=True, text=True, timeout=120, env=dict(os.environ))
    assert r.returncode == 2, r.stderr
    assert "fluid[0] needs 125,000,000,000,000 particles" in r.stderr and "budget.max_particles" in r.stderr
