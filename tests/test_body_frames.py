"""Body frames, odometry and the hydrodynamic wrench against the World's own state (no ROS graph)."""

import math
from pathlib import Path

import numpy as np
import pytest

from hetfluid_ros.io import msg_defs, tf_message
from hetfluid_ros.ros.frames import frame_prefix
from hetfluid_ros.ros.runner import BODY_KEYS, OutputSettings, SimRunner, build_outputs, build_world
from hetfluid_ros.sim.rigid.bodies import quat_to_matrix_np
from hetfluid_ros.sim.rigid.spec import BodySpec
from hetfluid_ros.sim.scenes import load_scene

TEAPOT = Path(__file__).resolve().parents[1] / "hetfluid_ros" / "sim" / "scenes" / "meshes" / "teapot.obj"


def _floating(coupling: str):
    return build_world(load_scene("floating_box", {"spacing": 0.02, "coupling": coupling}), "cpu")


@pytest.mark.parametrize("coupling", ["boundary", "dem"])
def test_the_wrench_is_the_fluid_impulse_that_changed_the_body_momentum(coupling):
    # The floating box touches nothing but the fluid, so over a frame sum(F dt) = m dv - m g T exactly
    # (symplectic Euler, float64): the reported mean force must balance the momentum change.
    w = _floating(coupling)
    k = w.body_names().index("box")
    m = float(w.rigid.pack().mass[0])
    g = np.asarray(w.model.config.gravity, float)
    T = w.model.config.frame_dt
    for _ in range(2):
        v0 = w.body_velocities()[0][k].copy()
        w.step_frame()
        v1 = w.body_velocities()[0][k]
        force, torque = w.body_hydro_wrenches()
        expected = m * ((v1 - v0) / T - g)
        assert np.abs(force[k] - expected).max() < 1e-9 * m * 9.81, (force[k], expected)
    assert force[k][2] > 0.05 * m * 9.81  # the box is entering the water: buoyancy builds up
    assert np.abs(torque[k]).max() < 1e-3 * m * 9.81 * 0.16  # upright and symmetric: next to no torque


def test_frames_odometry_and_wrench_messages_follow_the_world():
    w = _floating("boundary")
    # a spinning, moving mesh in the air: its centre of mass is not its origin, so the twist of the
    # origin differs from the COM velocity
    w.add_body(BodySpec(name="pot/7", shape="mesh", size=(0.02, 0.02, 0.02), position=(0.2, 0.2, 0.3),
                        mesh_path=str(TEAPOT), orientation=(0.0, 0.0, math.sin(0.3), math.cos(0.3)),
                        linear_velocity=(0.3, -0.1, 0.2), angular_velocity=(0.5, 1.5, -2.0)))
    runner = SimRunner(w, "world", frame_prefix("/sim/"))
    runner.step()
    origin0 = w.body_poses()[1].copy()
    msgs = build_outputs(runner, BODY_KEYS, OutputSettings())
    names, pos, quat = w.body_poses()
    lin, ang = w.body_velocities()
    com = w.body_centers_of_mass()
    force, torque = w.body_hydro_wrenches()
    dynamic = [i for i, s in enumerate(w.body_specs()) if not s.static]
    assert [names[i] for i in dynamic] == ["box", "pot/7"]
    tf = msgs["tf"]
    assert [t.child_frame_id for t in tf.transforms] == ["sim/box", "sim/pot/7"]
    assert [m.child_frame_id for m in msgs["odometry"]] == ["sim/box", "sim/pot/7"]
    assert [m.header.frame_id for m in msgs["wrenches"]] == ["sim/box", "sim/pot/7"]
    stamp = runner.stamp_ns
    for j, i in enumerate(dynamic):
        t, odo, wr = tf.transforms[j], msgs["odometry"][j], msgs["wrenches"][j]
        assert t.header.frame_id == odo.header.frame_id == "world"
        for m in (t, odo, wr):
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == stamp
        tr = t.transform.translation
        assert (tr.x, tr.y, tr.z) == tuple(pos[i])
        q = t.transform.rotation
        assert (q.x, q.y, q.z, q.w) == tuple(quat[i])
        p = odo.pose.pose.position
        assert (p.x, p.y, p.z) == tuple(pos[i])
        r = quat_to_matrix_np(quat[i:i + 1])[0]
        v_origin = lin[i] + np.cross(ang[i], pos[i] - com[i])
        tw = odo.twist.twist
        np.testing.assert_allclose([tw.linear.x, tw.linear.y, tw.linear.z], r.T @ v_origin, atol=1e-12)
        np.testing.assert_allclose([tw.angular.x, tw.angular.y, tw.angular.z], r.T @ ang[i], atol=1e-12)
        f, tq = wr.wrench.force, wr.wrench.torque
        np.testing.assert_allclose([f.x, f.y, f.z], r.T @ force[i], atol=1e-12)
        np.testing.assert_allclose([tq.x, tq.y, tq.z], r.T @ torque[i], atol=1e-12)
    assert np.abs(force[names.index("box")]).max() > 0.0  # the wet box feels the fluid ...
    assert not force[names.index("pot/7")].any() and not torque[names.index("pot/7")].any()  # the dry pot not
    # the origin's twist is its real velocity: one more frame moves the pot's origin by about v dt
    k = names.index("pot/7")
    r = quat_to_matrix_np(quat[k:k + 1])[0]
    tw = msgs["odometry"][1].twist.twist
    v_world = r @ np.array([tw.linear.x, tw.linear.y, tw.linear.z])
    runner.step()
    moved = (w.body_poses()[1][k] - origin0[k]) / runner.frame_dt
    # horizontally (no gravity there) the origin moves at its twist, to the frame's rotation error
    assert np.linalg.norm(moved[:2] - v_world[:2]) < 0.01 * np.linalg.norm(v_world[:2]), (moved, v_world)
    # the COM velocity in its place misses by far more (a test that can fail)
    assert np.linalg.norm(moved[:2] - lin[k][:2]) > 10 * np.linalg.norm(moved[:2] - v_world[:2])
    w.reset()
    assert not w.body_hydro_wrenches()[0].any()  # a reset forgets the last frame's wrenches
    w.clear_bodies()
    empty = build_outputs(runner, BODY_KEYS, OutputSettings())
    assert empty["tf"].transforms == [] and empty["odometry"] == [] and empty["wrenches"] == []


def test_tf_message_cdr_matches_rosbags_and_reads_back():
    from geometry_msgs.msg import TransformStamped
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = []
    for k, child in enumerate(["a", "crate/1", "sim/pot/12"]):
        t = TransformStamped(child_frame_id=child)
        t.header.frame_id, t.header.stamp.sec, t.header.stamp.nanosec = "world", 3 + k, 7 * k
        t.transform.translation.x, t.transform.translation.z = 0.5 * k, -1.25
        t.transform.rotation.y, t.transform.rotation.w = 0.6, 0.8
        ts.append(t)
    msg = tf_message.TFMessage(transforms=ts)
    data = tf_message.serialize(msg)
    store = get_typestore(Stores.EMPTY)
    text = msg_defs.full_text(tf_message.TYPE_NAME)
    store.register(get_types_from_msg(text, tf_message.TYPE_NAME))
    decoded = store.deserialize_cdr(data, tf_message.TYPE_NAME)
    assert [t.child_frame_id for t in decoded.transforms] == ["a", "crate/1", "sim/pot/12"]
    assert decoded.transforms[2].transform.translation.x == 1.0 and decoded.transforms[1].header.stamp.sec == 4
    assert store.serialize_cdr(decoded, tf_message.TYPE_NAME) == data  # byte for byte what rosbags writes
    assert tf_message.deserialize(data).transforms == ts
    # the bundled hash is the RIHS01 hash of that definition
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    assert msg_defs.type_hash(tf_message.TYPE_NAME) == jazzy.hash_rihs01(tf_message.TYPE_NAME)
    if tf_message.HAVE_TF2_MSGS:  # with an apt-installed ROS: rclpy's own bytes
        from rclpy.serialization import serialize_message
        assert serialize_message(msg) == data
    with pytest.raises(ValueError):
        tf_message.deserialize(data[:-3])
