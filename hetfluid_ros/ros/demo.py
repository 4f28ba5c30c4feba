"""``make demo``: the node on the demo scene, headless and bounded, driven through its own ~/spawn topic.

Starts ``hetfluid_node`` (scene ``demo``, device auto, recording to ``OUT/demo.mcap``), drops bodies
into the dam break by publishing MarkerArrays on ``/hetfluid/spawn`` at planned simulated times,
waits for the node to reach its ``duration`` and exit, then renders ``OUT/demo.png`` and
``OUT/demo.gif`` from the recording and prints what to open. GPU when there is one, else CPU
(a shorter run, about a minute of wall time on two cores).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

# On a CPU the demo trades resolution and contact stiffness for time (about a minute on two cores):
# stiff DEM contacts need ~300 substeps a frame at the scene's settings (dt <= t_c / contact_steps).
CPU_OVERRIDES = {"solver.spacing": 0.025, "solver.contact_stiffness": 2000.0, "solver.contact_steps": 8.0}
TEAPOT = Path(__file__).resolve().parents[1] / "sim" / "scenes" / "meshes" / "teapot.obj"  # shipped with the package
_S45 = math.sqrt(0.5)


def _marker(ns, id_, type_, pos, scale, text="", quat=(0.0, 0.0, 0.0, 1.0), mesh="", action=Marker.ADD):
    return Marker(header=Header(frame_id="world"), ns=ns, id=id_, type=type_, action=action,
                  pose=Pose(position=Point(x=pos[0], y=pos[1], z=pos[2]),
                            orientation=Quaternion(x=quat[0], y=quat[1], z=quat[2], w=quat[3])),
                  scale=Vector3(x=scale[0], y=scale[1], z=scale[2]), text=text, mesh_resource=mesh)


def spawn_plan(with_mesh: bool = True) -> list[tuple[float, MarkerArray]]:
    """(simulated time [s], request) pairs for the demo scene (tank 0.8 x 0.3 x 0.6 m, column at x < 0.25)."""
    plan = [
        (0.05, MarkerArray(markers=[
            _marker("crate", 1, Marker.CUBE, (0.40, 0.15, 0.45), (0.08, 0.08, 0.08), "density=400"),
            _marker("crate", 2, Marker.CUBE, (0.66, 0.12, 0.40), (0.10, 0.06, 0.06), "density=700 wz=2.0")])),
        (0.40, MarkerArray(markers=[
            _marker("ball", 1, Marker.SPHERE, (0.12, 0.15, 0.52), (0.08, 0.08, 0.08), "density=900 vx=0.8")])),
        (0.80, MarkerArray(markers=[
            _marker("can", 1, Marker.CYLINDER, (0.55, 0.15, 0.50), (0.06, 0.06, 0.14), "density=300",
                    quat=(_S45, 0.0, 0.0, _S45))])),
    ]
    if with_mesh and TEAPOT.is_file():
        plan.append((1.20, MarkerArray(markers=[
            _marker("teapot", 1, Marker.MESH_RESOURCE, (0.35, 0.15, 0.50), (0.04, 0.04, 0.04), "density=600",
                    quat=(_S45, 0.0, 0.0, _S45), mesh="file://" + str(TEAPOT))])))
    return plan


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="hetfluid-demo", description=__doc__)
    p.add_argument("--out", default="out", help="output folder (default out/)")
    p.add_argument("--duration", type=float, help="simulated seconds (default 3 on CPU, 6 on a GPU)")
    p.add_argument("--device", default="auto")
    p.add_argument("--no-mesh", action="store_true", help="primitives only (portable recordings: no mesh file path)")
    p.add_argument("--full", action="store_true", help="on a CPU too: the scene's own resolution and contacts (slow)")
    p.add_argument("--cloud-rate", type=float, default=15.0, help="recorded cloud rate [Hz of simulated time]")
    args = p.parse_args(argv)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool

    from ..cli.render import render
    from ..io import convert
    from ..sim.device import resolve_device

    device = resolve_device(args.device)
    duration = args.duration or (3.0 if device == "cpu" else 6.0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mcap = out / "demo.mcap"
    for f in (mcap, out / "demo.png", out / "demo.gif"):
        f.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "hetfluid_ros.ros.node", "--ros-args", "-p", "scene:=demo", "-p", f"device:={device}",
           "-p", f"duration:={duration}", "-p", "real_time_factor:=0.0", "-p", f"mcap.path:={mcap}",
           "-p", f"publish.cloud_rate:={args.cloud_rate}", "-p", "publish.status_rate:=1.0", "-p", "publish_clock:=true",
           "-p", "start_paused:=true"]  # resumed once this script's publisher is matched: exact spawn times
    overrides = CPU_OVERRIDES if device == "cpu" and not args.full else {}
    for name, value in overrides.items():
        cmd += ["-p", f"{name}:={value}"]
    print(f"demo: scene 'demo' on {device} for {duration:g} s of simulated time "
          f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}); recording {mcap}")
    if overrides:
        print("demo: CPU run with " + ", ".join(f"{k}={v}" for k, v in overrides.items()) + " (--full: the scene's own)")
    t0 = time.monotonic()
    node_proc = subprocess.Popen(cmd)
    rclpy.init()
    client = rclpy.create_node("hetfluid_demo_spawner")
    status = {"sim_time": -1.0, "values": {}, "history": []}

    def on_status(msg):
        for st in msg.status:
            if st.name == "hetfluid: simulation":
                v = convert.diagnostic_values(st)
                status["values"] = v
                if "error" in v:  # diverged: the node waits for ~/reset, which a bounded demo never sends
                    status["error"] = v["error"]
                if float(v["frames_per_s"]) > 0 and "in progress" not in st.message:  # one entry per period
                    status["history"].append(v)
                print(f"  t={float(v['sim_time_s']):5.2f} s  {float(v['steps_per_s']):7.1f} steps/s  "
                      f"{float(v['frames_per_s']):5.1f} frames/s  rtf {float(v['real_time_factor']):.3f}  "
                      f"{v['fluid_particles']} particles  {v['bodies']} bodies ({v['active_bodies']} active)",
                      flush=True)
            elif st.name.startswith("hetfluid: request"):
                print(f"  {st.name[len('hetfluid: request '):]}: {st.message}", flush=True)

    def on_clock(msg):
        status["sim_time"] = convert.ns_from_time(msg.clock) / 1e9

    received = {"cloud": [], "poses": []}  # wall arrival times, for the publish rates a subscriber sees
    client.create_subscription(PointCloud2, "/hetfluid/fluid/points",
                               lambda _m: received["cloud"].append(time.monotonic()), qos_profile_sensor_data)
    client.create_subscription(PoseArray, "/hetfluid/bodies/poses",
                               lambda _m: received["poses"].append(time.monotonic()), QoSProfile(depth=10))
    client.create_subscription(DiagnosticArray, "/hetfluid/status", on_status, QoSProfile(depth=100))
    client.create_subscription(Clock, "/clock", on_clock, QoSProfile(depth=10))
    spawn = client.create_publisher(MarkerArray, "/hetfluid/spawn", QoSProfile(depth=100))
    pause = client.create_client(SetBool, "/hetfluid/pause")
    plan = spawn_plan(with_mesh=not args.no_mesh)
    code = 0
    started = False
    try:
        while node_proc.poll() is None:
            rclpy.spin_once(client, timeout_sec=0.05)
            if "error" in status:
                print(f"demo: the simulation diverged: {status['error']}; stopping the node", file=sys.stderr)
                node_proc.send_signal(signal.SIGINT)  # the recording is closed on the way out
                node_proc.wait(timeout=120)
                return 3
            if not started and spawn.get_subscription_count() > 0 and pause.service_is_ready():
                pause.call_async(SetBool.Request(data=False))  # the node starts paused
                started = True
            # at the planned simulated times (from /clock)
            while started and plan and plan[0][0] <= status["sim_time"]:
                spawn.publish(plan.pop(0)[1])
        code = node_proc.returncode
    except KeyboardInterrupt:
        node_proc.send_signal(signal.SIGINT)
        node_proc.wait(timeout=60)
        code = 130
    finally:
        client.destroy_node()
        rclpy.shutdown()
    wall = time.monotonic() - t0
    if code != 0 or not mcap.is_file():
        print(f"demo: the node exited with {code}", file=sys.stderr)
        return code or 1
    print(f"demo: node finished in {wall:.1f} s wall; rendering")
    render(mcap, out / "demo.png", view="iso", width=800)
    render(mcap, out / "demo.gif", view="iso", width=480, max_frames=60)
    replay = Path(sys.executable).parent / "hetfluid-replay"  # .venv/bin/hetfluid-replay after make
    replay = str(replay) if replay.is_file() else "hetfluid-replay"
    share = Path(__file__).resolve().parents[2]
    print("\nNext (README, 'After make demo'):")
    print(f"  open {out / 'demo.gif'} (and {out / 'demo.png'}): rendered from the recording")
    print(f"  Foxglove: open {mcap}, then Layout > Import from file: {share / 'foxglove' / 'hetfluid_layout.json'}")
    print(f"  {replay} {mcap}    # republish at recorded pace, /clock included")
    print(f"  {replay} {mcap} --resimulate --out {out / 'resim.mcap'} --compare   # bit-for-bit rerun")
    print(f"  with ROS 2 + RViz2 (not installed here): rviz2 -d {share / 'rviz' / 'hetfluid.rviz'} beside the replay;"
          f" ros2 bag info/play {mcap} (rosbag2, not installed here)")
    hist = status["history"]
    if hist:
        mean = lambda key: sum(float(h[key]) for h in hist) / len(hist)  # noqa: E731
        last = hist[-1]
        print(f"Measured (mean of {len(hist)} status periods): {mean('steps_per_s'):.1f} steps/s, "
              f"{mean('frames_per_s'):.2f} frames/s, real-time factor {mean('real_time_factor'):.3f}; "
              f"{last['fluid_particles']} particles, {last['bodies']} bodies on {last['device']}")
    for key, label in (("cloud", "~/fluid/points"), ("poses", "~/bodies/poses")):
        t = received[key]
        if len(t) > 1:
            print(f"Received {len(t)} {label} messages at {(len(t) - 1) / (t[-1] - t[0]):.2f} Hz (wall)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
