"""Node throughput: ~/fluid/points rate and steps/s, with and without MCAP logging.

Starts the node as a separate process on a generated ~N-particle scene (real_time_factor 0, a
cloud every frame), subscribes from this process with a reliable and a best-effort subscription
(the node publishes reliably, keep last 2: REP 2003), and counts what each receives over a
wall-clock window. Reported per run: the node's own cloud publish rate and steps/s (from
``~/status``), clouds its cloud thread dropped, and the cross-process receive rates.
``python -m hetfluid_ros.bench.node_bench [--particles 100000] [--device auto] [--json F]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2

from ..io.convert import diagnostic_values
from .report import write_result

STATUS_HZ = 2.0


def write_scene(folder: Path, particles: int, spacing: float = 0.01) -> Path:
    side = spacing * (particles / 2.0) ** (1.0 / 3.0)
    lo, hi = [0, 0, 0], [2 * side, side, side]
    path = folder / "node_bench.yaml"
    path.write_text(json.dumps({  # JSON is YAML
        "name": "node_bench", "duration": 60.0, "parameters": {"spacing": spacing, "viscosity": 0.5},
        "fluid": [{"box": {"lo": lo, "hi": hi}}],
        "static": [{"tank": {"name": "tank", "lo": [0, 0, 0], "hi": [4 * side, side, 2 * side]}}]}))
    return path


def measure(scene: Path, device: str, window_s: float, mcap: str | None, warmup_s: float) -> dict:
    args = ["-p", f"scene:={scene}", "-p", f"device:={device}", "-p", "real_time_factor:=0.0",
            "-p", "publish.cloud_rate:=1000.0", "-p", f"publish.status_rate:={STATUS_HZ}"]
    if mcap:
        args += ["-p", f"mcap.path:={mcap}"]
    proc = subprocess.Popen([sys.executable, "-m", "hetfluid_ros.ros.node", "--ros-args", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, env=dict(os.environ))
    node = rclpy.create_node("hetfluid_node_bench")
    arrivals, best_effort, statuses = [], [], []
    node.create_subscription(PointCloud2, "/hetfluid/fluid/points", lambda m: arrivals.append(time.perf_counter()),
                             QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(PointCloud2, "/hetfluid/fluid/points",
                             lambda m: best_effort.append(time.perf_counter()), qos_profile_sensor_data)
    node.create_subscription(DiagnosticArray, "/hetfluid/status", lambda m: statuses.append(m), 10)
    try:
        deadline = time.perf_counter() + warmup_s + window_s + 120.0
        while not arrivals and time.perf_counter() < deadline:  # start-up and kernel compilation
            rclpy.spin_once(node, timeout_sec=0.1)
        t_start = time.perf_counter() + warmup_s
        while time.perf_counter() < t_start + window_s:
            rclpy.spin_once(node, timeout_sec=0.05)
        clouds = [t for t in arrivals if t_start <= t <= t_start + window_s]
        clouds_be = [t for t in best_effort if t_start <= t <= t_start + window_s]
        # one entry per status period (the wall-clock fill-ins during a long frame repeat the last rates)
        running = [v for m in statuses for s in m.status for v in [diagnostic_values(s)]
                   if s.name == "hetfluid: simulation" and float(v.get("frames_per_s", 0)) > 0
                   and "in progress" not in s.message]
        # the node's own rates over its last status periods in the window (wall time)
        recent = running[-max(1, int(window_s * STATUS_HZ) - 1):]
        steps = [float(v["steps_per_s"]) for v in recent]
        published = [float(v["cloud_publish_hz"]) for v in recent]
        dropped = int(recent[-1].get("clouds_dropped", 0)) if recent else 0
        frames = [float(v["frames_per_s"]) for v in recent]
    finally:
        proc.terminate()
        proc.wait(timeout=60)
        node.destroy_node()
    mean = lambda a: sum(a) / len(a) if a else float("nan")  # noqa: E731
    return {"mcap": bool(mcap), "cloud_publish_hz": mean(published), "frames_per_s": mean(frames),
            "steps_per_s": mean(steps), "clouds_dropped": dropped, "publisher_qos": "reliable, keep last 2",
            "cloud_received_hz_reliable": len(clouds) / window_s,
            "cloud_received_hz_best_effort": len(clouds_be) / window_s}


def cloud_path_cost(particles: int, repeats: int = 20) -> dict:
    """Wall ms per cloud that the simulation thread spends, in this process, without a graph to send to:
    the whole path it ran before the cloud thread (build the PointCloud2, serialise it for the recording,
    publish it) against what it runs now (copy and check the arrays; the cloud thread does the rest)."""
    import numpy as np

    from ..io import convert
    from ..ros.cloud_publisher import CloudSnapshot
    from rclpy.serialization import serialize_message

    rng = np.random.default_rng(0)
    x, v = rng.random((particles, 3), np.float32), rng.random((particles, 3), np.float32)
    rho = rng.random(particles, np.float32)
    node = rclpy.create_node("hetfluid_cloud_cost")
    pub = node.create_publisher(PointCloud2, "/hetfluid_bench/points", QoSProfile(depth=2))

    def whole():
        msg = convert.fluid_cloud(0, "world", x, rho, v)
        serialize_message(msg)
        pub.publish(msg)

    def snapshot():
        snap = CloudSnapshot(0, "world", np.array(x), np.array(rho), np.array(v), 1, None)
        convert.check_finite("fluid state", snap.positions, snap.densities, snap.velocities)

    out = {}
    for name, fn in (("build_serialize_publish_ms", whole), ("snapshot_ms", snapshot)):
        fn()
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        out[name] = 1e3 * (time.perf_counter() - t0) / repeats
    node.destroy_node()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--particles", type=int, default=100_000)
    p.add_argument("--device", default="auto")
    p.add_argument("--window", type=float, default=10.0, help="measured wall seconds per run")
    p.add_argument("--warmup", type=float, default=3.0)
    p.add_argument("--json")
    p.add_argument("--cost-only", action="store_true", help="only the simulation thread's cost per cloud")
    args = p.parse_args(argv)
    rclpy.init()
    try:
        cost = cloud_path_cost(args.particles)
        if args.cost_only:
            write_result({"suite": "node_cloud_cost", "particles": args.particles, **cost}, args.json)
            return 0
        with tempfile.TemporaryDirectory() as tmp:
            scene = write_scene(Path(tmp), args.particles)
            runs = [measure(scene, args.device, args.window, None, args.warmup),
                    measure(scene, args.device, args.window, str(Path(tmp) / "log.mcap"), args.warmup)]
    finally:
        rclpy.shutdown()
    result = {"suite": "node", "device": args.device, "particles_requested": args.particles, "runs": runs,
              "simulation_thread_per_cloud": cost,
              "logging_cost": 1.0 - runs[1]["steps_per_s"] / runs[0]["steps_per_s"],
              "logging_cost_clouds": 1.0 - runs[1]["cloud_publish_hz"] / runs[0]["cloud_publish_hz"]}
    write_result(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
