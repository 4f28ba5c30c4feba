"""``tf2_msgs/msg/TFMessage`` with or without the tf2_msgs Python package.

An apt-installed ROS has tf2_msgs; the PyPI wheel set has none. Recordings always carry ``/tf``, so
this module serialises and parses a TFMessage itself, in the CDR that rmw_fastrtps writes
(XCDR1, little endian, encapsulation ``00 01 00 00``; alignment counted from the byte after
the encapsulation header; float64 on 8 bytes): a uint32 count, then per transform the Header
(int32 sec, uint32 nanosec, string frame_id), string child_frame_id, and the Transform's seven
float64 (translation x, y, z; rotation x, y, z, w). Strings are a uint32 length including the
terminating NUL, the bytes and the NUL.

:data:`TFMessage` is the generated class when ``tf2_msgs`` imports, else :class:`TFMessageData`, a
plain stand-in with the same ``transforms`` field (a list of geometry_msgs TransformStamped).
The schema text and type hash come from the installed ``tf2_msgs`` share folder or from the copy
bundled under ``io/interfaces/share`` (see :mod:`.msg_defs`).
"""

from __future__ import annotations

import struct

from geometry_msgs.msg import Quaternion, Transform, TransformStamped, Vector3
from std_msgs.msg import Header

TYPE_NAME = "tf2_msgs/msg/TFMessage"
_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, options 0


class TFMessageData:
    """A TFMessage without the generated class: ``transforms`` is a list of TransformStamped."""

    __slots__ = ("transforms",)
    TYPE_NAME = TYPE_NAME

    def __init__(self, transforms=None):
        self.transforms = list(transforms or [])

    def __eq__(self, other):
        return type(other) is type(self) and self.transforms == other.transforms

    def __repr__(self):
        return f"TFMessageData(transforms=[{len(self.transforms)} TransformStamped])"


try:  # an apt-installed ROS (or a tf2_msgs wheel): the real class
    from tf2_msgs.msg import TFMessage
    HAVE_TF2_MSGS = True
except ImportError:
    TFMessage = TFMessageData
    HAVE_TF2_MSGS = False


class _Writer:
    def __init__(self):
        self.buf = bytearray()

    def align(self, n: int) -> None:
        self.buf += b"\x00" * (-len(self.buf) % n)

    def pack(self, fmt: str, size: int, *values) -> None:
        self.align(size)
        self.buf += struct.pack("<" + fmt, *values)

    def string(self, text: str) -> None:
        raw = text.encode("utf-8")
        self.pack("I", 4, len(raw) + 1)
        self.buf += raw + b"\x00"


def serialize(msg) -> bytes:
    """CDR bytes of a TFMessage (the generated class or TFMessageData), as rclpy would write them."""
    w = _Writer()
    w.pack("I", 4, len(msg.transforms))
    for t in msg.transforms:
        w.pack("iI", 4, t.header.stamp.sec, t.header.stamp.nanosec)
        w.string(t.header.frame_id)
        w.string(t.child_frame_id)
        tr, rot = t.transform.translation, t.transform.rotation
        w.pack("7d", 8, tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w)
    return _ENCAPSULATION + bytes(w.buf)


class _Reader:
    def __init__(self, data: bytes):
        if len(data) < 4 or data[:2] != b"\x00\x01":
            raise ValueError("not little-endian CDR (encapsulation header)")
        self.body = memoryview(data)[4:]
        self.pos = 0

    def unpack(self, fmt: str, size: int):
        self.pos += -self.pos % size
        n = struct.calcsize("<" + fmt)
        if self.pos + n > len(self.body):
            raise ValueError("CDR data ends early")
        values = struct.unpack_from("<" + fmt, self.body, self.pos)
        self.pos += n
        return values

    def string(self) -> str:
        (n,) = self.unpack("I", 4)
        if n < 1 or self.pos + n > len(self.body):
            raise ValueError("bad CDR string length")
        raw = bytes(self.body[self.pos:self.pos + n - 1])
        self.pos += n
        return raw.decode("utf-8")


def deserialize(data: bytes) -> TFMessageData:
    """Parse CDR bytes of a TFMessage into a :class:`TFMessageData` (ValueError on bad bytes)."""
    r = _Reader(bytes(data))
    (count,) = r.unpack("I", 4)
    if count > len(r.body):  # each transform takes far more than one byte
        raise ValueError(f"CDR sequence length {count} exceeds the data")
    out = []
    for _ in range(count):
        sec, nanosec = r.unpack("iI", 4)
        frame_id = r.string()
        child = r.string()
        x, y, z, qx, qy, qz, qw = r.unpack("7d", 8)
        h = Header(frame_id=frame_id)
        h.stamp.sec, h.stamp.nanosec = sec, nanosec
        out.append(TransformStamped(header=h, child_frame_id=child, transform=Transform(
            translation=Vector3(x=x, y=y, z=z), rotation=Quaternion(x=qx, y=qy, z=qz, w=qw))))
    return TFMessageData(out)
