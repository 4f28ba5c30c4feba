"""The ``hetfluid`` node: parameters, topics and services around a SimRunner on its own thread.

Thin by design: physics lives in ``sim/``, request parsing in :mod:`.marker_parsing`, the frame
boundary semantics and output building in :mod:`.runner`, recording in :mod:`.recording`.

Threads: the executor (main thread) only queues requests and flips flags, and publishes a status
on the wall clock while a frame runs longer than the status period; the simulation thread applies
queued requests at frame boundaries, steps, publishes poses, frames and status every frame and
records them; the cloud thread (:mod:`.cloud_publisher`) builds, publishes and records the clouds
from snapshots the simulation thread hands it through a bounded queue that drops old clouds. Service calls that
change the simulation (~/reset, ~/step) wait for the simulation thread to apply them (bounded).
Shutdown: SIGINT/SIGTERM set a flag; the main loop then stops the simulation thread, closes the
MCAP recording (complete file) and exits 0.

Failures never kill the simulation thread: a request that fails is a rejected request on ~/status
(:meth:`SimRunner.apply` never raises); a frame that diverges, or fails unexpectedly, stops
stepping with an ERROR status until ~/reset.
"""

from __future__ import annotations

import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import rclpy
import rclpy.exceptions
from rclpy.clock import Clock as WallClock, ClockType
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.signals import SignalHandlerOptions
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Empty, UInt32
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker, MarkerArray

from ..io import convert, tf_message
from ..sim.device import resolve_device
from ..sim.scenes import SceneError, load_scene
from ..sim.world import SimulationDiverged
from . import parameters as P
from .cloud_publisher import CloudPublisher
from .frames import frame_prefix
from .probes import MSG_CLASSES as PROBE_MSG_CLASSES, probe_topics
from .recording import OUTPUT_TOPICS, REQUEST_TOPICS, SessionRecorder, scene_yaml_text
from .runner import BODY_KEYS, FLUID_ADD, RESET, SET_STATE, SPAWN, OutputSettings, RateMeter, SimRunner, \
    build_outputs, build_world, cloud_snapshot, due_outputs, sim_status
from .sim_services import serve_simulation_interfaces

SERVICE_TIMEOUT_S = 60.0
CLOUD_QUEUE_DEPTH = 2  # snapshots waiting for the cloud thread; a full queue drops the oldest
STATUS_TICK_S = 0.1  # wall-clock check that ~/status keeps its rate while a frame takes long
CLOUD_KEYS = ("cloud", "rigid")
LAZY_KEYS = ("tf", "odometry", "wrenches")  # one message per body: built only for a subscriber or a recording
_MSG_TYPES = {"cloud": PointCloud2, "rigid": PointCloud2, "poses": PoseArray, "markers": MarkerArray,
              "tf": tf_message.TFMessage, "odometry": Odometry, "wrenches": WrenchStamped,
              "status": DiagnosticArray, "clock": Clock}
DIAGNOSTICS_TOPIC = "/diagnostics"  # the aggregator's and rqt_robot_monitor's input: ~/status, again


@dataclass
class _Command:
    kind: str  # a request kind (runner.COMMAND_KINDS), or CALL: run ``msg()`` on the simulation thread
    msg: object
    done: threading.Event | None = None
    results: list = field(default_factory=list)


CALL = "call"


@dataclass
class _Steps:
    """A request for ``count`` frames while paused; results = [success, message] once done."""

    count: int
    done: threading.Event = field(default_factory=threading.Event)
    results: list = field(default_factory=list)
    taken: int = 0
    on_step: object = None  # called on the simulation thread after each frame: on_step(taken, count)
    on_done: object = None  # called once with (success, message) when done or failed


class HetfluidNode(Node):
    """Fluid + rigid-body simulation as a ROS 2 node (see msg_docs/ for every topic and service)."""

    def __init__(self, **kwargs):
        super().__init__("hetfluid", **kwargs)
        self._defs: dict[str, P.ParamDef] = {}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for d in P.NODE_PARAMS:
            self._declare(d)
        scene_arg = self.get_parameter("scene").value
        budget = P.budget_from({d.name: self.get_parameter(d.name).value for d in P.NODE_PARAMS})
        self.scene = load_scene(scene_arg, budget=budget)  # SceneError -> main() reports it
        for d in P.solver_defs(self.scene.config):
            self._declare(d)
        values = {name: self.get_parameter(name).value for name in self._defs}
        overrides = P.solver_overrides(values)
        self.scene = load_scene(scene_arg, overrides, budget)
        for warning in self.scene.warnings:  # also on every ~/status (scene_status)
            self.get_logger().warning(warning)
        self.device = resolve_device(values["device"])
        self.frame_id = values["frame_id"].lstrip("/")
        self.get_logger().info(f"building scene {self.scene.name!r} on {self.device} (first use compiles kernels)")
        world = build_world(self.scene, self.device, values["max_spheres_per_body"], budget)
        self.runner = SimRunner(world, self.frame_id, frame_prefix(self.get_namespace()))
        self.settings = self._output_settings(values)
        self.real_time_factor = float(values["real_time_factor"])
        self.status_period = 1.0 / float(values["publish.status_rate"])
        self.duration = float(values["duration"])

        # topics and services
        self.topics = {}
        self._pubs = {}
        for key, (rel, _type, qos) in OUTPUT_TOPICS.items():
            name = rel if rel.startswith("/") else "~/" + rel
            if key == "tf" and not tf_message.HAVE_TF2_MSGS:  # no tf2_msgs here: /tf goes to the recording only
                self.topics[key] = self.resolve_topic_name(name)
                continue
            kwargs = {"qos_overriding_options": QoSOverridingOptions.with_default_policies()} \
                if key in ("cloud", "rigid") else {}
            pub = self.create_publisher(_MSG_TYPES[key], name, qos, **kwargs)
            self._pubs[key] = pub
            self.topics[key] = pub.topic_name
        self._diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, OUTPUT_TOPICS["status"][2])
        self.probe_topics = probe_topics(world)  # one topic per scene probe: ~/probes/<name>
        for key, (rel, type_name, qos) in self.probe_topics.items():
            pub = self.create_publisher(PROBE_MSG_CLASSES[type_name], "~/" + rel, qos)
            self._pubs[key] = pub
            self.topics[key] = pub.topic_name
        sub_spawn = self.create_subscription(MarkerArray, "~/spawn", lambda m: self._enqueue(SPAWN, m),
                                             REQUEST_TOPICS[SPAWN][2])
        sub_fluid = self.create_subscription(Marker, "~/fluid/add", lambda m: self._enqueue(FLUID_ADD, m),
                                             REQUEST_TOPICS[FLUID_ADD][2])
        sub_state = self.create_subscription(Odometry, "~/bodies/set_state", lambda m: self._enqueue(SET_STATE, m),
                                             REQUEST_TOPICS[SET_STATE][2])
        self.topics[SPAWN], self.topics[FLUID_ADD] = sub_spawn.topic_name, sub_fluid.topic_name
        self.topics[SET_STATE] = sub_state.topic_name
        self.create_subscription(UInt32, "~/step_frames", self._on_step_frames, REQUEST_TOPICS[SET_STATE][2])
        srv_reset = self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/step", self._on_step)
        self.topics[RESET] = self.resolve_service_name(srv_reset.srv_name)

        # recording
        self.recorder = None
        mcap_path = values["mcap.path"]
        if mcap_path:
            self.recorder = SessionRecorder(mcap_path, self.topics, {
                "scene": scene_arg, "scene_source": self.scene.source, "scene_yaml": scene_yaml_text(scene_arg),
                "device": str(self.device), "frame_id": self.frame_id, "frame_dt_ns": str(self.runner.frame_dt_ns),
                "body_frame_prefix": self.runner.body_frame_prefix,
                "parameters": {k: P.jsonable(v) for k, v in values.items()},
                "solver_overrides": {k: P.jsonable(v) for k, v in overrides.items()},
                "bodies_available": self.runner.bodies,
                "node": self.get_fully_qualified_name(), "started_wall": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                                        time.gmtime())},
                qos={k: pub.qos_profile for k, pub in self._pubs.items()},  # as offered, overrides included
                flush_interval_s=values["mcap.flush_interval_s"], extra_topics=self.probe_topics)
            self.get_logger().info(f"recording to {mcap_path}")

        # clouds: built, published and recorded on their own thread (ros/cloud_publisher.py)
        self._clouds = CloudPublisher(self._emit_cloud, CLOUD_QUEUE_DEPTH)
        self._clouds_counted = 0

        # ~/status on the wall clock even while one frame takes longer than a status period
        self._status_lock = threading.Lock()
        self._last_status = time.perf_counter()
        self._last_rates: dict = RateMeter().take()  # every rate key, at zero, until the first period
        self._in_step_since: float | None = None
        self.create_timer(STATUS_TICK_S, self._status_tick, clock=WallClock(clock_type=ClockType.STEADY_TIME))

        # simulation thread
        self._commands: queue.SimpleQueue[_Command] = queue.SimpleQueue()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.finished = threading.Event()
        self.paused = bool(values["start_paused"])
        self._step_requests: list[_Steps] = []
        self._lock = threading.Lock()
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="hetfluid-sim", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"scene {self.scene.name!r}: {world.state.count} fluid particles on {self.device}, frame "
            f"{self.runner.frame_dt * 1e3:.2f} ms, bodies {'on' if self.runner.bodies else 'unavailable'}")
        self.sim_services = serve_simulation_interfaces(self)  # None without the simulation_interfaces package

    # -- parameters ---------------------------------------------------------------------------
    def _declare(self, d: P.ParamDef) -> None:
        self._defs[d.name] = d
        self.declare_parameter(d.name, d.default, P.descriptor(d))

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            d = self._defs.get(p.name)
            if d is None:
                continue  # e.g. use_sim_time, qos_overrides.*
            reason = P.validate(d, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        if hasattr(self, "runner"):  # after construction: apply the run-time settings
            for p in params:
                self._apply_parameter(p.name, p.value)
        return SetParametersResult(successful=True)

    def _apply_parameter(self, name, value) -> None:
        s = self.settings
        if name == "publish.cloud_rate":
            s.cloud_rate = float(value)
        elif name == "publish.poses_rate":
            s.poses_rate = float(value)
        elif name == "publish.rigid_points":
            s.rigid_points = bool(value)
        elif name == "publish.cloud_decimation":
            s.cloud_decimation = int(value)
        elif name == "publish_clock":
            s.publish_clock = bool(value)
        elif name == "publish.status_rate":
            self.status_period = 1.0 / float(value)
        elif name == "real_time_factor":
            self.real_time_factor = float(value)
            self._wake.set()

    @staticmethod
    def _output_settings(values) -> OutputSettings:
        return OutputSettings(cloud_rate=float(values["publish.cloud_rate"]),
                              poses_rate=float(values["publish.poses_rate"]),
                              rigid_points=bool(values["publish.rigid_points"]),
                              cloud_decimation=int(values["publish.cloud_decimation"]),
                              publish_clock=bool(values["publish_clock"]))

    # -- inputs (executor thread: queue only) -------------------------------------------------
    def _enqueue(self, kind, msg, done=None) -> _Command:
        cmd = _Command(kind, msg, done)
        self._commands.put(cmd)
        self._wake.set()
        return cmd

    def apply_request(self, kind: str, msg, timeout: float = SERVICE_TIMEOUT_S) -> list:
        """Queue one request (recorded like a topic request) and wait until it is applied; returns
        its RequestResults. Raises TimeoutError."""
        cmd = self._enqueue(kind, msg, threading.Event())
        if not cmd.done.wait(timeout):
            raise TimeoutError("timed out waiting for the simulation thread")
        return cmd.results

    def _on_reset(self, request, response):
        try:
            r = self.apply_request(RESET, Empty())[0]
        except TimeoutError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success, response.message = r.accepted, f"{r.reason} (frame {r.frame})"
        return response

    def set_paused(self, paused: bool) -> bool:
        """Pause or resume stepping; returns whether it was paused. Steps still waiting when
        stepping resumes fail."""
        with self._lock:
            was = self.paused
            self.paused = bool(paused)
            stale = [] if self.paused else self._step_requests[:]
            if not self.paused:
                self._step_requests.clear()
        for cmd in stale:
            self._finish_steps(cmd, False, "resumed before the steps were taken")
        self._wake.set()
        return was

    def _on_pause(self, request, response):
        was = self.set_paused(request.data)
        response.success = True
        response.message = f"{'paused' if request.data else 'running'} (was {'paused' if was else 'running'}) " \
                           f"at frame {self.runner.frame_index}"
        return response

    def _on_step(self, request, response):
        response.success, response.message = self.step_frames(1)
        return response

    def queue_steps(self, count: int, on_step=None, on_done=None) -> _Steps | str:
        """Queue ``count`` frames while paused (queued requests are applied first); returns the
        request, or why not (not paused). ``on_step(taken, count)`` runs on the simulation thread
        after each frame, ``on_done(success, message)`` once at the end."""
        with self._lock:
            if not self.paused:
                return "not paused: pause first (~/pause with data=true, or SetSimulationState PAUSED)"
            cmd = _Steps(int(count), on_step=on_step, on_done=on_done)
            self._step_requests.append(cmd)
        self._wake.set()
        return cmd

    def step_frames(self, count: int, on_step=None) -> tuple[bool, str]:
        """:meth:`queue_steps` and wait until the frames are done; gives up when no frame completes
        for SERVICE_TIMEOUT_S."""
        cmd = self.queue_steps(count, on_step)
        if isinstance(cmd, str):
            return False, cmd
        taken = -1
        while not cmd.done.wait(SERVICE_TIMEOUT_S):
            if cmd.taken == taken:
                return False, f"timed out waiting for the simulation thread ({cmd.taken} of {count} frames taken)"
            taken = cmd.taken
        return bool(cmd.results and cmd.results[0]), cmd.results[1] if len(cmd.results) > 1 else ""

    def _on_step_frames(self, msg) -> None:
        """``~/step_frames`` (std_msgs/UInt32): N frames while paused; the result goes to ~/status."""
        n = int(msg.data)

        def done(ok, message):  # on the simulation thread, like every request's status
            self._enqueue(CALL, lambda: self._step_status(n, ok, message))
        cmd = self.queue_steps(n, on_done=done) if n >= 1 else "data must be at least 1 frame"
        if isinstance(cmd, str):
            done(False, cmd)

    def _step_status(self, n: int, ok: bool, message: str) -> None:
        r = self.runner
        values = {"request": "step", "frames": n, "accepted": ok, "reason": message, "frame": r.frame_index,
                  "sim_time": r.sim_time}
        status = convert.diagnostic_status(f"hetfluid: request step {n}", "ok" if ok else "error",
                                           ("accepted: " if ok else "rejected: ") + message, values)
        self._emit("status", convert.diagnostic_array(r.stamp_ns, [status]))

    def call_on_sim_thread(self, fn, timeout: float = SERVICE_TIMEOUT_S):
        """Run ``fn()`` on the simulation thread at the next frame boundary (also while paused or
        stopped) and return its result: the world is only ever touched from that thread.
        Raises TimeoutError; re-raises what ``fn`` raised."""
        cmd = self._enqueue(CALL, fn, threading.Event())
        if not cmd.done.wait(timeout):
            raise TimeoutError("timed out waiting for the simulation thread")
        ok, value = cmd.results
        if not ok:
            raise value
        return value

    # -- simulation thread --------------------------------------------------------------------
    def _run(self) -> None:
        runner = self.runner
        meter = RateMeter()
        pace_wall, pace_sim = time.perf_counter(), runner.sim_time
        try:
            self._publish_outputs([*BODY_KEYS, "cloud"] + (["clock"] if self.settings.publish_clock else []))
            while not self._stop.is_set():
                applied = self._apply_commands()
                with self._lock:
                    step_cmd = self._step_requests[0] if (self.paused and self._step_requests) else None
                    paused = self.paused
                if paused and step_cmd is None:
                    if applied:  # show the change now; not recorded (a recording has one output set per frame)
                        self._publish_outputs([*BODY_KEYS, "cloud"], record=False)
                    if self._status_due():
                        self._publish_status(self._rates(meter), "paused")
                    self._wake.wait(0.05)
                    self._wake.clear()
                    pace_wall, pace_sim = time.perf_counter(), runner.sim_time
                    continue
                if self.error is not None:  # diverged or failed: keep reporting, wait for ~/reset
                    if step_cmd:
                        self._finish_steps(step_cmd, False, f"stopped, call ~/reset first: {self.error}")
                    if self._status_due():
                        self._publish_status(self._rates(meter), "stopped; waiting for ~/reset", level="error")
                    self._wake.wait(0.05)
                    self._wake.clear()
                    continue
                try:
                    self._in_step_since = time.perf_counter()
                    stats = runner.step()
                except Exception as exc:  # diverged, or a failure inside the step: stop stepping, keep serving
                    self.error = f"diverged: {exc}" if isinstance(exc, SimulationDiverged) \
                        else f"step failed: {type(exc).__name__}: {exc}"
                    self.get_logger().error(f"simulation {self.error}; waiting for ~/reset")
                    self._publish_status(self._rates(meter), self.error, level="error")
                    if step_cmd:
                        self._finish_steps(step_cmd, False, self.error)
                    continue
                finally:
                    self._in_step_since = None
                if stats.retries:
                    self.get_logger().warning(f"frame {runner.frame_index}: unstable step, retried {stats.retries}x "
                                              f"with a smaller dt (now {stats.dt:.2e} s)")
                meter.add(stats, runner.frame_dt)
                due = due_outputs(self.settings, runner.frame_index, runner.frame_dt)
                self._publish_outputs(due)
                if step_cmd:
                    step_cmd.taken += 1
                    if step_cmd.on_step is not None:
                        step_cmd.on_step(step_cmd.taken, step_cmd.count)
                    if step_cmd.taken >= step_cmd.count:
                        self._finish_steps(step_cmd, True, f"stepped {step_cmd.count} frame"
                                           f"{'s' if step_cmd.count != 1 else ''} to frame {runner.frame_index} "
                                           f"(t={runner.sim_time:.4f} s, {stats.substeps} substeps in the last)")
                if self._status_due():
                    self._publish_status(self._rates(meter), "running")
                if self.duration > 0 and runner.sim_time >= self.duration - 1e-9:
                    self._publish_status(self._rates(meter), f"duration {self.duration:g} s reached")
                    self.finished.set()
                    break
                pace_wall, pace_sim = self._pace(pace_wall, pace_sim)
        except Exception as exc:  # never die silently: report, then let main() shut down
            self.get_logger().fatal(f"simulation thread failed: {exc!r}")
            self.error = repr(exc)
            self.finished.set()
            raise

    def _finish_steps(self, cmd: _Steps, ok: bool, message: str) -> None:
        with self._lock:
            if cmd in self._step_requests:
                self._step_requests.remove(cmd)
        cmd.results[:] = [ok, message]
        cmd.done.set()
        if cmd.on_done is not None:
            cmd.on_done(ok, message)

    def _pace(self, wall0: float, sim0: float) -> tuple[float, float]:
        rtf = self.real_time_factor
        if rtf <= 0:
            return time.perf_counter(), self.runner.sim_time
        target = wall0 + (self.runner.sim_time - sim0) / rtf
        delay = target - time.perf_counter()
        if delay > 0:
            self._stop.wait(delay)
            return wall0, sim0
        if delay < -0.25:  # running behind: do not try to catch up in a burst
            return time.perf_counter(), self.runner.sim_time
        return wall0, sim0

    def _apply_commands(self) -> bool:
        applied = False
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return applied
            runner = self.runner
            if cmd.kind == CALL:  # a query or action of the node itself: not a recorded request
                try:
                    cmd.results = [True, cmd.msg()]
                except Exception as exc:  # handed back to the caller's thread
                    cmd.results = [False, exc]
                if cmd.done is not None:
                    cmd.done.set()
                continue
            stamp = runner.next_request_stamp_ns()
            cmd.results = runner.apply(cmd.kind, cmd.msg)
            applied = True
            if cmd.kind == RESET and all(r.accepted for r in cmd.results):
                self.error = None
            if self.recorder is not None:
                self.recorder.request(cmd.kind, cmd.msg, stamp)
            for r in cmd.results:  # rclpy: one severity per call site
                if r.accepted:
                    self.get_logger().info(f"{r.kind} {r.action} {r.target}: accepted: {r.reason}")
                else:
                    self.get_logger().warning(f"{r.kind} {r.action} {r.target}: rejected: {r.reason}")
            self._emit("status", convert.diagnostic_array(runner.stamp_ns, [r.status()
                                                                             for r in cmd.results]))
            if cmd.done is not None:
                cmd.done.set()

    def _publish_outputs(self, keys, record: bool = True) -> None:
        """Publish (and record) the outputs due; the clouds go to the cloud thread as a snapshot."""
        keys = [k for k in keys if k not in LAZY_KEYS or self._wanted(k, record)]
        if not keys:
            return
        try:  # everything is checked before anything goes out: a non-finite frame publishes nothing
            clouds = cloud_snapshot(self.runner, keys, self.settings, record)
            msgs = build_outputs(self.runner, [k for k in keys if k not in CLOUD_KEYS], self.settings)
        except convert.NonFiniteError as exc:
            self._publish_status({}, f"frame {self.runner.frame_index} not published: {exc}", level="error")
            return
        for key in ("clock", "tf", "poses", "markers", "odometry", "wrenches"):
            if key in msgs:
                self._emit(key, msgs[key], record)
        for key, msg in msgs.get("probes", {}).items():
            self._emit(key, msg, record)
        if clouds is not None:
            self._clouds.submit(clouds)

    def _wanted(self, key: str, record: bool) -> bool:
        """Whether anyone takes the messages of ``key``: the recording, or a subscriber."""
        pub = self._pubs.get(key)
        return (record and self.recorder is not None) or (pub is not None and pub.get_subscription_count() > 0)

    def _emit_cloud(self, key, msg, record: bool, stamp_ns: int) -> None:
        """Cloud thread: publish and record one built cloud (the frame's stamp, not the runner's by now)."""
        self._pubs[key].publish(msg)
        if record and self.recorder is not None:
            self.recorder.output(key, msg, stamp_ns)

    def _rates(self, meter: RateMeter) -> dict:
        """The rates since the last status; clouds counted as the cloud thread published them."""
        published = self._clouds.published
        meter.clouds, self._clouds_counted = published - self._clouds_counted, published
        self._last_rates = meter.take()
        return self._last_rates

    def _status_due(self) -> bool:
        return time.perf_counter() - self._last_status >= self.status_period

    def _status_tick(self) -> None:
        """Executor thread: while one frame takes longer than the status period, say so on time."""
        since = self._in_step_since
        if since is None or self.paused or not self._status_due():
            return  # (a pause takes effect after the frame: the simulation thread reports it then)
        self._publish_status(self._last_rates, f"running; frame {self.runner.frame_index + 1} in progress for "
                                               f"{time.perf_counter() - since:.1f} s", stepping=True)

    def _publish_status(self, rates: dict, message: str, level: str | None = None, stepping: bool = False) -> None:
        if level is None:
            level = "error" if self.error else "ok"
        extra = {"paused": self.paused and not stepping, "real_time_factor_target": self.real_time_factor,
                 "clouds_dropped": self._clouds.dropped}
        if self._clouds.error:
            extra["cloud_error"] = self._clouds.error
        if self.error:
            extra["error"] = self.error
            message = f"{message}; error: {self.error}" if self.error not in message else message
        statuses = [sim_status(self.runner, rates, level, message, extra)]
        if self.scene.warnings:  # repeated, so that a late subscriber sees them too
            statuses.append(convert.diagnostic_status("hetfluid: scene", "warn", "; ".join(self.scene.warnings),
                                                      {"warnings": len(self.scene.warnings)}))
        with self._status_lock:
            self._last_status = time.perf_counter()
            self._emit("status", convert.diagnostic_array(self.runner.stamp_ns, statuses))

    def _emit(self, key, msg, record: bool = True) -> None:
        """Publish (each of a list: odometry, wrenches) and record; /tf without tf2_msgs is recorded only."""
        pub = self._pubs.get(key)
        if pub is not None:
            for m in msg if isinstance(msg, list) else (msg,):
                pub.publish(m)
        if key == "status":
            self._diagnostics.publish(msg)
        if record and self.recorder is not None:
            self.recorder.output(key, msg, self.runner.stamp_ns)

    # -- shutdown -----------------------------------------------------------------------------
    def stop(self) -> None:
        """Stop the simulation thread and finish the recording (idempotent)."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join()
        self._clouds.stop()  # the queued clouds reach the recording before it closes
        if self.recorder is not None:
            self.recorder.close({"frames": self.runner.frame_index, "sim_time_s": self.runner.sim_time,
                                 "requests_recorded": self.recorder.requests_recorded,
                                 "clouds_dropped": self._clouds.dropped, "error": self.error or ""})
            self.get_logger().info(f"recording complete: {self.recorder.path}")


def main(args=None) -> int:
    """``ros2 run hetfluid_ros hetfluid_node [--ros-args -p scene:=dam_break ...]``; ``--help`` lists the parameters."""
    argv = sys.argv[1:] if args is None else list(args)[1:]
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv  # ours: before --ros-args
    if "-h" in own or "--help" in own:
        print(P.help_text(), end="")
        return 0
    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    code = 0
    try:
        try:
            node = HetfluidNode()
        except (SceneError, ValueError, OSError, rclpy.exceptions.ParameterException) as exc:
            print(f"hetfluid_node: error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and not node.finished.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
        if node.finished.is_set() and node.error:
            code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        for s, h in previous.items():
            signal.signal(s, h)
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
