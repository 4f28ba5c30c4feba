"""The paper's Table 3 on our code: teapot_rain steps/s with the heterogeneous broad phase
against gpu_all (every body through the GPU narrow phase every step), and whether both give
the same body trajectories. Every module the step launches is loaded before either clock;
``hetfluid-bench paper`` is the fuller, fairer measurement (warm-up until the bodies are
active, alternating order, medians).

``python -m hetfluid_ros.bench.heterogeneous_bench [--device auto] [--scene teapot_rain] [--bodies N] [--frames 30]
[--warmup 5] [--json F]``

``--scene many_bodies --bodies N`` sizes that scene (16 s^2 bodies; ``hetfluid-bench many_bodies``
is its fuller measurement).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import warp as wp

from ..sim.device import resolve_device
from ..sim.scenes import load_scene, many_bodies
from ..sim.world import World
from .paper import preload
from .progress import Progress
from .report import write_result


def run_mode(mode: str, device: str, frames: int, warmup: int, scene: str, bodies: int | None = None) -> dict:
    preload(device)  # the body, contact and coupling modules load before any clock, in both modes
    model = (many_bodies.scene(bodies) if bodies else load_scene(scene)).finalize(device)
    world = World(model, broad_phase=mode)
    bar = Progress(mode, warmup + frames)
    for _ in range(warmup):
        world.step_frame()
        bar.update()
    wp.synchronize_device(device)
    steps0, active, bp_ms = world.substeps_total, 0.0, 0.0
    t0 = time.perf_counter()
    for _ in range(frames):
        world.step_frame()
        info = world.last_frame_info()
        active += info.get("active_bodies", 0) * info.get("substeps", 0)
        bp_ms += info.get("broad_phase_ms", 0.0)
        bar.update()
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    bar.close()
    steps = world.substeps_total - steps0
    _, pos, quat = world.body_poses()
    return {"mode": mode, "fluid_particles": model.fluid_count, "bodies": len(world.body_names()),
            "steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
            "mean_active_bodies": active / max(steps, 1),
            "active_fraction": active / max(steps, 1) / max(len(world.body_names()), 1),
            "broad_phase_ms_per_frame": bp_ms / frames,
            "_poses": np.concatenate([pos, quat], axis=1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="auto")
    p.add_argument("--scene", default="teapot_rain")
    p.add_argument("--bodies", type=int, help="many_bodies only: its size (16 s^2; default 10000)")
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--json")
    args = p.parse_args(argv)
    if args.bodies is not None and args.scene != "many_bodies":
        p.error("--bodies sizes the many_bodies scene only")
    device = resolve_device(args.device)
    runs = [run_mode(m, device, args.frames, args.warmup, args.scene, args.bodies)
            for m in ("heterogeneous", "gpu_all")]
    diff = float(np.abs(runs[0].pop("_poses") - runs[1].pop("_poses")).max())
    result = {"suite": "heterogeneous", "device": device, "device_name": wp.get_device(device).name,
              "scene": args.scene, "runs": runs, "speedup": runs[0]["steps_per_s"] / runs[1]["steps_per_s"],
              "max_pose_difference": diff, "bit_identical": diff == 0.0}
    write_result(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
