"""The scene's probes on ROS topics: one topic per probe or gauge, ``~/probes/<name>``.

Pressure probes publish ``sensor_msgs/FluidPressure`` (``fluid_pressure``: the wall pressure in Pa
above ambient, i.e. gauge pressure; ``variance`` 0: not estimated), height gauges
``geometry_msgs/PointStamped`` (the free-surface point (x, y, z) of the gauge's vertical line in
the node's frame). Both are stamped with the frame's timeline stamp, published and recorded at
the poses rate (``publish.poses_rate``). See msg_docs/probes.md.
"""

from __future__ import annotations

from geometry_msgs.msg import Point, PointStamped
from sensor_msgs.msg import FluidPressure

from ..io import convert
from .recording import RELIABLE_10

PRESSURE_TYPE = "sensor_msgs/msg/FluidPressure"
HEIGHT_TYPE = "geometry_msgs/msg/PointStamped"
MSG_CLASSES = {PRESSURE_TYPE: FluidPressure, HEIGHT_TYPE: PointStamped}


def probe_key(name: str) -> str:
    return f"probe:{name}"


def probe_topics(world) -> dict[str, tuple[str, str, object]]:
    """{key: (relative topic, message type, QoS)} for every probe and gauge of the world's scene."""
    out = {probe_key(p.name): (f"probes/{p.name}", PRESSURE_TYPE, RELIABLE_10) for p in world.probes.probes}
    out.update({probe_key(g.name): (f"probes/{g.name}", HEIGHT_TYPE, RELIABLE_10) for g in world.probes.gauges})
    return out


def probe_messages(world, stamp_ns: int, frame_id: str) -> dict:
    """{key: message} of the current readings; NonFiniteError (nothing built) if one is not finite."""
    readings = world.probe_readings()
    convert.check_finite("probe readings", list(readings.values()))
    header = convert.header(stamp_ns, frame_id)
    out = {probe_key(p.name): FluidPressure(header=header, fluid_pressure=readings[p.name], variance=0.0)
           for p in world.probes.probes}
    out.update({probe_key(g.name): PointStamped(header=header, point=Point(x=g.x, y=g.y, z=readings[g.name]))
                for g in world.probes.gauges})
    return out
