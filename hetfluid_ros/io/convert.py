"""numpy <-> ROS messages for the node's outputs: clouds, poses, body markers, diagnostics, time.

Pure functions over message classes; no rclpy Node is needed, so the node, the offline
simulator, the replayer and the tests share them. Builders refuse non-finite input with
:class:`NonFiniteError` (the node then skips that frame's output and reports an error), so a
NaN never reaches a topic or a recording.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion, Vector3
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

NS_PER_S = 1_000_000_000

FLUID_FIELDS = ("x", "y", "z", "density", "speed")
"""PointCloud2 data columns of ~/fluid/points, all float32: position [m], density [kg/m^3], speed [m/s]."""
FLUID_ALIASES = (("intensity", "speed"),)
"""Extra fields that name a column again: ``intensity`` reads the speed bytes (offset 16), so RViz2 and
Foxglove colour the cloud by speed with their default settings, at no cost in bytes."""
RIGID_FIELDS = ("x", "y", "z")
"""PointCloud2 fields of ~/rigid/points, all float32: sphere centre [m]."""

_DATATYPES = {PointField.FLOAT32: np.float32, PointField.FLOAT64: np.float64, PointField.INT32: np.int32,
              PointField.UINT32: np.uint32, PointField.INT16: np.int16, PointField.UINT16: np.uint16,
              PointField.INT8: np.int8, PointField.UINT8: np.uint8}


class NonFiniteError(ValueError):
    """An array meant for a message holds NaN or inf."""


def check_finite(label: str, *arrays) -> None:
    """Raise NonFiniteError naming ``label`` if any array holds NaN or inf."""
    for a in arrays:
        a = np.asarray(a)
        if a.size and not np.all(np.isfinite(a)):
            bad = int(np.count_nonzero(~np.isfinite(a)))
            raise NonFiniteError(f"{label}: {bad} non-finite values")


# -- time ------------------------------------------------------------------------------------------
def time_from_ns(ns: int) -> Time:
    ns = int(ns)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def ns_from_time(t: Time) -> int:
    return int(t.sec) * NS_PER_S + int(t.nanosec)


def header(stamp_ns: int, frame_id: str) -> Header:
    """A fresh header (never share one header object between messages)."""
    return Header(stamp=time_from_ns(stamp_ns), frame_id=frame_id)


def clock(stamp_ns: int) -> Clock:
    return Clock(clock=time_from_ns(stamp_ns))


# -- point clouds ----------------------------------------------------------------------------------
def cloud_from_fields(stamp_ns: int, frame_id: str, columns: Sequence[tuple[str, np.ndarray]],
                      aliases: Sequence[tuple[str, str]] = ()) -> PointCloud2:
    """An unorganised (height 1), little-endian, dense PointCloud2 of float32 fields.

    ``columns`` is a list of (name, array) with arrays of shape (n,) or (n, k) (k consecutive
    fields are then expected as k names joined by ',', e.g. ``("x,y,z", positions)``).
    ``aliases``: (new name, existing name) pairs, fields that point at an existing field's bytes.
    """
    names, cols = [], []
    for name, arr in columns:
        arr = np.asarray(arr, dtype=np.float32)
        parts = name.split(",")
        width = arr.shape[1] if arr.ndim == 2 else 1
        if arr.ndim > 2 or width != len(parts):
            raise ValueError(f"cloud column {name!r}: {width} values per point for {len(parts)} names")
        names += parts
        cols.append(arr.reshape(-1, len(parts)))
    n = len(cols[0]) if cols else 0
    if any(len(c) != n for c in cols):
        raise ValueError("cloud columns differ in length")
    data = np.concatenate(cols, axis=1) if cols else np.zeros((0, 0), np.float32)
    return cloud_from_array(stamp_ns, frame_id, names, data, aliases)


def cloud_from_array(stamp_ns: int, frame_id: str, names: Sequence[str], data: np.ndarray,
                     aliases: Sequence[tuple[str, str]] = ()) -> PointCloud2:
    """The PointCloud2 of an (n, len(names)) float32 array, one field per column (see cloud_from_fields)."""
    check_finite("point cloud", data)
    data = np.ascontiguousarray(data, dtype="<f4")
    fields = [PointField(name=nm, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, nm in enumerate(names)]
    fields += [PointField(name=alias, offset=4 * list(names).index(target), datatype=PointField.FLOAT32, count=1)
               for alias, target in aliases]
    step = 4 * len(names)
    n = len(data)
    msg = PointCloud2(header=header(stamp_ns, frame_id), height=1, width=n, fields=fields, is_bigendian=False,
                      point_step=step, row_step=step * n, is_dense=True)
    msg.data = data.tobytes()
    return msg


def fluid_cloud(stamp_ns: int, frame_id: str, positions: np.ndarray, densities: np.ndarray,
                velocities: np.ndarray, decimation: int = 1) -> PointCloud2:
    """~/fluid/points: every ``decimation``-th particle with x, y, z [m], density [kg/m^3], speed [m/s]
    (float32, also readable as ``intensity``).

    One float32 array filled in place (speed = sqrt(v . v) in float32): at 100k particles this is
    about 5x faster than stacking float64 columns, and it runs once per published frame.
    """
    if decimation < 1:
        raise ValueError(f"decimation must be >= 1, got {decimation}")
    pos = np.asarray(positions)[::decimation]
    data = np.empty((len(pos), len(FLUID_FIELDS)), "<f4")
    data[:, :3] = pos
    data[:, 3] = np.asarray(densities)[::decimation]
    vel = np.asarray(velocities, np.float32)[::decimation]
    np.sqrt(np.einsum("ij,ij->i", vel, vel), out=data[:, 4])
    return cloud_from_array(stamp_ns, frame_id, FLUID_FIELDS, data, FLUID_ALIASES)


def rigid_cloud(stamp_ns: int, frame_id: str, centers: np.ndarray) -> PointCloud2:
    """~/rigid/points: the rigid bodies' sphere centres, x, y, z [m]."""
    return cloud_from_fields(stamp_ns, frame_id, [("x,y,z", np.asarray(centers).reshape(-1, 3))])


def cloud_to_numpy(msg: PointCloud2) -> dict[str, np.ndarray]:
    """Decode a PointCloud2 (any layout of scalar fields) into {field name: array of length width*height}."""
    n = msg.width * msg.height
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype({"names": [f.name for f in msg.fields],
                      "formats": [np.dtype(_DATATYPES[f.datatype]).newbyteorder(order) for f in msg.fields],
                      "offsets": [f.offset for f in msg.fields], "itemsize": msg.point_step})
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if msg.height > 1 and msg.row_step != msg.point_step * msg.width:
        raw = raw.reshape(msg.height, msg.row_step)[:, :msg.point_step * msg.width].reshape(-1)
    rec = raw[: n * msg.point_step].view(dtype)
    return {f.name: np.asarray(rec[f.name]).astype(_DATATYPES[f.datatype]) for f in msg.fields}


def cloud_xyz(msg: PointCloud2) -> np.ndarray:
    """Positions (n, 3) float32 of a cloud with x, y, z fields."""
    cols = cloud_to_numpy(msg)
    return np.stack([cols["x"], cols["y"], cols["z"]], axis=1) if cols else np.zeros((0, 3), np.float32)


# -- poses -----------------------------------------------------------------------------------------
def pose(position, quat_xyzw) -> Pose:
    p = [float(v) for v in position]
    q = [float(v) for v in quat_xyzw]
    return Pose(position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def pose_array(stamp_ns: int, frame_id: str, positions: np.ndarray, quats_xyzw: np.ndarray) -> PoseArray:
    """~/bodies/poses: one pose per body, in the order given (the node uses World.body_names())."""
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    quats_xyzw = np.asarray(quats_xyzw, np.float64).reshape(-1, 4)
    if len(positions) != len(quats_xyzw):
        raise ValueError("pose_array: positions and quaternions differ in length")
    check_finite("body poses", positions, quats_xyzw)
    return PoseArray(header=header(stamp_ns, frame_id),
                     poses=[pose(p, q) for p, q in zip(positions, quats_xyzw)])


def pose_array_to_numpy(msg: PoseArray) -> tuple[np.ndarray, np.ndarray]:
    """(positions (n, 3), quaternions (n, 4) xyzw), float64, exactly the message's values."""
    pos = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], np.float64).reshape(-1, 3)
    quat = np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w] for p in msg.poses],
                    np.float64).reshape(-1, 4)
    return pos, quat


# -- body markers ----------------------------------------------------------------------------------
DYNAMIC_COLOR = (0.95, 0.55, 0.15, 1.0)
STATIC_COLOR = (0.55, 0.55, 0.6, 1.0)


def split_body_name(name: str) -> tuple[str, int]:
    """A body name ``"ns/id"`` -> (ns, id); a name without an integer id -> (name, 0)."""
    ns, sep, tail = name.rpartition("/")
    if sep and tail.lstrip("-").isdigit():
        return ns, int(tail)
    return name, 0


def body_marker(stamp_ns: int, frame_id: str, spec, position, quat_xyzw) -> Marker:
    """One visualisation marker for a body (a BodySpec-like object: shape, size, mesh_path, static)."""
    ns, mid = split_body_name(spec.name)
    m = Marker(header=header(stamp_ns, frame_id), ns=ns, id=mid, action=Marker.ADD, pose=pose(position, quat_xyzw))
    size = [float(s) for s in spec.size]
    if spec.shape == "box":
        m.type, m.scale = Marker.CUBE, Vector3(x=size[0], y=size[1], z=size[2])
    elif spec.shape == "sphere":
        m.type, m.scale = Marker.SPHERE, Vector3(x=2 * size[0], y=2 * size[0], z=2 * size[0])
    elif spec.shape == "cylinder":
        m.type, m.scale = Marker.CYLINDER, Vector3(x=2 * size[0], y=2 * size[0], z=size[1])
    else:
        m.type, m.scale = Marker.MESH_RESOURCE, Vector3(x=size[0], y=size[1], z=size[2])
        path = str(spec.mesh_path)
        m.mesh_resource = path if "://" in path else "file://" + path
    c = STATIC_COLOR if spec.static else DYNAMIC_COLOR
    m.color = ColorRGBA(r=c[0], g=c[1], b=c[2], a=c[3])
    m.frame_locked = False
    return m


def body_markers(stamp_ns: int, frame_id: str, specs, positions, quats_xyzw) -> MarkerArray:
    """~/bodies/markers: a DELETEALL first (so removed bodies vanish), then one marker per body."""
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    quats_xyzw = np.asarray(quats_xyzw, np.float64).reshape(-1, 4)
    check_finite("body markers", positions, quats_xyzw)
    out = MarkerArray(markers=[Marker(header=header(stamp_ns, frame_id), action=Marker.DELETEALL)])
    for spec, p, q in zip(specs, positions, quats_xyzw):
        out.markers.append(body_marker(stamp_ns, frame_id, spec, p, q))
    return out


# -- diagnostics -----------------------------------------------------------------------------------
LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR,
          "stale": DiagnosticStatus.STALE}


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    return str(value)


def diagnostic_status(name: str, level: str, message: str, values: dict | None = None,
                      hardware_id: str = "") -> DiagnosticStatus:
    """A DiagnosticStatus with ``values`` as KeyValue strings (floats to 6 significant digits)."""
    return DiagnosticStatus(level=LEVELS[level], name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()])


def diagnostic_array(stamp_ns: int, statuses: Sequence[DiagnosticStatus], frame_id: str = "") -> DiagnosticArray:
    return DiagnosticArray(header=header(stamp_ns, frame_id), status=list(statuses))


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    """The KeyValue list of one status as a dict."""
    return {kv.key: kv.value for kv in status.values}
