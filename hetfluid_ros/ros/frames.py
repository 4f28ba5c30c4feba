"""Per-body frames and state messages: ``/tf``, ``~/bodies/odometry``, ``~/bodies/wrenches``.

Naming rule (msg_docs/bodies_frames.md): every *dynamic* body has the frame
``<prefix><body name>``, where the body name is the spawn marker's ``ns/id`` (or the scene's
name) and the prefix is the node's namespace without its slashes plus ``/`` (empty in the root
namespace), so two simulators in two namespaces never share a frame. Order: the dynamic bodies
in :meth:`World.body_names` order (the order of ``~/bodies/poses`` with the static bodies left
out). The frame's origin is the body-frame origin of ``~/bodies/poses`` (the point the spawn
pose named), its axes the body's.

Pure functions over a World; no rclpy Node.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import TransformStamped, WrenchStamped
from nav_msgs.msg import Odometry

from ..io import convert
from ..io.tf_message import TFMessage
from ..sim.rigid.bodies import quat_to_matrix_np


def frame_prefix(namespace: str) -> str:
    """The body-frame prefix for a node namespace: ``'/'`` -> ``''``, ``'/sim/a'`` -> ``'sim/a/'``."""
    ns = namespace.strip("/")
    return ns + "/" if ns else ""


@dataclass
class BodyStates:
    """The dynamic bodies of one frame, float64, world axes unless noted."""

    names: list
    frames: list  # child frame ids
    origin: np.ndarray  # (n,3) body-frame origin [m]
    quat: np.ndarray  # (n,4) xyzw, body to world
    com: np.ndarray  # (n,3) centre of mass [m]
    velocity: np.ndarray  # (n,3) of the centre of mass [m/s]
    omega: np.ndarray  # (n,3) angular velocity [rad/s]
    force: np.ndarray  # (n,3) fluid force on the body, mean over the frame [N]
    torque: np.ndarray  # (n,3) fluid torque about the COM, mean over the frame [N m]

    @property
    def rotation(self) -> np.ndarray:
        return quat_to_matrix_np(self.quat) if len(self.names) else np.zeros((0, 3, 3))

    def to_body(self, vectors: np.ndarray) -> np.ndarray:
        """World-axis vectors (n,3) in each body's axes: R^T v."""
        return np.einsum("nji,nj->ni", self.rotation, vectors)


def body_states(world, prefix: str = "") -> BodyStates:
    """The dynamic bodies' states (NonFiniteError if any value is not finite)."""
    names, pos, quat = world.body_poses()
    dynamic = np.array([not spec.static for spec in world.body_specs()], bool)
    lin, ang = world.body_velocities()
    com = world.body_centers_of_mass()
    force, torque = world.body_hydro_wrenches()
    idx = np.flatnonzero(dynamic) if len(names) else np.zeros(0, np.int64)
    sel = [np.asarray(a, np.float64).reshape(len(names), width)[idx]
           for a, width in ((pos, 3), (quat, 4), (com, 3), (lin, 3), (ang, 3), (force, 3), (torque, 3))]
    convert.check_finite("body states", *sel)
    chosen = [names[i] for i in idx]
    return BodyStates(chosen, [prefix + n for n in chosen], *sel)


def _set_vec(target, values) -> None:
    target.x, target.y, target.z = values


def _set_stamp(header, stamp_ns: int, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(stamp_ns), convert.NS_PER_S)
    header.frame_id = frame_id


# The builders fill default-constructed messages in place (one construction per message, Python floats
# from tolist()): with hundreds of bodies a frame they run every frame on the simulation thread.

def tf_message(stamp_ns: int, parent: str, s: BodyStates):
    """``/tf``: one TransformStamped (parent -> body frame) per dynamic body."""
    out = []
    for child, p, q in zip(s.frames, s.origin.tolist(), s.quat.tolist()):
        t = TransformStamped(child_frame_id=child)
        _set_stamp(t.header, stamp_ns, parent)
        _set_vec(t.transform.translation, p)
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = q
        out.append(t)
    return TFMessage(transforms=out)


def odometry(stamp_ns: int, parent: str, s: BodyStates) -> list:
    """``~/bodies/odometry``: one nav_msgs/Odometry per dynamic body.

    pose: the body frame in ``parent``; twist (REP 105): the velocity of the body-frame origin and
    the angular velocity, both in the body's axes (``child_frame_id``). Covariances are zero: the
    state is exact.
    """
    v_origin = s.velocity + np.cross(s.omega, s.origin - s.com) if len(s.names) else s.velocity
    v_body, w_body = s.to_body(v_origin).tolist(), s.to_body(s.omega).tolist()
    out = []
    for child, p, q, v, w in zip(s.frames, s.origin.tolist(), s.quat.tolist(), v_body, w_body):
        m = Odometry(child_frame_id=child)
        _set_stamp(m.header, stamp_ns, parent)
        pose = m.pose.pose
        _set_vec(pose.position, p)
        o = pose.orientation
        o.x, o.y, o.z, o.w = q
        _set_vec(m.twist.twist.linear, v)
        _set_vec(m.twist.twist.angular, w)
        out.append(m)
    return out


def wrenches(stamp_ns: int, s: BodyStates) -> list:
    """``~/bodies/wrenches``: the fluid's force and torque about the centre of mass on each dynamic
    body, mean over the frame, in the body's axes (header.frame_id = the body frame)."""
    out = []
    for child, f, t in zip(s.frames, s.to_body(s.force).tolist(), s.to_body(s.torque).tolist()):
        m = WrenchStamped()
        _set_stamp(m.header, stamp_ns, child)
        _set_vec(m.wrench.force, f)
        _set_vec(m.wrench.torque, t)
        out.append(m)
    return out
