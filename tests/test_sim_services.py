"""The simulation_interfaces services of the node (ros/sim_services.py), called over ROS in this process.

One paused node for the module, recording to MCAP; the tests run in file order, each service is
called with good and bad requests and checked against the world's state; the last test stops the
node and resimulates its recording bit for bit (and without the teleport, to see it matters).
"""

import math
import time

import numpy as np
import pytest
import rclpy
import trimesh
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Header

si_srv = pytest.importorskip("simulation_interfaces.srv", reason="simulation_interfaces is not built (run `make`)")
from simulation_interfaces.action import SimulateSteps  # noqa: E402
from simulation_interfaces.msg import (EntityFilters, EntityState, Result, SimulationState,  # noqa: E402
                                      SimulatorFeatures, TagsFilter)

from hetfluid_ros.cli.replay import compare_recordings, recording_setup, resimulate  # noqa: E402
from hetfluid_ros.io import mcap_read  # noqa: E402
from hetfluid_ros.ros.node import HetfluidNode  # noqa: E402
from hetfluid_ros.ros.recording import REQUEST_TOPICS, SET_STATE, SessionRecorder  # noqa: E402
from hetfluid_ros.ros.sim_services import SERVICE_NAMES  # noqa: E402
from test_node_requests import TEAPOT, TINY_SCENE  # noqa: E402

WAIT_S = 60.0
OK = Result.RESULT_OK
CRATE = "{shape: box, scale: 0.06, density: 400}"


class Sim:
    """The node and a client node on one executor; ``call(name, **fields)`` calls ``/hetfluid/<name>``."""

    def __init__(self, tmp):
        scene = tmp / "tiny.yaml"
        scene.write_text(TINY_SCENE)
        self.mcap = tmp / "run.mcap"
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = HetfluidNode(context=self.ctx, parameter_overrides=[
            Parameter("scene", value=str(scene)), Parameter("device", value="cpu"),
            Parameter("start_paused", value=True), Parameter("real_time_factor", value=0.0),
            Parameter("max_spheres_per_body", value=3000), Parameter("mcap.path", value=str(self.mcap))])
        self.client = rclpy.create_node("sim_services_client", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(self.client)
        self.clients = {}

    def call(self, service, **fields):
        srv = getattr(si_srv, SERVICE_NAMES[service])
        if service not in self.clients:
            self.clients[service] = self.client.create_client(srv, "/hetfluid/" + service)
        client = self.clients[service]
        assert client.wait_for_service(timeout_sec=WAIT_S), service
        future = client.call_async(srv.Request(**fields))
        self.ex.spin_until_future_complete(future, timeout_sec=WAIT_S)
        assert future.done(), f"{service} did not answer"
        return future.result()

    def state_of(self, name):
        r = self.call("get_entity_state", entity=name)
        assert r.result.result == OK, r.result.error_message
        p, v = r.state.pose.position, r.state.twist.linear
        return np.array([p.x, p.y, p.z]), np.array([v.x, v.y, v.z])

    def close(self):
        self.node.stop()
        self.node.destroy_node()
        self.client.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    s = Sim(tmp_path_factory.mktemp("sim_services"))
    try:
        yield s
    finally:
        if rclpy.ok(context=s.ctx):
            s.close()


def pose(x, y, z, quat=(0.0, 0.0, 0.0, 1.0)):
    return Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=quat[0], y=quat[1], z=quat[2], w=quat[3]))


def spawn(sim, name="crate", resource=CRATE, uri="", at=(0.2, 0.15, 0.3), rename=False, frame="world"):
    req = {"name": name, "allow_renaming": rename, "uri": uri, "resource_string": resource}
    r = sim.call("spawn_entity", initial_pose=PoseStamped(header=Header(frame_id=frame), pose=pose(*at)), **req)
    return r.result.result, r.entity_name, r.result.error_message


def test_features_and_the_paused_start(sim):
    f = sim.call("get_simulator_features").features
    for feature in ("SPAWNING", "DELETING", "ENTITY_STATE_GETTING", "ENTITY_STATE_SETTING", "SIMULATION_RESET",
                    "STEP_SIMULATION_SINGLE", "STEP_SIMULATION_MULTIPLE", "STEP_SIMULATION_ACTION"):
        assert getattr(SimulatorFeatures, feature) in f.features, feature
    assert SimulatorFeatures.SIMULATION_RESET_TIME not in f.features  # the timeline never rewinds
    assert "obj" in f.spawn_formats and "hetfluid_body" in f.spawn_formats
    assert sim.call("get_simulation_state").state.state == SimulationState.STATE_PAUSED


def test_spawn_entity(sim, tmp_path):
    assert spawn(sim)[:2] == (OK, "crate/0")
    code, _, why = spawn(sim)
    assert code == si_srv.SpawnEntity.Response.NAME_NOT_UNIQUE and "allow_renaming" in why
    assert spawn(sim, rename=True, at=(0.3, 0.15, 0.3))[:2] == (OK, "crate/1")
    brick = tmp_path / "brick.obj"  # a mesh in metres: a uri spawns it at scale 1
    trimesh.creation.box((0.05, 0.03, 0.02)).export(brick)
    assert spawn(sim, "brick", "", uri="file://" + str(brick), at=(0.1, 0.2, 0.3))[:2] == (OK, "brick/0")
    pot = f"{{shape: mesh, mesh: 'file://{TEAPOT}', scale: 0.02, density: 600}}"
    assert spawn(sim, "pot", pot, at=(0.12, 0.12, 0.32))[:2] == (OK, "pot/0")
    codes = si_srv.SpawnEntity.Response
    for kwargs, code, reason in [
            (dict(name="", resource=CRATE), codes.NAME_INVALID, "empty"),
            (dict(name="x", uri="robot.urdf"), codes.UNSUPPORTED_FORMAT, "mesh file"),
            (dict(name="x", resource=""), codes.NO_RESOURCE, "empty"),
            (dict(name="x", at=(math.nan, 0.0, 0.3)), codes.INVALID_POSE, "finite"),
            (dict(name="x", frame="map"), codes.INVALID_POSE, "world frame"),
            (dict(name="x", uri="file:///nonexistent/part.obj", resource=""), codes.MISSING_ASSETS, "no such file"),
            (dict(name="x", resource="{shape: cone, scale: 0.1}"), codes.RESOURCE_PARSE_ERROR, "shape"),
            (dict(name="x", resource="{shape: box, scale: 0.1, colour: red}"), codes.RESOURCE_PARSE_ERROR, "unknown"),
            (dict(name="x", resource="{shape: box, scale: -0.1}"), codes.RESOURCE_PARSE_ERROR, "positive"),
            (dict(name="x", resource="[1, 2"), codes.RESOURCE_PARSE_ERROR, "YAML")]:
        got, _, why = spawn(sim, **kwargs)
        assert got == code and reason in why, (kwargs, got, why)
    assert sim.call("get_entities").entities == ["crate/0", "crate/1", "brick/0", "pot/0"]


def test_get_entities_and_states(sim):
    assert sim.call("get_entities", filters=EntityFilters(filter="^crate/1$")).entities == ["crate/1"]
    assert sim.call("get_entities", filters=EntityFilters(filter="(")).result.result == Result.RESULT_OPERATION_FAILED
    assert sim.call("get_entities", filters=EntityFilters(tags=TagsFilter(tags=["red"]))).result.result == \
        Result.RESULT_FEATURE_UNSUPPORTED
    position, velocity = sim.state_of("crate/0")
    np.testing.assert_allclose(position, (0.2, 0.15, 0.3), atol=1e-9)  # paused: where it was spawned
    np.testing.assert_array_equal(velocity, 0.0)
    assert sim.call("get_entity_state", entity="nobody").result.result == Result.RESULT_NOT_FOUND
    r = sim.call("get_entities_states", filters=EntityFilters(filter="crate"))
    assert r.entities == ["crate/0", "crate/1"] and len(r.states) == 2
    assert r.states[1].header.frame_id == "world"
    np.testing.assert_allclose([r.states[1].pose.position.x], [0.3], atol=1e-9)


def test_set_entity_state_teleports_and_sets_the_velocity(sim):
    state = EntityState(pose=pose(0.2, 0.06, 0.34, (0.0, 0.0, math.sin(0.2), math.cos(0.2))))  # clear of the rest
    state.header.frame_id = "world"
    state.twist.linear.x, state.twist.angular.z = 0.6, 1.5
    r = sim.call("set_entity_state", entity="crate/0", state=state)
    assert r.result.result == OK, r.result.error_message
    position, velocity = sim.state_of("crate/0")
    np.testing.assert_allclose(position, (0.2, 0.06, 0.34), atol=1e-12)
    np.testing.assert_allclose(velocity, (0.6, 0.0, 0.0), atol=1e-12)
    assert sim.call("set_entity_state", entity="nobody", state=state).result.result == Result.RESULT_NOT_FOUND
    state.header.frame_id = "map"
    assert sim.call("set_entity_state", entity="crate/0", state=state).result.result == \
        si_srv.SetEntityState.Response.INVALID_POSE
    np.testing.assert_allclose(sim.state_of("crate/0")[0], (0.2, 0.06, 0.34), atol=1e-12)  # unchanged


def test_step_simulation_steps_exactly_n_frames(sim):
    frame = sim.node.runner.frame_index
    x0 = sim.state_of("crate/0")[0][0]
    r = sim.call("step_simulation", steps=3)
    assert r.result.result == OK and "stepped 3 frames" in r.result.error_message, r.result.error_message
    assert sim.node.runner.frame_index == frame + 3
    assert sim.state_of("crate/0")[0][0] > x0 + 0.5 * 0.6 * 3 * sim.node.runner.frame_dt  # flying at 0.6 m/s
    assert sim.call("step_simulation", steps=0).result.result == Result.RESULT_OPERATION_FAILED
    assert sim.node.runner.frame_index == frame + 3


def test_simulate_steps_action_reports_each_step(sim):
    client = ActionClient(sim.client, SimulateSteps, "/hetfluid/simulate_steps")
    assert client.wait_for_server(timeout_sec=WAIT_S)
    feedback = []
    frame = sim.node.runner.frame_index
    goal = client.send_goal_async(SimulateSteps.Goal(steps=2), feedback_callback=lambda f: feedback.append(
        (f.feedback.completed_steps, f.feedback.remaining_steps)))
    sim.ex.spin_until_future_complete(goal, timeout_sec=WAIT_S)
    result = goal.result().get_result_async()
    sim.ex.spin_until_future_complete(result, timeout_sec=WAIT_S)
    assert result.result().result.result.result == OK
    deadline = time.monotonic() + 5
    while len(feedback) < 2 and time.monotonic() < deadline:
        sim.ex.spin_once(timeout_sec=0.05)
    assert feedback == [(1, 1), (2, 0)] and sim.node.runner.frame_index == frame + 2
    client.destroy()


def test_simulation_state_transitions(sim):
    s, codes = SimulationState, si_srv.SetSimulationState.Response
    frame = sim.node.runner.frame_index
    assert sim.call("set_simulation_state", state=SimulationState(state=s.STATE_PLAYING)).result.result == OK
    assert sim.call("get_simulation_state").state.state == s.STATE_PLAYING
    deadline = time.monotonic() + WAIT_S
    while sim.node.runner.frame_index < frame + 2 and time.monotonic() < deadline:
        sim.ex.spin_once(timeout_sec=0.05)
    assert sim.node.runner.frame_index >= frame + 2  # it runs
    r = sim.call("step_simulation", steps=1)
    assert r.result.result == Result.RESULT_OPERATION_FAILED and "not paused" in r.result.error_message
    assert sim.call("set_simulation_state", state=SimulationState(state=s.STATE_PAUSED)).result.result == OK
    assert sim.call("set_simulation_state", state=SimulationState(state=s.STATE_PAUSED)).result.result == \
        codes.ALREADY_IN_TARGET_STATE
    assert sim.call("set_simulation_state", state=SimulationState(state=s.STATE_NO_WORLD)).result.result == \
        codes.INCORRECT_TRANSITION
    assert sim.call("get_simulation_state").state.state == s.STATE_PAUSED


def test_delete_entity(sim):
    assert sim.call("delete_entity", entity="crate/1").result.result == OK
    assert sim.call("delete_entity", entity="crate/1").result.result == Result.RESULT_NOT_FOUND
    assert sim.call("get_entities").entities == ["crate/0", "brick/0", "pot/0"]


def test_reset_and_stop(sim):
    s = SimulationState
    assert sim.call("reset_simulation", scope=1).result.result == Result.RESULT_FEATURE_UNSUPPORTED  # TIME only
    assert sim.call("get_entities").entities == ["crate/0", "brick/0", "pot/0"]
    assert sim.call("step_simulation", steps=2).result.result == OK  # a few frames after the last request
    r = sim.call("set_simulation_state", state=SimulationState(state=s.STATE_STOPPED))
    assert r.result.result == OK and sim.call("get_simulation_state").state.state == s.STATE_STOPPED
    assert sim.call("get_entities").entities == []  # reset: the scene has no bodies
    assert sim.call("step_simulation", steps=1).result.result == OK
    assert sim.call("get_simulation_state").state.state == s.STATE_PAUSED  # stepped: no longer the start
    assert sim.call("reset_simulation", scope=0).result.result == OK
    assert not sim.node.finished.is_set()
    assert sim.call("set_simulation_state", state=SimulationState(state=s.STATE_QUITTING)).result.result == OK
    assert sim.node.finished.is_set()  # main() now closes the recording and exits 0


def test_the_recording_resimulates_bit_for_bit(sim, tmp_path):
    sim.close()
    topics = {t.topic: t.message_count for t in mcap_read.list_topics(sim.mcap)}
    assert topics["/hetfluid/bodies/set_state"] == 2 and topics["/hetfluid/spawn"] >= 5  # rejected ones too
    same = tmp_path / "again.mcap"
    resimulate(sim.mcap, same)
    report = compare_recordings(sim.mcap, same)
    assert report["equal"] and report["compared"] > 10, report["message"]
    # negative control: the same inputs without the teleport give other poses
    without = tmp_path / "without_teleport.mcap"
    setup = recording_setup(sim.mcap)
    kinds = {setup["topics"][k]: k for k in REQUEST_TOPICS if k != SET_STATE}
    rec = SessionRecorder(str(without), setup["topics"], setup["meta"], outputs=(), requests=tuple(kinds.values()))
    for m in mcap_read.iter_messages(sim.mcap, list(kinds)):
        rec.request(kinds[m.topic], m.message, m.log_time_ns)
    rec.close(setup["summary"])
    other = tmp_path / "other.mcap"
    resimulate(without, other)
    assert not compare_recordings(sim.mcap, other)["equal"]
