"""What a hetfluid recording holds, shared by the node, ``hetfluid-sim --mcap`` and the resimulator.

Topics: every output (``OUTPUT_TOPICS``, plus one ``probes/<name>`` per scene probe, see
:mod:`hetfluid_ros.ros.probes`) and every applied request on its input topic
(``REQUEST_TOPICS``; a ``~/reset`` call is recorded as std_msgs/Empty on the service name).
Log time = timeline stamp (see :mod:`hetfluid_ros.ros.runner`): a request's frame is
``log_time // frame_dt_ns``. Metadata record ``hetfluid``: scene (name or path, and the YAML text
of a scene file), device, every node parameter (JSON), frame_dt_ns, topic names, written and flushed
when the recording starts; record ``hetfluid.summary`` (written at close): frames, simulated time,
requests applied; record ``rosbag2`` (written at close, as rosbag2's MCAP storage does): the bag
metadata ``ros2 bag info`` reads (:mod:`hetfluid_ros.io.bag_metadata`). Chunks reach the OS at least every ``flush_interval_s``, so a killed node leaves a
file that ``hetfluid-replay --recover`` completes, short of at most that much.
"""

from __future__ import annotations

import json
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..io.mcap_log import McapRecorder

# request kinds (ros.runner uses the same names; defined here so that reading a recording's layout
# does not import the simulation, and with it Warp)
SPAWN, FLUID_ADD, RESET, SET_STATE = "spawn", "fluid_add", "reset", "set_state"

METADATA_NAME = "hetfluid"
SUMMARY_NAME = "hetfluid.summary"
FORMAT_VERSION = "1"
DEFAULT_FLUSH_INTERVAL_S = 1.0  # most recorded time a killed process may lose (McapRecorder.flush_interval_s)

RELIABLE_10 = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
CLOUD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)  # REP 2003: reliable, shallow; any subscriber matches
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)  # tf2_ros' DynamicBroadcasterQoS
PER_BODY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)  # one message per body per frame
REQUEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

# key: (relative name, message type, default QoS)
OUTPUT_TOPICS = {
    "cloud": ("fluid/points", "sensor_msgs/msg/PointCloud2", CLOUD_QOS),
    "rigid": ("rigid/points", "sensor_msgs/msg/PointCloud2", CLOUD_QOS),
    "poses": ("bodies/poses", "geometry_msgs/msg/PoseArray", RELIABLE_10),
    "markers": ("bodies/markers", "visualization_msgs/msg/MarkerArray", RELIABLE_10),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage", TF_QOS),
    "odometry": ("bodies/odometry", "nav_msgs/msg/Odometry", PER_BODY_QOS),
    "wrenches": ("bodies/wrenches", "geometry_msgs/msg/WrenchStamped", PER_BODY_QOS),
    "status": ("status", "diagnostic_msgs/msg/DiagnosticArray", STATUS_QOS),
    "clock": ("/clock", "rosgraph_msgs/msg/Clock", RELIABLE_10),
}
REQUEST_TOPICS = {
    SPAWN: ("spawn", "visualization_msgs/msg/MarkerArray", REQUEST_QOS),
    FLUID_ADD: ("fluid/add", "visualization_msgs/msg/Marker", REQUEST_QOS),
    RESET: ("reset", "std_msgs/msg/Empty", REQUEST_QOS),
    # nav_msgs/Odometry: child_frame_id = body name, pose + twist (also the topic the node subscribes)
    SET_STATE: ("bodies/set_state", "nav_msgs/msg/Odometry", REQUEST_QOS),
}


def topic_name(relative: str, node_fqn: str = "/hetfluid") -> str:
    """``fluid/points`` -> ``/hetfluid/fluid/points``; absolute names stay."""
    return relative if relative.startswith("/") else node_fqn.rstrip("/") + "/" + relative


def default_topics(node_fqn: str = "/hetfluid") -> dict[str, str]:
    """Fully qualified names of every recorded topic, by key (outputs and request kinds)."""
    return {k: topic_name(v[0], node_fqn) for k, v in {**OUTPUT_TOPICS, **REQUEST_TOPICS}.items()}


def scene_yaml_text(scene_arg: str) -> str:
    """The YAML text of a scene file (empty for a built-in scene)."""
    p = Path(scene_arg)
    return p.read_text() if p.is_file() else ""


class SessionRecorder:
    """An McapRecorder with the hetfluid topics registered and the run's metadata written."""

    def __init__(self, path: str, topics: dict[str, str], metadata: dict, qos: dict | None = None,
                 outputs=tuple(OUTPUT_TOPICS), requests=tuple(REQUEST_TOPICS),
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S, extra_topics: dict | None = None):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.recorder = McapRecorder(path, flush_interval_s=flush_interval_s, bag_metadata=True)
        self.path = path
        self.topics = dict(topics)
        self.requests_recorded = 0
        self._keys = set()
        for key in (*outputs, *requests):
            rel, type_name, default_qos = {**OUTPUT_TOPICS, **REQUEST_TOPICS}[key]
            self.recorder.add_topic(self.topics[key], type_name, (qos or {}).get(key, default_qos))
            self._keys.add(key)
        for key, (rel, type_name, default_qos) in (extra_topics or {}).items():  # the scene's probes
            self.recorder.add_topic(self.topics[key], type_name, (qos or {}).get(key, default_qos))
            self._keys.add(key)
        meta = {k: v if isinstance(v, str) else json.dumps(v) for k, v in metadata.items()}
        meta.setdefault("format_version", FORMAT_VERSION)
        meta["topics"] = json.dumps(self.topics)
        self.recorder.add_metadata(METADATA_NAME, meta)
        self._closed = False

    def output(self, key: str, msg, stamp_ns: int) -> None:
        """Record one output message, or each of a list (odometry, wrenches: one per body)."""
        if key in self._keys:
            for m in msg if isinstance(msg, list) else (msg,):
                self.recorder.write(self.topics[key], m, stamp_ns)

    def request(self, kind: str, msg, stamp_ns: int) -> None:
        self.recorder.write(self.topics[kind], msg, stamp_ns)
        self.requests_recorded += 1

    def close(self, summary: dict | None = None) -> None:
        """Write the summary record and finish the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            if summary is not None:
                self.recorder.add_metadata(SUMMARY_NAME, {k: str(v) for k, v in summary.items()})
        finally:
            self.recorder.close()


class OfflineRecording:
    """Records an offline run (``hetfluid-sim --mcap``) in the node's layout, so that replay, render and
    resimulation treat it like a node recording (no requests; outputs at the node's default rates)."""

    def __init__(self, path: str, scene_arg: str, scene, device: str, world, overrides: dict):
        from . import parameters as P
        from .runner import OutputSettings, SimRunner

        self.runner = SimRunner(world, "world")
        self.settings = OutputSettings()
        params = {d.name: d.default for d in P.NODE_PARAMS}
        params.update({d.name: d.default for d in P.solver_defs(scene.config)})
        params.update({"scene": scene_arg, "device": str(device), "real_time_factor": 0.0, "mcap.path": str(path),
                       "max_spheres_per_body": getattr(world, "max_spheres_per_body", None),
                       "publish.cloud_rate": self.settings.cloud_rate, "publish.poses_rate": self.settings.poses_rate})
        budget = world.budget  # hetfluid-sim's --max-particles etc., as the node's budget.* parameters
        params.update({"budget.max_particles": budget.max_particles, "budget.max_bodies": budget.max_bodies,
                       "budget.memory_headroom_mib": budget.memory_headroom_mib})
        from .probes import probe_topics

        extra = probe_topics(world)
        topics = {**default_topics(), **{k: topic_name(v[0]) for k, v in extra.items()}}
        self.recorder = SessionRecorder(path, topics, {
            "scene": scene_arg, "scene_source": scene.source, "scene_yaml": scene_yaml_text(scene_arg),
            "device": str(device), "frame_id": "world", "frame_dt_ns": str(self.runner.frame_dt_ns),
            "parameters": {k: P.jsonable(v) for k, v in params.items()},
            "solver_overrides": {k: P.jsonable(v) for k, v in overrides.items()},
            "bodies_available": self.runner.bodies, "node": "hetfluid-sim"},
            outputs=("cloud", "rigid", "poses", "markers", "tf", "odometry", "wrenches", "status"), requests=(),
            extra_topics=extra)
        self._record(["poses", "markers", "tf", "odometry", "wrenches", "cloud"])

    def _record(self, keys) -> None:
        from .runner import build_outputs

        for key, msg in build_outputs(self.runner, keys, self.settings).items():
            for k, m in (msg.items() if key == "probes" else [(key, msg)]):
                self.recorder.output(k, m, self.runner.stamp_ns)

    def after_frame(self, stats) -> None:
        """Record the outputs due after the frame World.step_frame() just finished."""
        from .runner import due_outputs

        self.runner.frame_index += 1
        self.runner.last_stats = stats
        self._record(due_outputs(self.settings, self.runner.frame_index, self.runner.frame_dt))

    def close(self) -> None:
        self.recorder.close({"frames": self.runner.frame_index, "sim_time_s": self.runner.sim_time,
                             "requests_recorded": 0, "error": ""})
