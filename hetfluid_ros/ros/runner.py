"""The simulation session behind the node: a World, requests applied at frame boundaries, outputs.

No rclpy Node here. The node drives a :class:`SimRunner` from its simulation thread; the
resimulator (``hetfluid-replay --resimulate``) drives one from a recording. Both apply the same
request messages through :meth:`SimRunner.apply` at the same frame index and build their outputs
with :func:`due_outputs` + :func:`build_outputs`, which is what makes a resimulation
reproduce a live run bit for bit on one device.

Timeline: ``frame_index`` counts the frames stepped since start and never goes back (``~/reset``
restores the scene but not the timeline), so stamps, /clock and recordings are monotonic.
Outputs of frame n carry stamp ``n * frame_dt_ns``; the j-th request applied at the boundary
before frame n+1 is recorded at ``n * frame_dt_ns + 1 + j``, so ``frame = log_time // frame_dt_ns``.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field

import numpy as np
from nav_msgs.msg import Odometry
from visualization_msgs.msg import Marker, MarkerArray

from ..io import convert
from ..io.tf_message import TFMessage
from ..sim.budget import Budget
from ..sim.rigid.bodies import quat_to_matrix_np
from ..sim.scenes import Scene, containment
from ..sim.world import FrameStats, World
from . import frames
from .cloud_publisher import CloudSnapshot
from .probes import probe_messages
from .marker_parsing import ACTION_NAMES, RequestError, marker_name, parse_entity_state, parse_fluid_marker, \
    parse_spawn_marker
from .recording import FLUID_ADD, RESET, SET_STATE, SPAWN

COMMAND_KINDS = (SPAWN, FLUID_ADD, RESET, SET_STATE)
"""Request kinds; their topics are ``~/spawn`` (MarkerArray), ``~/fluid/add`` (Marker), ``~/reset`` (the
service; recorded as std_msgs/Empty on the service's name), ``~/bodies/set_state`` (nav_msgs/Odometry;
also what the simulation_interfaces SetEntityState service is recorded as)."""


def bodies_supported(world: World) -> bool:
    """Whether this build's World has rigid bodies (the rigid-body API)."""
    return all(hasattr(world, a) for a in ("add_body", "remove_body", "clear_bodies", "body_names", "body_specs",
                                           "body_poses"))


@dataclass
class RequestResult:
    """The outcome of one request (one marker, one fluid box, one reset)."""

    kind: str  # spawn | fluid_add | reset | set_state
    action: str  # ADD, DELETE, DELETEALL, RESET, SET
    target: str  # body name, 'fluid', 'world'
    accepted: bool
    reason: str  # what happened, or why it was refused
    frame: int  # frame_index at the boundary where it was applied (it affects frame + 1 onwards)
    sim_time: float  # timeline time of that boundary [s]
    warning: str = ""  # an accepted request that may not do what was meant (level WARN)

    def status(self):
        name = f"hetfluid: request {self.kind} {self.action} {self.target}"
        msg = ("accepted: " if self.accepted else "rejected: ") + self.reason
        level = "error" if not self.accepted else "warn" if self.warning else "ok"
        values = {"request": self.kind, "action": self.action, "target": self.target,
                  "accepted": self.accepted, "reason": self.reason, "frame": self.frame, "sim_time": self.sim_time}
        if self.warning:
            msg += f"; warning: {self.warning}"
            values["warning"] = self.warning
        return convert.diagnostic_status(name, level, msg, values)


def build_world(scene: Scene, device: str, max_spheres_per_body: int | None = None,
                budget: Budget | None = None) -> World:
    """The World for a scene (the broad-phase mode is a solver setting of the scene's config).

    ``budget``: the limits its requests are checked against; None = the scene's (``scene.budget``).
    """
    model = scene.finalize(device)
    kwargs = {"budget": budget or scene.budget}
    if max_spheres_per_body is not None and "max_spheres_per_body" in inspect.signature(World).parameters:
        kwargs["max_spheres_per_body"] = int(max_spheres_per_body)
    return World(model, **kwargs)


class SimRunner:
    """A World plus the request semantics of the node; everything here runs on one thread."""

    def __init__(self, world: World, frame_id: str = "world", body_frame_prefix: str = ""):
        self.world = world
        self.frame_id = frame_id
        self.body_frame_prefix = body_frame_prefix  # see ros.frames: child frame = prefix + body name
        self.frame_dt = float(world.model.config.frame_dt)
        self.frame_dt_ns = int(round(self.frame_dt * convert.NS_PER_S))
        self.frame_index = 0
        self.bodies = bodies_supported(world)
        self.last_stats: FrameStats | None = None
        self._requests_here = 0  # requests applied at the current boundary

    # -- time -------------------------------------------------------------------------------------
    @property
    def stamp_ns(self) -> int:
        """Timeline stamp of the current state (end of frame ``frame_index``) [ns]."""
        return self.frame_index * self.frame_dt_ns

    @property
    def sim_time(self) -> float:
        return self.frame_index * self.frame_dt

    def request_stamp_ns(self, j: int) -> int:
        """Log time of the j-th request applied at the current boundary (see the module docstring)."""
        return self.stamp_ns + 1 + j

    def next_request_stamp_ns(self) -> int:
        """Log time for the next request applied at this boundary: distinct and increasing, also when
        requests arrive in several batches at one boundary (while paused, or after a divergence)."""
        stamp = self.request_stamp_ns(self._requests_here)
        self._requests_here += 1
        return stamp

    def frame_of_log_time(self, log_time_ns: int) -> int:
        return int(log_time_ns) // self.frame_dt_ns

    # -- requests ---------------------------------------------------------------------------------
    def apply(self, kind: str, msg) -> list[RequestResult]:
        """Apply one request message now (between frames); never raises.

        Bad input is rejected with its reason; so is an unexpected failure while applying (e.g. a
        MemoryError past the budget's estimate), reported as "failed: <type>: <message>", so one
        request can never stop the simulation.
        """
        if kind == SPAWN:
            if not isinstance(msg, MarkerArray):
                return [self._result(SPAWN, "?", "?", False, f"expected a MarkerArray, got {type(msg).__name__}")]
            return [self._guarded(SPAWN, m, self._apply_spawn) for m in msg.markers]
        if kind == FLUID_ADD:
            return [self._guarded(FLUID_ADD, msg, self._apply_fluid)]
        if kind == RESET:
            return [self._guarded(RESET, msg, self._apply_reset)]
        if kind == SET_STATE:
            return [self._guarded(SET_STATE, msg, self._apply_set_state)]
        return [self._result(str(kind), "?", "?", False, f"unknown request kind {kind!r}")]

    def _guarded(self, kind, msg, apply) -> RequestResult:
        try:
            return apply(msg)
        except Exception as exc:  # the request fails, the simulation goes on
            action = ACTION_NAMES.get(getattr(msg, "action", None),
                                      {RESET: "RESET", SET_STATE: "SET"}.get(kind, "?"))
            target = "world" if kind == RESET else "fluid" if kind == FLUID_ADD else \
                marker_name(msg) if isinstance(msg, Marker) else getattr(msg, "child_frame_id", "?")
            return self._result(kind, action, target, False, f"failed: {type(exc).__name__}: {exc}")

    def _result(self, kind, action, target, ok, reason, warning="") -> RequestResult:
        return RequestResult(kind, action, target, ok, reason, self.frame_index, self.sim_time, warning)

    def _apply_reset(self, _msg) -> RequestResult:
        self.world.reset()  # World.reset() owns what a reset means for bodies
        return self._result(RESET, "RESET", "world", True, f"scene restored ({self.world.state.count} fluid particles)")

    def _apply_set_state(self, odom) -> RequestResult:
        if not isinstance(odom, Odometry):
            return self._result(SET_STATE, "SET", "?", False, f"expected an Odometry, got {type(odom).__name__}")
        name = odom.child_frame_id
        try:
            req = parse_entity_state(odom, self.frame_id)
        except RequestError as exc:
            return self._result(SET_STATE, "SET", name, False, str(exc))
        if not self.bodies:
            return self._result(SET_STATE, "SET", name, False, "rigid bodies are not available in this build")
        r = quat_to_matrix_np(np.array([req.orientation]))[0]  # twist: body frame (REP 105) -> world
        v, w = r @ np.array(req.linear_velocity), r @ np.array(req.angular_velocity)
        try:
            self.world.set_body_state(req.name, req.position, req.orientation, v, w)
        except ValueError as exc:
            return self._result(SET_STATE, "SET", name, False, str(exc))
        p = req.position
        return self._result(SET_STATE, "SET", name, True, f"moved to ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m, "
                            f"velocity ({v[0]:.4g}, {v[1]:.4g}, {v[2]:.4g}) m/s (world frame)")

    def _apply_spawn(self, marker: Marker) -> RequestResult:
        action = ACTION_NAMES.get(marker.action, str(marker.action))
        name = marker_name(marker)
        try:
            req = parse_spawn_marker(marker, self.frame_id)
        except RequestError as exc:
            return self._result(SPAWN, action, name, False, str(exc))
        if not self.bodies:
            return self._result(SPAWN, action, name, False, "rigid bodies are not available in this build (fluid only)")
        w = self.world
        if req.action == "delete_all":
            removed = w.clear_bodies()
            return self._result(SPAWN, action, "*", True, f"removed {removed} dynamic bodies")
        if req.action == "delete":
            if w.remove_body(req.name):
                return self._result(SPAWN, action, name, True, "removed")
            if marker.id == 0 and w.remove_body(marker.ns):  # a scene body's plain name, e.g. 'ball'
                return self._result(SPAWN, action, marker.ns, True, "removed")
            return self._result(SPAWN, action, name, False, f"no body named {name!r}")
        replaced = req.name in w.body_names()
        try:
            w.add_body(req.spec)
        except (ValueError, OSError) as exc:
            return self._result(SPAWN, action, name, False, str(exc))
        what = f"{req.spec.shape} {'static' if req.spec.static else 'dynamic'}"
        return self._result(SPAWN, action, name, True, ("replaced " if replaced else "added ") + what)

    def _apply_fluid(self, marker) -> RequestResult:
        if not isinstance(marker, Marker):
            return self._result(FLUID_ADD, "?", "fluid", False, f"expected a Marker, got {type(marker).__name__}")
        action = ACTION_NAMES.get(marker.action, str(marker.action))
        try:
            req = parse_fluid_marker(marker, self.frame_id)
            added = self.world.add_fluid_box(req.lo, req.hi, req.velocity)
        except (RequestError, ValueError) as exc:
            return self._result(FLUID_ADD, action, "fluid", False, str(exc))
        if added == 0:
            return self._result(FLUID_ADD, action, "fluid", True, "box too small for the lattice: 0 particles added")
        return self._result(FLUID_ADD, action, "fluid", True, f"added {added} particles",
                            self._unheld_warning(req.lo, req.hi, added))

    def _unheld_warning(self, lo, hi, added: int) -> str:
        """Why the new fluid will fall away (no tank or floor holds it), or ''."""
        w = self.world
        if not containment.falls(w.model.config.gravity):
            return ""
        static_bodies = [s for s in w.body_specs() if s.static] if self.bodies else []
        unheld = containment.unheld_count(lo, hi, w.model.config.spacing,
                                          containment.regions_of_model(w.model, static_bodies))
        return containment.unheld_message("fluid box", unheld, added) if unheld else ""

    # -- stepping ---------------------------------------------------------------------------------
    def step(self) -> FrameStats:
        """One output frame (raises SimulationDiverged like World.step_frame)."""
        stats = self.world.step_frame()
        self.frame_index += 1
        self._requests_here = 0
        self.last_stats = stats
        return stats

    # -- state ------------------------------------------------------------------------------------
    def body_count(self) -> int:
        return len(self.world.body_names()) if self.bodies else 0

    def frame_info(self) -> dict:
        if self.bodies and hasattr(self.world, "last_frame_info"):
            try:
                return dict(self.world.last_frame_info() or {})
            except Exception:  # diagnostics only
                return {}
        return {}


# -- outputs ---------------------------------------------------------------------------------------
OUTPUT_KEYS = ("cloud", "rigid", "poses", "markers", "tf", "odometry", "wrenches", "clock")
BODY_KEYS = ("poses", "markers", "tf", "odometry", "wrenches")
"""Outputs published together at ``poses_rate``; ``tf``, ``odometry``, ``wrenches`` are per dynamic body
(:mod:`.frames`); odometry and wrenches are lists of messages (one per body)."""


@dataclass
class OutputSettings:
    cloud_rate: float = 30.0  # [Hz] of simulated time; 0 = off
    poses_rate: float = 60.0
    rigid_points: bool = False
    cloud_decimation: int = 1
    publish_clock: bool = True


def period_frames(rate_hz: float, frame_dt: float) -> int:
    """Frames between two publications at ``rate_hz`` (simulated time); 0 = never."""
    if rate_hz <= 0:
        return 0
    return max(1, int(round(1.0 / (rate_hz * frame_dt))))


def due_outputs(settings: OutputSettings, frame_index: int, frame_dt: float) -> list[str]:
    """Which outputs are due after frame ``frame_index`` (a pure function of the frame: reproducible)."""
    due = []
    k = period_frames(settings.cloud_rate, frame_dt)
    if k and frame_index % k == 0:
        due.append("cloud")
        if settings.rigid_points:
            due.append("rigid")
    k = period_frames(settings.poses_rate, frame_dt)
    if k and frame_index % k == 0:
        due += list(BODY_KEYS) + ["probes"]  # probes: the scene's, if any (ros.probes)
    if settings.publish_clock:
        due.append("clock")
    return due


def build_outputs(runner: SimRunner, keys, settings: OutputSettings) -> dict:
    """The messages for ``keys`` from the runner's current state; NonFiniteError if any value is not finite.

    Checks every array before building anything, so a bad frame publishes nothing. ``odometry`` and
    ``wrenches`` are lists (one message per dynamic body, possibly empty).
    """
    w, stamp, fid = runner.world, runner.stamp_ns, runner.frame_id
    out = {}
    keys = list(keys)
    if "probes" in keys and not w.probes.empty:
        probes = probe_messages(w, stamp, fid)  # {probe key: message}; checks its readings first
    clouds = cloud_snapshot(runner, keys, settings)
    if any(k in keys for k in ("poses", "markers", "rigid")) and runner.bodies:
        names, bpos, bquat = w.body_poses()
        convert.check_finite("body poses", bpos, bquat)
    states = frames.body_states(w, runner.body_frame_prefix) \
        if runner.bodies and any(k in keys for k in ("tf", "odometry", "wrenches")) else None
    if clouds is not None:
        out.update(clouds.build())
    if "poses" in keys:
        out["poses"] = convert.pose_array(stamp, fid, bpos, bquat) if runner.bodies \
            else convert.pose_array(stamp, fid, np.zeros((0, 3)), np.zeros((0, 4)))
    if "markers" in keys:
        specs = w.body_specs() if runner.bodies else []
        out["markers"] = convert.body_markers(stamp, fid, specs, bpos if runner.bodies else np.zeros((0, 3)),
                                              bquat if runner.bodies else np.zeros((0, 4)))
    if "tf" in keys:
        out["tf"] = frames.tf_message(stamp, fid, states) if states is not None else TFMessage(transforms=[])
    if "odometry" in keys:
        out["odometry"] = frames.odometry(stamp, fid, states) if states is not None else []
    if "wrenches" in keys:
        out["wrenches"] = frames.wrenches(stamp, states) if states is not None else []
    if "clock" in keys:
        out["clock"] = convert.clock(stamp)
    if "probes" in keys and not w.probes.empty:
        out["probes"] = probes
    return out


def cloud_snapshot(runner: SimRunner, keys, settings: OutputSettings, record: bool = True) -> CloudSnapshot | None:
    """Copies of the arrays behind ``cloud`` / ``rigid`` in ``keys`` (None if neither is due), checked for
    NaN here (NonFiniteError), so a bad frame publishes nothing; the messages are built later, on any thread."""
    if "cloud" not in keys and "rigid" not in keys:
        return None
    w = runner.world
    pos = rho = vel = centers = None
    if "cloud" in keys:  # copies: on the CPU device these are views of the solver's own arrays
        pos, rho, vel = np.array(w.positions()), np.array(w.densities()), np.array(w.velocities())
        convert.check_finite("fluid state", pos, rho, vel)
    if "rigid" in keys:
        centers = w.rigid_sphere_positions() if runner.bodies and hasattr(w, "rigid_sphere_positions") \
            else np.zeros((0, 3), np.float32)
        convert.check_finite("rigid spheres", centers)
    return CloudSnapshot(runner.stamp_ns, runner.frame_id, pos, rho, vel, settings.cloud_decimation, centers, record)


@dataclass
class RateMeter:
    """Steps/s and real-time factor over the last status period (wall time)."""

    t0: float = field(default_factory=time.perf_counter)
    frames: int = 0
    substeps: int = 0
    sim_s: float = 0.0
    busy_s: float = 0.0
    clouds: int = 0  # ~/fluid/points messages published

    def add(self, stats: FrameStats, frame_dt: float) -> None:
        self.frames += 1
        self.substeps += stats.substeps
        self.sim_s += frame_dt
        self.busy_s += stats.wall_s

    def take(self) -> dict:
        now = time.perf_counter()
        wall = max(now - self.t0, 1e-9)
        out = {"steps_per_s": self.substeps / wall, "frames_per_s": self.frames / wall,
               "real_time_factor": self.sim_s / wall, "cloud_publish_hz": self.clouds / wall,
               "compute_steps_per_s": self.substeps / self.busy_s if self.busy_s > 0 else 0.0}
        self.t0, self.frames, self.substeps, self.sim_s, self.busy_s, self.clouds = now, 0, 0, 0.0, 0.0, 0
        return out


def sim_status(runner: SimRunner, rates: dict, level: str, message: str, extra: dict | None = None):
    """The 'hetfluid: simulation' DiagnosticStatus: rates, counts, dt, broad-phase time."""
    w, s = runner.world, runner.last_stats
    info = runner.frame_info()
    values = {
        "frame": runner.frame_index, "sim_time_s": runner.sim_time, "world_time_s": w.time,
        **{k: v for k, v in rates.items()},
        "fluid_particles": w.state.count, "fluid_removed_outside_domain": w.fluid_removed,
        "bodies": runner.body_count(),
        "active_bodies": info.get("active_bodies", 0),
        "broad_phase_ms": float(info.get("broad_phase_ms", 0.0)),
        "dt_s": float(s.dt) if s else 0.0, "substeps_per_frame": s.substeps if s else 0,
        "dt_retries": s.retries if s else 0, "max_speed_m_s": float(s.max_speed) if s else 0.0,
        "device": str(w.model.device), "rigid_bodies_available": runner.bodies,
        "pressure_solver": w.model.config.pressure_solver,
        # DFSPH: Jacobi iterations per substep and final residuals of the last frame
        **{k: v for k, v in info.items() if k.startswith("dfsph_")},
    }
    values.update(extra or {})
    return convert.diagnostic_status("hetfluid: simulation", level, message, values, hardware_id=str(w.model.device))

