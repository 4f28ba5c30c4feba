"""Request parsing (ros/marker_parsing.py) and frame-boundary semantics (ros/runner.py), no ROS graph."""

import math
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from nav_msgs.msg import Odometry
from std_msgs.msg import Empty, Header
from visualization_msgs.msg import Marker, MarkerArray

from hetfluid_ros.ros import marker_parsing as mp
from hetfluid_ros.ros import parameters as P
from hetfluid_ros.ros.runner import (FLUID_ADD, RESET, SET_STATE, SPAWN, OutputSettings, SimRunner, build_outputs,
                                     build_world, due_outputs, period_frames)
from hetfluid_ros.sim.rigid.spec import BodySpec
from hetfluid_ros.sim.scenes import load_scene

# the package ships this mesh, so the tests need nothing outside the checkout
TEAPOT = Path(__file__).resolve().parents[1] / "hetfluid_ros" / "sim" / "scenes" / "meshes" / "teapot.obj"
TINY_SCENE = """
name: tiny
parameters: {spacing: 0.03, viscosity: 0.5}
fluid:
  - box: {lo: [0.0, 0.0, 0.0], hi: [0.12, 0.12, 0.12]}
static:
  - tank: {name: tank, lo: [0.0, 0.0, 0.0], hi: [0.4, 0.3, 0.4], open_top: true}
"""


def marker(type_=Marker.CUBE, action=Marker.ADD, ns="t", id_=1, pos=(0.2, 0.15, 0.3), quat=(0, 0, 0, 1),
           scale=(0.06, 0.06, 0.06), text="", frame="world", mesh=""):
    return Marker(header=Header(frame_id=frame), ns=ns, id=id_, type=type_, action=action,
                  pose=Pose(position=Point(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
                            orientation=Quaternion(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]),
                                                   w=float(quat[3]))),
                  scale=Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2])), text=text,
                  mesh_resource=mesh)


# -- parsing --------------------------------------------------------------------------------------
def test_primitives_become_body_specs():
    box = mp.parse_spawn_marker(marker(scale=(0.1, 0.2, 0.3), text="density=800, static=true vx=1.5 wz=-2"), "world")
    assert box.action == "add" and box.name == "t/1"
    s = box.spec
    assert (s.shape, s.size, s.density, s.static) == ("box", (0.1, 0.2, 0.3), 800.0, True)
    assert s.linear_velocity == (1.5, 0.0, 0.0) and s.angular_velocity == (0.0, 0.0, -2.0)
    assert s.position == (0.2, 0.15, 0.3)
    ball = mp.parse_spawn_marker(marker(Marker.SPHERE, scale=(0.1, 0.1, 0.1), text="friction=0.2;restitution=0.9"),
                                 "world").spec
    assert (ball.shape, ball.size, ball.friction, ball.restitution) == ("sphere", (0.05,), 0.2, 0.9)
    can = mp.parse_spawn_marker(marker(Marker.CYLINDER, scale=(0.1, 0.1, 0.3), quat=(0, 0, 0, 1.25)), "/world").spec
    assert (can.shape, can.size) == ("cylinder", (0.05, 0.3))
    assert can.orientation == (0.0, 0.0, 0.0, 1.0)  # normalised


def test_mesh_uris(tmp_path):
    req = mp.parse_spawn_marker(marker(Marker.MESH_RESOURCE, mesh="file://" + str(TEAPOT), scale=(0.02,) * 3), "world")
    assert req.spec.shape == "mesh" and req.spec.mesh_path == str(TEAPOT) and req.spec.size == (0.02, 0.02, 0.02)
    # package:// of this package resolves in a source checkout (or an install) to the package share folder
    path = mp.resolve_mesh_uri("package://hetfluid_ros/package.xml")
    assert Path(path).name == "package.xml"
    with pytest.raises(mp.RequestError, match="only file:// and package://"):
        mp.resolve_mesh_uri("http://example.com/x.obj")


def test_delete_actions():
    assert mp.parse_spawn_marker(marker(action=Marker.DELETE, ns="a", id_=4, frame="elsewhere"), "world") \
        == mp.SpawnRequest("delete", "a/4")
    assert mp.parse_spawn_marker(marker(action=Marker.DELETEALL), "world").action == "delete_all"


BAD_MARKERS = {
    "nan position": (dict(pos=(0.1, math.nan, 0.1)), "position must be finite"),
    "far position": (dict(pos=(0.1, 0.1, 1e300)), "farther than 1e\\+06 m from the origin"),
    "inf orientation": (dict(quat=(0, 0, math.inf, 1)), "orientation must be finite"),
    "zero quaternion": (dict(quat=(0, 0, 0, 0)), "quaternion norm"),
    "zero scale": (dict(scale=(0.1, 0.0, 0.1)), "scale must be positive"),
    "negative scale": (dict(scale=(0.1, 0.1, -0.1)), "scale must be positive"),
    "nan scale": (dict(scale=(math.nan, 0.1, 0.1)), "scale must be finite"),
    "unknown type": (dict(type_=Marker.ARROW), "type ARROW"),
    "unknown type number": (dict(type_=99), "type 99"),
    "wrong frame": (dict(frame="base_link"), "not the world frame"),
    "empty frame": (dict(frame=""), "not the world frame"),
    "missing mesh": (dict(type_=Marker.MESH_RESOURCE, mesh="file:///nonexistent/nothing.obj"), "no such file"),
    "empty mesh uri": (dict(type_=Marker.MESH_RESOURCE), "mesh_resource: empty"),
    "text without =": (dict(text="density 800"), "is not key=value"),
    "unknown text key": (dict(text="mass=3"), "unknown key 'mass'"),
    "text not a number": (dict(text="density=heavy"), "is not a number"),
    "text nan": (dict(text="vx=nan"), "must be finite"),
    "text twice": (dict(text="vx=1 vx=2"), "given twice"),
    "bad static": (dict(text="static=maybe"), "expected true or false"),
    "density out of range": (dict(text="density=-5"), "density"),
    "non-uniform sphere": (dict(type_=Marker.SPHERE, scale=(0.1, 0.2, 0.1)), "must be equal"),
    "oval cylinder": (dict(type_=Marker.CYLINDER, scale=(0.1, 0.2, 0.1)), "must be equal"),
    "bad action": (dict(action=1), "action 1"),
}


@pytest.mark.parametrize("case", sorted(BAD_MARKERS))
def test_bad_spawn_markers_are_rejected_with_a_reason(case):
    kwargs, reason = BAD_MARKERS[case]
    with pytest.raises(mp.RequestError, match=reason.replace("(", r"\(")):
        mp.parse_spawn_marker(marker(**kwargs), "world")


def test_fluid_markers():
    req = mp.parse_fluid_marker(marker(pos=(0.2, 0.1, 0.3), scale=(0.1, 0.2, 0.1), text="vz=-1"), "world")
    np.testing.assert_allclose(req.lo, (0.15, 0.0, 0.25))
    np.testing.assert_allclose(req.hi, (0.25, 0.2, 0.35))
    assert req.velocity == (0.0, 0.0, -1.0)
    for kwargs, reason in [(dict(type_=Marker.SPHERE), "must be a CUBE"), (dict(quat=(0, 0, 0.7071, 0.7071)),
                           "identity"), (dict(action=Marker.DELETE), "can only be added"),
                           (dict(frame="map"), "world frame"), (dict(text="density=3"), "unknown key")]:
        with pytest.raises(mp.RequestError, match=reason):
            mp.parse_fluid_marker(marker(**kwargs), "world")


# -- parameters -------------------------------------------------------------------------------------
def test_parameter_table_and_validation():
    scene = load_scene("demo")
    defs = {d.name: d for d in (*P.NODE_PARAMS, *P.solver_defs(scene.config))}
    assert defs["solver.spacing"].default == scene.config.spacing and defs["solver.spacing"].read_only
    desc = P.descriptor(defs["solver.viscosity"])
    assert desc.floating_point_range[0].from_value == 0.0 and "Pa s" in desc.description
    assert P.descriptor(defs["publish.cloud_decimation"]).integer_range[0].from_value == 1
    assert P.validate(defs["real_time_factor"], -1.0) is not None
    assert P.validate(defs["real_time_factor"], 0.0) is None
    assert "one of" in P.validate(defs["solver.eos"], "ideal_gas")
    assert P.validate(defs["device"], "cuda:1") is None and P.validate(defs["device"], "gpu") is not None
    assert P.validate(defs["publish.cloud_decimation"], 2.5) is not None
    assert P.validate(defs["solver.gravity"], [0.0, 0.0]) is not None


# -- the runner -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "tiny.yaml"
    path.write_text(TINY_SCENE)
    return load_scene(str(path))


def test_fluid_add_and_reset_at_frame_boundaries(scene):
    runner = SimRunner(build_world(scene, "cpu"), "world")
    n0 = runner.world.state.count
    runner.step()
    [r] = runner.apply(FLUID_ADD, marker(pos=(0.3, 0.15, 0.2), scale=(0.06, 0.06, 0.06)))
    assert r.accepted and r.frame == 1 and runner.world.state.count > n0
    [bad] = runner.apply(FLUID_ADD, marker(type_=Marker.SPHERE))
    assert not bad.accepted and "CUBE" in bad.reason
    runner.step()
    [r] = runner.apply(RESET, Empty())
    assert r.accepted and runner.world.state.count == n0 and runner.frame_index == 2  # timeline goes on
    assert runner.request_stamp_ns(0) // runner.frame_dt_ns == 2


def test_output_schedule_is_a_function_of_the_frame():
    s = OutputSettings(cloud_rate=30.0, poses_rate=60.0, publish_clock=True)
    assert period_frames(30.0, 1 / 60) == 2 and period_frames(0.0, 1 / 60) == 0 and period_frames(500, 1 / 60) == 1
    bodies = ["poses", "markers", "tf", "odometry", "wrenches", "probes"]  # probes: at the poses rate
    assert due_outputs(s, 4, 1 / 60) == ["cloud", *bodies, "clock"]
    assert due_outputs(s, 5, 1 / 60) == [*bodies, "clock"]
    assert due_outputs(OutputSettings(cloud_rate=0, poses_rate=0, publish_clock=False), 4, 1 / 60) == []
    assert OutputSettings().publish_clock  # /clock is on by default: every stamp is simulated time


def test_outputs_skip_a_non_finite_frame(scene):
    from hetfluid_ros.io.convert import NonFiniteError

    runner = SimRunner(build_world(scene, "cpu"), "world")
    out = build_outputs(runner, ["cloud", "poses", "markers"], OutputSettings())
    assert out["cloud"].width == runner.world.state.count
    x = runner.world.positions()
    x[0, 2] = np.nan
    runner.world._replace_state(x, runner.world.velocities())
    with pytest.raises(NonFiniteError):
        build_outputs(runner, ["cloud"], OutputSettings())


def test_spawn_requests_through_the_runner(scene):
    runner = SimRunner(build_world(scene, "cpu", max_spheres_per_body=2000), "world")
    assert runner.bodies
    ok = runner.apply(SPAWN, MarkerArray(markers=[marker(ns="box", id_=1), marker(Marker.SPHERE, ns="ball", id_=2,
                                                                                   pos=(0.3, 0.15, 0.3))]))
    assert [r.accepted for r in ok] == [True, True], [r.reason for r in ok]
    assert runner.world.body_names() == ["box/1", "ball/2"]
    garbage = Path(scene.source).parent / "garbage.obj"
    garbage.write_bytes(b"\x00\xff not a mesh \x13" * 50)
    bad = runner.apply(SPAWN, MarkerArray(markers=[
        marker(Marker.MESH_RESOURCE, ns="bad", id_=1, mesh="file://" + str(garbage)),
        marker(ns="bad", id_=2, scale=(0.3, 0.3, 0.3), text="sphere_radius=0.001"),
        marker(ns="bad", id_=3, pos=(math.nan, 0, 0)),
        marker(action=Marker.DELETE, ns="nobody", id_=9)]))
    assert [r.accepted for r in bad] == [False] * 4
    assert "max" in bad[1].reason or "spheres" in bad[1].reason
    assert runner.world.body_names() == ["box/1", "ball/2"]
    runner.step()
    [r] = runner.apply(SPAWN, MarkerArray(markers=[marker(action=Marker.DELETE, ns="box", id_=1)]))
    assert r.accepted and runner.world.body_names() == ["ball/2"]
    out = build_outputs(runner, ["poses", "markers"], OutputSettings())
    assert len(out["poses"].poses) == 1 and [m.ns for m in out["markers"].markers[1:]] == ["ball"]
    [r] = runner.apply(SPAWN, MarkerArray(markers=[marker(action=Marker.DELETEALL)]))
    assert r.accepted and runner.world.body_names() == []


def test_request_stamps_stay_distinct_within_a_boundary(scene):
    runner = SimRunner(build_world(scene, "cpu"), "world")
    runner.step()
    a, b, c = (runner.next_request_stamp_ns() for _ in range(3))  # e.g. three batches while paused
    assert a < b < c and {s // runner.frame_dt_ns for s in (a, b, c)} == {1}
    runner.step()
    assert runner.next_request_stamp_ns() == 2 * runner.frame_dt_ns + 1


def odometry(name, pos=(0.2, 0.15, 0.3), quat=(0, 0, 0, 1), v=(0, 0, 0), w=(0, 0, 0), frame="world"):
    m = Odometry(header=Header(frame_id=frame), child_frame_id=name)
    m.pose.pose = marker(pos=pos, quat=quat).pose
    m.twist.twist.linear, m.twist.twist.angular = Vector3(x=v[0], y=v[1], z=v[2]), Vector3(x=w[0], y=w[1], z=w[2])
    return m


def test_set_state_teleports_a_body_between_frames(scene):
    runner = SimRunner(build_world(scene, "cpu", max_spheres_per_body=2000), "world")
    runner.apply(SPAWN, MarkerArray(markers=[marker(ns="box", id_=1), marker(ns="post", id_=1, pos=(0.3, 0.2, 0.05),
                                                                            text="static=true")]))
    runner.step()
    q = (0.0, 0.0, math.sin(0.3), math.cos(0.3))
    # twist in the body frame (REP 105): turned by q = 0.6 rad about z into the world frame
    [r] = runner.apply(SET_STATE, odometry("box/1", pos=(0.1, 0.1, 0.25), quat=q, v=(0.5, 0.0, -0.2), w=(0, 0, 1.0)))
    assert r.accepted and r.frame == 1, r.reason
    world_v = (0.5 * math.cos(0.6), 0.5 * math.sin(0.6), -0.2)
    names, pos, quat = runner.world.body_poses()
    lin, ang = runner.world.body_velocities()
    k = names.index("box/1")
    np.testing.assert_allclose(pos[k], (0.1, 0.1, 0.25), atol=1e-12)
    np.testing.assert_allclose(quat[k], q, atol=1e-12)
    np.testing.assert_allclose(lin[k], world_v, atol=1e-12)  # a box: its centre of mass is its origin
    np.testing.assert_allclose(ang[k], (0, 0, 1.0), atol=1e-12)
    runner.step()  # it flies on from there: +x, and turning about z
    names, pos2, _ = runner.world.body_poses()
    assert pos2[k][0] > 0.1 + 0.8 * world_v[0] * runner.frame_dt and pos2[k][1] > 0.1 + 0.8 * world_v[1] * \
        runner.frame_dt
    [r] = runner.apply(SET_STATE, odometry("post/1", pos=(0.35, 0.2, 0.05)))  # a static body moves...
    assert r.accepted, r.reason
    before = runner.world.body_poses()[1]
    assert before[names.index("post/1")][0] == 0.35
    rejected = runner.apply(SET_STATE, odometry("post/1", v=(1.0, 0, 0)))  # ...but is given no velocity
    rejected += runner.apply(SET_STATE, odometry("nobody/1"))
    rejected += runner.apply(SET_STATE, odometry("box/1", frame="map"))
    rejected += runner.apply(SET_STATE, odometry("box/1", quat=(0, 0, 0, 0)))
    rejected += runner.apply(SET_STATE, odometry("box/1", v=(math.inf, 0, 0)))
    rejected += runner.apply(SET_STATE, Marker())
    assert not any(r.accepted for r in rejected)
    assert [r.reason.split(":")[0] if ":" in r.reason else r.reason for r in rejected][:2] == \
        ["body 'post/1' is static", "no body named 'nobody/1'"]
    assert "world frame" in rejected[2].reason and "norm" in rejected[3].reason and "finite" in rejected[4].reason
    assert "expected an Odometry" in rejected[5].reason
    np.testing.assert_array_equal(runner.world.body_poses()[1], before)  # the rejected ones changed nothing


def test_a_delete_of_id_0_also_finds_a_plain_scene_name(scene):
    runner = SimRunner(build_world(scene, "cpu", max_spheres_per_body=2000), "world")
    runner.world.add_body(BodySpec(name="ball", shape="sphere", size=(0.03,), position=(0.2, 0.15, 0.3)))
    [r] = runner.apply(SPAWN, MarkerArray(markers=[marker(action=Marker.DELETE, ns="ball", id_=0)]))
    assert r.accepted and runner.world.body_names() == []


def test_an_odometry_message_published_back_restores_the_state(scene):
    """~/bodies/set_state takes ~/bodies/odometry's conventions (REP 105 twist of the body-frame origin)."""
    from hetfluid_ros.ros import frames

    runner = SimRunner(build_world(scene, "cpu", max_spheres_per_body=2000), "world")
    [r] = runner.apply(SPAWN, MarkerArray(markers=[marker(Marker.MESH_RESOURCE, ns="pot", id_=1, scale=(0.02,) * 3,
                                                          mesh="file://" + str(TEAPOT), pos=(0.2, 0.15, 0.32),
                                                          text="wx=3 wy=-2 vz=0.5")]))
    assert r.accepted, r.reason
    runner.step()
    w = runner.world
    [odom] = frames.odometry(runner.stamp_ns, "world", frames.body_states(w))
    assert np.linalg.norm(w.body_centers_of_mass()[0] - w.body_poses()[1][0]) > 1e-3  # the arm matters
    before = [np.array(a) for a in (*w.body_velocities(), w.body_centers_of_mass())]
    [r] = runner.apply(SET_STATE, odom)
    assert r.accepted, r.reason
    for got, want in zip((*w.body_velocities(), w.body_centers_of_mass()), before):
        np.testing.assert_allclose(got, want, atol=1e-9)
    odom.twist.twist.angular.x = 0.0  # control: another spin gives another centre-of-mass velocity
    runner.apply(SET_STATE, odom)
    assert np.abs(w.body_velocities()[0] - before[0]).max() > 1e-3
