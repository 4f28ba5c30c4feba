"""Where a frame's wall time goes: host functions (cProfile) and device activity (Warp's timers).

Warms a scene up until its bodies touch something, then profiles a few frames. On a GPU the
step is host-bound when the device activity total is far below the frame's wall time.

``python -m hetfluid_ros.bench.step_profile [--scene teapot_rain] [--bodies N] [--mode heterogeneous]
[--device auto] [--warmup 20] [--frames 3] [--top 30]`` (``--bodies``: the many_bodies scene's size, 16 s^2)
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time

import warp as wp

from ..sim.device import resolve_device
from ..sim.scenes import load_scene, many_bodies
from ..sim.world import World


def device_activity(world: World, frames: int) -> dict:
    """Total device time [ms] per activity name (kernels, copies) over ``frames`` frames."""
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    for _ in range(frames):
        world.step_frame()
    results = wp.timing_end()
    totals: dict = {}
    for r in results:
        name = r.name.split("(")[0][:60]
        ms, count = totals.get(name, (0.0, 0))
        totals[name] = (ms + r.elapsed, count + 1)
    return dict(sorted(totals.items(), key=lambda kv: -kv[1][0]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="teapot_rain")
    p.add_argument("--bodies", type=int, help="many_bodies only: its size (16 s^2; default 10000)")
    p.add_argument("--mode", default="heterogeneous", choices=("heterogeneous", "gpu_all"))
    p.add_argument("--device", default="auto")
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--frames", type=int, default=3)
    p.add_argument("--top", type=int, default=30)
    args = p.parse_args(argv)
    if args.bodies is not None and args.scene != "many_bodies":
        p.error("--bodies sizes the many_bodies scene only")
    device = resolve_device(args.device)
    scene = many_bodies.scene(args.bodies) if args.bodies else load_scene(args.scene)
    world = World(scene.finalize(device), broad_phase=args.mode)
    for _ in range(args.warmup):
        world.step_frame()
    wp.synchronize_device(device)
    steps0, t0 = world.substeps_total, time.perf_counter()
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(args.frames):
        world.step_frame()
    wp.synchronize_device(device)
    profiler.disable()
    wall = time.perf_counter() - t0
    steps = world.substeps_total - steps0
    info = world.last_frame_info()
    print(f"{args.scene} {args.mode} on {wp.get_device(device).name}: {steps} substeps in {wall:.3f} s "
          f"(profiled: {steps / wall:.0f} steps/s), last frame: {info.get('broad_phases')} broad phases, "
          f"{info.get('active_bodies', 0):.0f} active bodies")
    for key in ("tottime", "cumulative"):
        out = io.StringIO()
        pstats.Stats(profiler, stream=out).sort_stats(key).print_stats(args.top)
        print(out.getvalue()[-9000:])
    if wp.get_device(device).is_cuda:
        t0 = time.perf_counter()
        totals = device_activity(world, 1)
        wall = time.perf_counter() - t0
        device_ms = sum(ms for ms, _ in totals.values())
        print(f"device activity over one frame: {device_ms:.1f} ms of {1e3 * wall:.1f} ms wall (timing on)")
        for name, (ms, count) in list(totals.items())[:25]:
            print(f"  {ms:9.2f} ms  {count:6d}x  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
