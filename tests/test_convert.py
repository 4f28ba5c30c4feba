"""numpy <-> ROS message conversions (io/convert.py): layouts, exact round trips, NaN refusal."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker

from hetfluid_ros.io import convert
from hetfluid_ros.sim.rigid.spec import BodySpec


def _state(n=37, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, 3)).astype(np.float32), rng.uniform(900, 1100, n).astype(np.float32),
            rng.normal(size=(n, 3)).astype(np.float32))


def test_fluid_cloud_layout_and_round_trip():
    pos, rho, vel = _state()
    msg = convert.fluid_cloud(1_500_000_001, "world", pos, rho, vel)
    assert [f.name for f in msg.fields] == [*convert.FLUID_FIELDS, "intensity"]
    assert all(f.datatype == PointField.FLOAT32 and f.count == 1 for f in msg.fields)
    assert [f.offset for f in msg.fields] == [0, 4, 8, 12, 16, 16]  # intensity = the speed bytes
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 37, 20, 20 * 37)
    assert msg.is_dense and not msg.is_bigendian and msg.header.frame_id == "world"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_001)
    back = convert.cloud_to_numpy(deserialize_message(serialize_message(msg), PointCloud2))
    np.testing.assert_array_equal(np.stack([back["x"], back["y"], back["z"]], 1), pos)
    np.testing.assert_array_equal(back["density"], rho)
    np.testing.assert_allclose(back["speed"], np.linalg.norm(vel.astype(np.float64), axis=1), rtol=1e-6)
    np.testing.assert_array_equal(back["intensity"], back["speed"])


def test_decimation_keeps_every_nth_particle():
    pos, rho, vel = _state(10)
    msg = convert.fluid_cloud(0, "world", pos, rho, vel, decimation=3)
    assert msg.width == 4
    np.testing.assert_array_equal(convert.cloud_xyz(msg), pos[::3])
    with pytest.raises(ValueError, match="decimation"):
        convert.fluid_cloud(0, "world", pos, rho, vel, decimation=0)


def test_empty_cloud_is_valid():
    msg = convert.fluid_cloud(0, "world", np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)))
    assert msg.width == 0 and len(msg.data) == 0 and len(msg.fields) == 6
    assert convert.cloud_xyz(msg).shape == (0, 3)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_refused(bad):
    pos, rho, vel = _state()
    pos[3, 1] = bad
    with pytest.raises(convert.NonFiniteError):
        convert.fluid_cloud(0, "world", pos, rho, vel)
    pos[3, 1] = 0
    vel[5, 2] = bad  # speed would be non-finite
    with pytest.raises(convert.NonFiniteError):
        convert.fluid_cloud(0, "world", pos, rho, vel)
    with pytest.raises(convert.NonFiniteError):
        convert.pose_array(0, "world", [[0, bad, 0]], [[0, 0, 0, 1]])
    with pytest.raises(convert.NonFiniteError):
        convert.body_markers(0, "world", [BodySpec("a/1", "sphere", (0.1,))], [[0, 0, 0]], [[0, bad, 0, 1]])


def test_pose_array_is_exact_in_float64():
    rng = np.random.default_rng(3)
    pos = rng.normal(size=(5, 3))
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    msg = convert.pose_array(42, "world", pos, q)
    p2, q2 = convert.pose_array_to_numpy(msg)
    assert (p2 == pos).all() and (q2 == q).all()
    assert convert.pose_array_to_numpy(convert.pose_array(0, "world", np.zeros((0, 3)), np.zeros((0, 4))))[0].shape \
        == (0, 3)


def test_body_markers_name_shape_and_pose():
    specs = [BodySpec("crates/3", "box", (0.1, 0.2, 0.3)), BodySpec("balls/7", "sphere", (0.05,), static=True),
             BodySpec("cans/0", "cylinder", (0.04, 0.2)), BodySpec("pot", "mesh", (2.0, 2.0, 2.0), mesh_path="/m/t.obj")]
    pos = np.arange(12, dtype=float).reshape(4, 3)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
    msg = convert.body_markers(7, "world", specs, pos, quat)
    assert msg.markers[0].action == Marker.DELETEALL
    box, ball, can, pot = msg.markers[1:]
    assert (box.ns, box.id, box.type) == ("crates", 3, Marker.CUBE)
    assert (box.scale.x, box.scale.y, box.scale.z) == (0.1, 0.2, 0.3)
    assert (ball.ns, ball.id, ball.type, ball.scale.x) == ("balls", 7, Marker.SPHERE, 0.1)
    assert ball.color != box.color  # static and dynamic bodies differ in colour
    assert (can.type, can.scale.x, can.scale.z) == (Marker.CYLINDER, 0.08, 0.2)
    assert (pot.ns, pot.id, pot.type, pot.mesh_resource) == ("pot", 0, Marker.MESH_RESOURCE, "file:///m/t.obj")
    assert (can.pose.position.x, can.pose.position.y, can.pose.position.z) == (6.0, 7.0, 8.0)
    assert all(m.header.frame_id == "world" for m in msg.markers)
    assert len({id(m.header) for m in msg.markers}) == len(msg.markers)  # no shared headers


def test_diagnostics_and_time():
    st = convert.diagnostic_status("hetfluid: x", "warn", "slow", {"dt_s": 1.25e-4, "ok": True, "n": 3})
    assert convert.diagnostic_values(st) == {"dt_s": "0.000125", "ok": "true", "n": "3"}
    arr = convert.diagnostic_array(5 * convert.NS_PER_S + 7, [st])
    assert convert.ns_from_time(arr.header.stamp) == 5 * convert.NS_PER_S + 7
    assert convert.ns_from_time(convert.clock(123).clock) == 123
    assert convert.split_body_name("a/b/12") == ("a/b", 12)
    assert convert.split_body_name("lonely") == ("lonely", 0)
