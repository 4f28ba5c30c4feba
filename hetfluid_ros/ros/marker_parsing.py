"""visualization_msgs/Marker -> simulation requests (BodySpec, fluid box), validated with a reason.

No rclpy Node here: the node, the resimulator and the tests call these functions directly.

Spawn markers (``~/spawn``, a MarkerArray; each marker is one request):

* ``action`` ADD (= MODIFY) spawns body ``ns/id`` or replaces it; DELETE removes it; DELETEALL
  removes every dynamic body (static bodies stay).
* ``type`` CUBE (scale = full extents x, y, z [m]), SPHERE (scale x = y = z = diameter [m]),
  CYLINDER (scale x = y = diameter, z = height [m], axis along the body z), MESH_RESOURCE
  (``mesh_resource`` = ``file:///abs/path.obj`` or ``package://pkg/rel/path.obj``, scale = per-axis
  scale factors). Any other type is rejected.
* ``pose`` is the body frame in the world frame; ``header.frame_id`` must be the node's frame_id.
* ``text`` holds body properties as ``key=value`` pairs separated by spaces, commas or
  semicolons (see :data:`BODY_KEYS`), e.g. ``"density=800 friction=0.3 vx=0.5"``.

Fluid markers (``~/fluid/add``): a CUBE (ADD) whose pose (identity orientation) and scale give an
axis-aligned box that is filled with fluid on the solver's lattice; ``text`` may hold vx vy vz.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
from visualization_msgs.msg import Marker

from ..sim.rigid.spec import BodySpec
from ..sim.scenes import is_file

BODY_KEYS = {
    "density": "body density [kg/m^3] (default 500)",
    "static": "true|false: a static body never moves (default false)",
    "friction": "Coulomb friction coefficient [-] (default 0.5)",
    "restitution": "coefficient of restitution in (0, 1] [-] (default 0.5)",
    "vx": "initial linear velocity x [m/s], world frame (also vy, vz)",
    "vy": "initial linear velocity y [m/s]",
    "vz": "initial linear velocity z [m/s]",
    "wx": "initial angular velocity about world x [rad/s] (also wy, wz)",
    "wy": "initial angular velocity about world y [rad/s]",
    "wz": "initial angular velocity about world z [rad/s]",
    "sphere_radius": "discretisation sphere radius [m] (default: the node's)",
}
"""Keys accepted in a spawn marker's text, with their meaning and unit."""

FLUID_KEYS = {"vx": "initial velocity x [m/s]", "vy": "initial velocity y [m/s]", "vz": "initial velocity z [m/s]"}

TYPE_NAMES = {Marker.ARROW: "ARROW", Marker.CUBE: "CUBE", Marker.SPHERE: "SPHERE", Marker.CYLINDER: "CYLINDER",
              Marker.LINE_STRIP: "LINE_STRIP", Marker.LINE_LIST: "LINE_LIST", Marker.CUBE_LIST: "CUBE_LIST",
              Marker.SPHERE_LIST: "SPHERE_LIST", Marker.POINTS: "POINTS", Marker.TEXT_VIEW_FACING: "TEXT_VIEW_FACING",
              Marker.MESH_RESOURCE: "MESH_RESOURCE", Marker.TRIANGLE_LIST: "TRIANGLE_LIST"}
ACTION_NAMES = {Marker.ADD: "ADD", Marker.DELETE: "DELETE", Marker.DELETEALL: "DELETEALL"}
MAX_COORDINATE = 1e6
"""[m] Farthest accepted position from the origin on any axis: positions are float32 on the device,
whose step there (6 cm) is already coarser than a fluid lattice (and 1e39 would be inf)."""
_REL_TOL = 1e-6


class RequestError(ValueError):
    """A request that cannot be applied; the message is the reason shown in ~/status."""


@dataclass(frozen=True)
class SpawnRequest:
    """What one spawn marker asks for: ``action`` 'add' (with ``spec``), 'delete' or 'delete_all'."""

    action: str
    name: str
    spec: BodySpec | None = None


@dataclass(frozen=True)
class BodyStateRequest:
    """What one ~/set_entity_state message asks for: body ``name`` to this pose and velocity."""

    name: str
    position: tuple
    orientation: tuple  # unit quaternion xyzw
    linear_velocity: tuple  # of the body-frame origin [m/s], in the body frame (REP 105, as ~/bodies/odometry)
    angular_velocity: tuple  # [rad/s], in the body frame


@dataclass(frozen=True)
class FluidBoxRequest:
    lo: tuple
    hi: tuple
    velocity: tuple


def marker_name(marker: Marker) -> str:
    """The body name of a marker: ``"ns/id"``."""
    return f"{marker.ns}/{marker.id}"


def parse_text(text: str, allowed: dict) -> dict[str, float | bool]:
    """``"density=800, static=true"`` -> {'density': 800.0, 'static': True}; RequestError on bad input."""
    out: dict[str, float | bool] = {}
    for token in text.replace(",", " ").replace(";", " ").split():
        key, sep, value = token.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise RequestError(f"text: {token!r} is not key=value (keys: {', '.join(allowed)})")
        if key not in allowed:
            raise RequestError(f"text: unknown key {key!r} (keys: {', '.join(allowed)})")
        if key in out:
            raise RequestError(f"text: key {key!r} given twice")
        if key == "static":
            low = value.lower()
            if low not in ("true", "false", "1", "0", "yes", "no"):
                raise RequestError(f"text: static={value!r}: expected true or false")
            out[key] = low in ("true", "1", "yes")
            continue
        try:
            number = float(value)
        except ValueError:
            raise RequestError(f"text: {key}={value!r} is not a number") from None
        if not math.isfinite(number):
            raise RequestError(f"text: {key}={value!r} must be finite")
        out[key] = number
    return out


def check_frame(marker: Marker, frame_id: str) -> None:
    got = marker.header.frame_id.lstrip("/")
    if got != frame_id.lstrip("/"):
        raise RequestError(f"header.frame_id {marker.header.frame_id!r} is not the world frame {frame_id!r} "
                           "(poses must be given in the world frame)")


def parse_pose(pose) -> tuple[np.ndarray, np.ndarray]:
    """A geometry_msgs/Pose -> (position, unit quaternion xyzw); RequestError when unusable."""
    p, q = pose.position, pose.orientation
    pos = np.array([p.x, p.y, p.z], float)
    quat = np.array([q.x, q.y, q.z, q.w], float)
    if not np.all(np.isfinite(pos)):
        raise RequestError(f"pose.position must be finite, got {pos.tolist()}")
    if np.any(np.abs(pos) > MAX_COORDINATE):
        raise RequestError(f"pose.position {pos.tolist()} is farther than {MAX_COORDINATE:g} m from the origin "
                           "(float32 device positions cannot resolve the lattice there)")
    if not np.all(np.isfinite(quat)):
        raise RequestError(f"pose.orientation must be finite, got {quat.tolist()}")
    with np.errstate(over="ignore"):  # a huge finite quaternion has an inf norm: refused below
        norm = float(np.linalg.norm(quat))
    if not 0.5 < norm < 2.0:
        raise RequestError(f"pose.orientation: quaternion norm {norm:.3g} is not close to 1 (x y z w = {quat.tolist()})")
    return pos, quat / norm


def _scale(marker: Marker) -> np.ndarray:
    s = np.array([marker.scale.x, marker.scale.y, marker.scale.z], float)
    if not np.all(np.isfinite(s)):
        raise RequestError(f"scale must be finite, got {s.tolist()}")
    if np.any(s <= 0):
        raise RequestError(f"scale must be positive on every axis, got {s.tolist()}")
    return s


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= _REL_TOL * max(abs(a), abs(b))


def resolve_mesh_uri(uri: str) -> str:
    """``file:///abs/x.obj`` or ``package://pkg/rel/x.obj`` (or a plain absolute path) -> an existing file path."""
    if not uri:
        raise RequestError("mesh_resource: empty (give file:///abs/path.obj or package://pkg/path.obj)")
    parsed = urlparse(uri)
    if parsed.scheme == "file":
        path = Path(unquote(parsed.netloc + parsed.path))
    elif parsed.scheme == "package":
        path = _package_share(parsed.netloc) / unquote(parsed.path).lstrip("/")
    elif parsed.scheme == "" and os.path.isabs(uri):
        path = Path(uri)
    else:
        raise RequestError(f"mesh_resource {uri!r}: only file:// and package:// URIs are supported")
    if not is_file(path):
        raise RequestError(f"mesh_resource {uri!r}: no such file {str(path)!r}")
    return str(path)


def _package_share(package: str) -> Path:
    if not package:
        raise RequestError("mesh_resource: package:// URI without a package name")
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package))
    except Exception:  # no AMENT_PREFIX_PATH, or the package is not in the index
        pass
    candidate = Path(sys.prefix) / "share" / package
    if candidate.is_dir():
        return candidate
    if package == "hetfluid_ros":  # running from a source checkout: the repository root
        return Path(__file__).resolve().parents[2]
    raise RequestError(f"mesh_resource: package {package!r} not found (is its install sourced?)")


def parse_spawn_marker(marker: Marker, frame_id: str) -> SpawnRequest:
    """Validate one ~/spawn marker; raises RequestError with the reason."""
    name = marker_name(marker)
    if marker.action == Marker.DELETEALL:
        return SpawnRequest("delete_all", name)
    if marker.action == Marker.DELETE:
        return SpawnRequest("delete", name)
    if marker.action != Marker.ADD:
        raise RequestError(f"action {marker.action}: expected ADD (0), DELETE (2) or DELETEALL (3)")
    check_frame(marker, frame_id)
    if marker.type not in (Marker.CUBE, Marker.SPHERE, Marker.CYLINDER, Marker.MESH_RESOURCE):
        kind = TYPE_NAMES.get(marker.type, str(marker.type))
        raise RequestError(f"type {kind}: a body must be CUBE, SPHERE, CYLINDER or MESH_RESOURCE")
    position, quat = parse_pose(marker.pose)
    scale = _scale(marker)
    props = parse_text(marker.text, BODY_KEYS)
    mesh_path = None
    if marker.type == Marker.CUBE:
        shape, size = "box", tuple(scale)
    elif marker.type == Marker.SPHERE:
        if not (_same(scale[0], scale[1]) and _same(scale[0], scale[2])):
            raise RequestError(f"SPHERE: scale x, y, z must be equal (the diameter), got {scale.tolist()}")
        shape, size = "sphere", (scale[0] / 2,)
    elif marker.type == Marker.CYLINDER:
        if not _same(scale[0], scale[1]):
            raise RequestError(f"CYLINDER: scale x and y must be equal (the diameter), got {scale.tolist()}")
        shape, size = "cylinder", (scale[0] / 2, scale[2])
    else:
        shape, size = "mesh", tuple(scale)
        mesh_path = resolve_mesh_uri(marker.mesh_resource)
    kwargs = {k: props[k] for k in ("density", "friction", "restitution", "sphere_radius") if k in props}
    try:
        spec = BodySpec(
            name=name, shape=shape, size=size, position=tuple(position), orientation=tuple(quat),
            linear_velocity=(props.get("vx", 0.0), props.get("vy", 0.0), props.get("vz", 0.0)),
            angular_velocity=(props.get("wx", 0.0), props.get("wy", 0.0), props.get("wz", 0.0)),
            static=bool(props.get("static", False)), mesh_path=mesh_path, **kwargs)
    except ValueError as exc:
        raise RequestError(str(exc)) from None
    return SpawnRequest("add", name, spec)


def parse_entity_state(odom, frame_id: str) -> BodyStateRequest:
    """Validate one ~/bodies/set_state message (nav_msgs/Odometry as ~/bodies/odometry publishes it:
    child_frame_id = body name, pose in ``header.frame_id`` (the world frame or empty), twist in the
    body frame); RequestError if bad."""
    name = odom.child_frame_id
    if not name:
        raise RequestError("child_frame_id: empty (give the body's name, e.g. 'crate/1')")
    if odom.header.frame_id.lstrip("/") not in ("", frame_id.lstrip("/")):
        raise RequestError(f"header.frame_id {odom.header.frame_id!r} is not the world frame {frame_id!r} "
                           "(poses and twists must be given in the world frame)")
    position, quat = parse_pose(odom.pose.pose)
    lin, ang = odom.twist.twist.linear, odom.twist.twist.angular
    v = np.array([lin.x, lin.y, lin.z], float)
    w = np.array([ang.x, ang.y, ang.z], float)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
        raise RequestError(f"twist must be finite, got linear {v.tolist()} angular {w.tolist()}")
    return BodyStateRequest(name, tuple(position.tolist()), tuple(quat.tolist()), tuple(v.tolist()),
                            tuple(w.tolist()))


def parse_fluid_marker(marker: Marker, frame_id: str) -> FluidBoxRequest:
    """Validate one ~/fluid/add marker (CUBE, ADD, axis-aligned); raises RequestError with the reason."""
    if marker.action != Marker.ADD:
        raise RequestError(f"action {ACTION_NAMES.get(marker.action, marker.action)}: fluid boxes can only be added")
    check_frame(marker, frame_id)
    if marker.type != Marker.CUBE:
        kind = TYPE_NAMES.get(marker.type, str(marker.type))
        raise RequestError(f"type {kind}: a fluid box must be a CUBE")
    position, quat = parse_pose(marker.pose)
    if not np.allclose(np.abs(quat), [0, 0, 0, 1], atol=1e-6):
        raise RequestError(f"pose.orientation must be identity (fluid boxes are axis-aligned), got {quat.tolist()}")
    scale = _scale(marker)
    props = parse_text(marker.text, FLUID_KEYS)
    lo, hi = position - scale / 2, position + scale / 2
    vel = (props.get("vx", 0.0), props.get("vy", 0.0), props.get("vz", 0.0))
    return FluidBoxRequest(tuple(lo.tolist()), tuple(hi.tolist()), tuple(float(v) for v in vel))
