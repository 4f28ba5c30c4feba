"""The ROS simulation_interfaces services (ros-simulation, Jazzy release 1.5.1) on the hetfluid node.

Every call that changes the world becomes one of the node's queued requests, applied at a frame
boundary and recorded like the topic it stands for, so recordings and bit-exact resimulation
work the same: SpawnEntity and DeleteEntity are a ``~/spawn`` marker, SetEntityState is a
``~/bodies/set_state`` odometry message, ResetSimulation and SetSimulationState STOPPED are a
``~/reset``. Queries run on the simulation thread between frames (the world is never read while it
steps). StepSimulation and the SimulateSteps action step whole frames while paused.
Names, formats and result codes: msg_docs/simulation_interfaces.md.

The package is optional: the node serves everything else without it (``make`` builds it from the
vendored interface files in ``interfaces/``; a system ROS has ``ros-jazzy-simulation-interfaces``).
"""

from __future__ import annotations

import re

import numpy as np
import yaml
from geometry_msgs.msg import Twist, Vector3
from nav_msgs.msg import Odometry
from std_msgs.msg import Empty
from visualization_msgs.msg import Marker, MarkerArray

from ..io import convert
from ..sim.rigid.bodies import quat_to_matrix_np
from .marker_parsing import BODY_KEYS, RequestError, parse_pose, parse_spawn_marker, resolve_mesh_uri
from .recording import RESET, SET_STATE, SPAWN

try:  # generated code: a system ROS install, or `make` (interfaces/build_simulation_interfaces.sh)
    from simulation_interfaces import action as si_action
    from simulation_interfaces import msg as si_msg
    from simulation_interfaces import srv as si_srv
except ImportError as _exc:  # pragma: no cover - depends on the installation
    si_action = si_msg = si_srv = None
    IMPORT_ERROR = str(_exc)
else:
    IMPORT_ERROR = ""

MESH_FORMATS = ("obj", "stl", "ply", "off", "glb", "gltf")
"""Mesh files a SpawnEntity ``uri`` may name (read with trimesh)."""
BODY_FORMAT = "hetfluid_body"
"""The simulator-native ``resource_string`` format: a YAML mapping (see msg_docs)."""
SHAPE_TYPES = {"box": Marker.CUBE, "sphere": Marker.SPHERE, "cylinder": Marker.CYLINDER, "mesh": Marker.MESH_RESOURCE}
SERVICE_NAMES = {
    "spawn_entity": "SpawnEntity", "delete_entity": "DeleteEntity", "get_entities": "GetEntities",
    "get_entity_state": "GetEntityState", "get_entities_states": "GetEntitiesStates",
    "set_entity_state": "SetEntityState", "reset_simulation": "ResetSimulation",
    "step_simulation": "StepSimulation", "get_simulation_state": "GetSimulationState",
    "set_simulation_state": "SetSimulationState", "get_simulator_features": "GetSimulatorFeatures",
}
"""``~/<name>`` -> simulation_interfaces/srv type; the action is ``~/simulate_steps`` (SimulateSteps)."""


class Refused(Exception):
    """A call that cannot be done: ``code`` (a Result or service result code) and the reason."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


def serve_simulation_interfaces(node):
    """Create the services on ``node`` (a HetfluidNode); None (logged) without simulation_interfaces."""
    if si_srv is None:
        node.get_logger().info(f"simulation_interfaces not importable ({IMPORT_ERROR}): its services are not "
                               "served (apt install ros-jazzy-simulation-interfaces, or `make` in the repository)")
        return None
    return SimulationServices(node)


# -- request translation (pure functions) ------------------------------------------------------------
def spawn_name(request, taken) -> str:
    """The body name a SpawnEntity request gets (``ns/id``), given the names ``taken``; Refused if none."""
    base = request.name.strip("/")
    if request.entity_namespace.strip("/"):
        base = request.entity_namespace.strip("/") + "/" + base if base else request.entity_namespace.strip("/")
    if not base:
        if not request.allow_renaming:
            raise Refused(si_srv.SpawnEntity.Response.NAME_INVALID, "name is empty and allow_renaming is false")
        base = "entity"
    if any(c.isspace() for c in base):
        raise Refused(si_srv.SpawnEntity.Response.NAME_INVALID, f"name {base!r} contains white space")
    ns, mid = convert.split_body_name(base)
    name = f"{ns}/{mid}"
    if name not in taken:
        return name
    if not request.allow_renaming:
        raise Refused(si_srv.SpawnEntity.Response.NAME_NOT_UNIQUE, f"an entity named {name!r} exists "
                      "(set allow_renaming to get a free name)")
    while f"{ns}/{mid}" in taken:
        mid += 1
    return f"{ns}/{mid}"


def spawn_marker(request, name: str, frame_id: str) -> Marker:
    """The ``~/spawn`` ADD marker for a SpawnEntity request; Refused with the matching code if bad."""
    codes = si_srv.SpawnEntity.Response
    frame = request.initial_pose.header.frame_id.lstrip("/")
    if frame not in ("", frame_id.lstrip("/")):
        raise Refused(codes.INVALID_POSE, f"initial_pose.header.frame_id {frame!r} is not the world frame {frame_id!r}")
    try:
        parse_pose(request.initial_pose.pose)
    except RequestError as exc:
        raise Refused(codes.INVALID_POSE, f"initial_pose: {exc}") from None
    ns, mid = convert.split_body_name(name)
    m = Marker(ns=ns, id=mid, action=Marker.ADD, pose=request.initial_pose.pose)
    m.header.frame_id = frame_id
    if request.uri:
        suffix = request.uri.rsplit(".", 1)[-1].lower() if "." in request.uri else ""
        if suffix not in MESH_FORMATS:
            raise Refused(codes.UNSUPPORTED_FORMAT, f"uri {request.uri!r}: a mesh file ({', '.join(MESH_FORMATS)}) "
                          f"is expected; other bodies go in resource_string ({BODY_FORMAT} YAML)")
        m.type, m.mesh_resource, m.scale = Marker.MESH_RESOURCE, request.uri, Vector3(x=1.0, y=1.0, z=1.0)
    elif request.resource_string.strip():
        _fill_from_body_yaml(m, request.resource_string)
    else:
        raise Refused(codes.NO_RESOURCE, "both uri and resource_string are empty")
    if m.type == Marker.MESH_RESOURCE:
        try:
            resolve_mesh_uri(m.mesh_resource)
        except RequestError as exc:
            raise Refused(codes.MISSING_ASSETS, str(exc)) from None
    try:
        parse_spawn_marker(m, frame_id)  # everything else the topic would refuse (sizes, properties)
    except RequestError as exc:
        raise Refused(codes.RESOURCE_PARSE_ERROR, str(exc)) from None
    return m


def _fill_from_body_yaml(m: Marker, text: str) -> None:
    """``{shape: box, scale: [0.08, 0.08, 0.08], density: 400}`` -> the marker's type, scale, mesh, text."""
    codes = si_srv.SpawnEntity.Response
    try:
        spec = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise Refused(codes.RESOURCE_PARSE_ERROR, f"resource_string is not YAML: {exc}") from None
    if not isinstance(spec, dict):
        raise Refused(codes.RESOURCE_PARSE_ERROR, "resource_string: expected a YAML mapping such as "
                      "'{shape: box, scale: [0.1, 0.1, 0.1], density: 400}'")
    unknown = sorted(set(spec) - {"shape", "scale", "mesh"} - set(BODY_KEYS))
    if unknown:
        raise Refused(codes.RESOURCE_PARSE_ERROR, f"resource_string: unknown keys {unknown} "
                      f"(keys: shape, scale, mesh, {', '.join(BODY_KEYS)})")
    shape = spec.get("shape")
    if shape not in SHAPE_TYPES:
        raise Refused(codes.RESOURCE_PARSE_ERROR, f"resource_string: shape must be one of {', '.join(SHAPE_TYPES)}, "
                      f"got {shape!r}")
    scale = spec.get("scale", 1.0 if shape == "mesh" else None)
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        scale = [scale] * 3
    if not (isinstance(scale, list) and len(scale) == 3 and
            all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in scale)):
        raise Refused(codes.RESOURCE_PARSE_ERROR, f"resource_string: scale must be a number or 3 numbers "
                      f"(as a visualization_msgs/Marker's scale), got {scale!r}")
    m.type = SHAPE_TYPES[shape]
    m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
    if shape == "mesh":
        m.mesh_resource = str(spec.get("mesh", ""))
    elif "mesh" in spec:
        raise Refused(codes.RESOURCE_PARSE_ERROR, "resource_string: 'mesh' is for shape: mesh only")
    m.text = " ".join(f"{k}={str(spec[k]).lower() if isinstance(spec[k], bool) else spec[k]}"
                      for k in BODY_KEYS if k in spec)


def state_odometry(entity: str, state, frame_id: str) -> Odometry:
    """SetEntityState's (entity, EntityState) as the ``~/bodies/set_state`` message: the twist turns
    from the world frame (EntityState) into the body frame (Odometry, REP 105)."""
    frame = state.header.frame_id.lstrip("/")
    if frame not in ("", frame_id.lstrip("/")):
        raise Refused(si_srv.SetEntityState.Response.INVALID_POSE,
                      f"state.header.frame_id {frame!r} is not the world frame {frame_id!r}")
    try:
        _, quat = parse_pose(state.pose)
    except RequestError as exc:
        raise Refused(si_srv.SetEntityState.Response.INVALID_POSE, str(exc)) from None
    to_body = quat_to_matrix_np(quat[None])[0].T
    lin, ang = state.twist.linear, state.twist.angular
    odom = Odometry(child_frame_id=entity)
    odom.header.frame_id = frame_id
    odom.pose.pose = state.pose
    odom.twist.twist.linear = _vector(to_body @ np.array([lin.x, lin.y, lin.z]))
    odom.twist.twist.angular = _vector(to_body @ np.array([ang.x, ang.y, ang.z]))
    return odom


def _vector(v) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def filter_names(names, filters) -> list[str]:
    """The names that EntityFilters keep (name regex only); Refused for unsupported filters."""
    r = si_msg.Result
    if filters.categories:
        raise Refused(r.RESULT_FEATURE_UNSUPPORTED, "entity categories are not supported")
    if filters.tags.tags:
        raise Refused(r.RESULT_FEATURE_UNSUPPORTED, "entity tags are not supported")
    if filters.bounds.type != si_msg.Bounds.TYPE_EMPTY or filters.bounds.points:
        raise Refused(r.RESULT_FEATURE_UNSUPPORTED, "bounds filters are not supported")
    if not filters.filter:
        return list(names)
    try:
        pattern = re.compile(filters.filter)
    except re.error as exc:
        raise Refused(r.RESULT_OPERATION_FAILED, f"filter {filters.filter!r} is not a regular expression: {exc}") \
            from None
    return [n for n in names if pattern.search(n)]


FEATURES = ("SPAWNING", "DELETING", "SPAWNING_RESOURCE_STRING", "ENTITY_STATE_GETTING", "ENTITY_STATE_SETTING",
            "SIMULATION_RESET", "SIMULATION_RESET_STATE", "SIMULATION_RESET_SPAWNED", "SIMULATION_STATE_GETTING",
            "SIMULATION_STATE_SETTING", "SIMULATION_STATE_PAUSE", "STEP_SIMULATION_SINGLE",
            "STEP_SIMULATION_MULTIPLE", "STEP_SIMULATION_ACTION")
"""SimulatorFeatures served (not: simulated-time reset, tags, categories, bounds, named poses, worlds)."""
RESET_SCOPES = (0, 6, 255)
"""ResetSimulation scopes served: DEFAULT, STATE | SPAWNED, ALL (the timeline is never rewound)."""


# -- the services -----------------------------------------------------------------------------------
class SimulationServices:
    """The services and the SimulateSteps action on a HetfluidNode (names: :data:`SERVICE_NAMES`)."""

    def __init__(self, node):
        from rclpy.action import ActionServer, CancelResponse

        self.node = node
        self.stopped_at = None  # frame at which SetSimulationState STOPPED reset and paused the world
        self.services = {}
        for name, type_name in SERVICE_NAMES.items():
            self.services[name] = node.create_service(getattr(si_srv, type_name), "~/" + name,
                                                      self._guard(getattr(self, "_" + name)))
        # the executor is blocked while the steps run, so a cancel request could not be seen in time
        self.action = ActionServer(node, si_action.SimulateSteps, "~/simulate_steps", self._simulate_steps,
                                   cancel_callback=lambda _goal: CancelResponse.REJECT)

    @staticmethod
    def _guard(callback):
        """Refused -> the response's result code; a timeout -> OPERATION_FAILED; never raises."""
        def call(request, response):
            result = getattr(response, "result", None)  # GetSimulatorFeatures has none
            try:
                callback(request, response)
                if result is not None and not result.result:
                    result.result = si_msg.Result.RESULT_OK
            except Refused as exc:
                result.result, result.error_message = exc.code, str(exc)
            except TimeoutError as exc:
                result.result, result.error_message = si_msg.Result.RESULT_OPERATION_FAILED, str(exc)
            return response
        return call

    # -- entities ---------------------------------------------------------------------------------
    def _names(self) -> list[str]:
        w = self.node.runner
        return self.node.call_on_sim_thread(lambda: w.world.body_names() if w.bodies else [])

    def _apply(self, kind, msg, not_found=None):
        """Apply one queued request; Refused(OPERATION_FAILED or ``not_found``) with its reason if rejected."""
        [r] = self.node.apply_request(kind, msg)
        if not r.accepted:
            code = not_found if not_found is not None and r.reason.startswith("no body named") \
                else si_msg.Result.RESULT_OPERATION_FAILED
            raise Refused(code, r.reason)
        return r

    def _spawn_entity(self, request, response):
        name = spawn_name(request, set(self._names()))
        marker = spawn_marker(request, name, self.node.frame_id)
        r = self._apply(SPAWN, MarkerArray(markers=[marker]))
        response.entity_name = name
        response.result.error_message = r.reason

    def _delete_entity(self, request, response):
        ns, mid = convert.split_body_name(request.entity)
        self._apply(SPAWN, MarkerArray(markers=[Marker(ns=ns, id=mid, action=Marker.DELETE)]),
                    si_msg.Result.RESULT_NOT_FOUND)

    def _get_entities(self, request, response):
        response.entities = filter_names(self._names(), request.filters)

    def _states(self, wanted=None):
        """(names, EntityStates) of every body, or of ``wanted``, read between frames."""
        runner = self.node.runner

        def read():
            w = runner.world
            if not runner.bodies:
                return [], [], [], [], [], runner.stamp_ns
            names, pos, quat = w.body_poses()
            lin, ang = w.body_velocities()  # lin: of the centre of mass
            lin = lin + np.cross(ang, pos - w.body_centers_of_mass()) if len(names) else lin  # of the origin
            return names, pos, quat, lin, ang, runner.stamp_ns
        names, pos, quat, lin, ang, stamp = self.node.call_on_sim_thread(read)
        out = []
        for k, name in enumerate(names):
            if wanted is None or name in wanted:
                convert.check_finite("body state", pos[k], quat[k], lin[k], ang[k])
                state = si_msg.EntityState(header=convert.header(stamp, self.node.frame_id),
                                           pose=convert.pose(pos[k], quat[k]))
                state.twist = Twist(linear=_vector(lin[k]), angular=_vector(ang[k]))
                out.append((name, state))
        return out

    def _get_entity_state(self, request, response):
        found = self._states({request.entity})
        if not found:
            raise Refused(si_msg.Result.RESULT_NOT_FOUND, f"no entity named {request.entity!r}")
        response.state = found[0][1]

    def _get_entities_states(self, request, response):
        keep = set(filter_names(self._names(), request.filters))
        found = self._states(keep)
        response.entities = [n for n, _ in found]
        response.states = [s for _, s in found]

    def _set_entity_state(self, request, response):
        odom = state_odometry(request.entity, request.state, self.node.frame_id)
        self._apply(SET_STATE, odom, si_msg.Result.RESULT_NOT_FOUND)

    # -- simulation state -------------------------------------------------------------------------
    def _reset_simulation(self, request, response):
        if request.scope not in RESET_SCOPES:
            raise Refused(si_msg.Result.RESULT_FEATURE_UNSUPPORTED, f"scope {request.scope}: only DEFAULT, ALL and "
                          "STATE|SPAWNED are served (the state and the spawned bodies are reset together)")
        r = self._apply(RESET, Empty())
        response.result.error_message = f"{r.reason}; simulated time goes on (stamps stay monotonic)"

    def _step_simulation(self, request, response):
        if request.steps < 1:
            raise Refused(si_msg.Result.RESULT_OPERATION_FAILED, f"steps must be at least 1, got {request.steps}")
        ok, message = self.node.step_frames(request.steps)
        if not ok:
            raise Refused(si_msg.Result.RESULT_OPERATION_FAILED, message)
        response.result.error_message = message

    def _simulate_steps(self, goal_handle):
        steps = goal_handle.request.steps
        result = si_action.SimulateSteps.Result()

        def feedback(taken, count):
            goal_handle.publish_feedback(si_action.SimulateSteps.Feedback(completed_steps=taken,
                                                                          remaining_steps=count - taken))
        ok, message = (False, f"steps must be at least 1, got {steps}") if steps < 1 \
            else self.node.step_frames(steps, feedback)
        result.result.result = si_msg.Result.RESULT_OK if ok else si_msg.Result.RESULT_OPERATION_FAILED
        result.result.error_message = message
        goal_handle.succeed() if ok else goal_handle.abort()
        return result

    def state(self) -> int:
        s = si_msg.SimulationState
        if not self.node.paused:
            return s.STATE_PLAYING
        return s.STATE_STOPPED if self.stopped_at == self.node.runner.frame_index else s.STATE_PAUSED

    def _get_simulation_state(self, request, response):
        response.state.state = self.state()

    def _set_simulation_state(self, request, response):
        s, codes = si_msg.SimulationState, si_srv.SetSimulationState.Response
        target, now = request.state.state, self.state()
        if target == now:
            raise Refused(codes.ALREADY_IN_TARGET_STATE, f"already in state {target}")
        if target == s.STATE_PLAYING:
            self.node.set_paused(False)
        elif target == s.STATE_PAUSED:
            self.node.set_paused(True)
            self.stopped_at = None
        elif target == s.STATE_STOPPED:
            self.node.set_paused(True)
            self._apply(RESET, Empty())
            self.stopped_at = self.node.runner.frame_index
        elif target == s.STATE_QUITTING:
            self.node.set_paused(True)
            self.node.finished.set()  # main() then closes the recording and exits 0
        else:
            raise Refused(codes.INCORRECT_TRANSITION, f"state {target}: worlds cannot be loaded or unloaded")

    def _get_simulator_features(self, request, response):
        f = si_msg.SimulatorFeatures
        response.features.features = [getattr(f, name) for name in FEATURES]
        response.features.spawn_formats = list(MESH_FORMATS) + [BODY_FORMAT]
        response.features.custom_info = ("hetfluid_ros SPH fluid + rigid bodies; one step = one output frame; "
                                         "see msg_docs/simulation_interfaces.md")
