"""Issue 10's many-body figure: heterogeneous against gpu_all on the many_bodies scene.

``hetfluid-bench many_bodies [--bodies 10000] [--device auto] [--frames 1] [--reps 5] [--set NAME=VALUE]
[--json F] [--out DIR]``

The scene (:mod:`hetfluid_ros.sim.scenes.many_bodies`): a bed of boxes asleep on the floor, most
of the others in free flight, a few landing or in a shallow pool at any time. ``gpu_all`` sends
every awake body through the narrow phase every contact substep; ``heterogeneous`` only those the
CPU broad phase flags (the rest fly free in one launch per window). Sleeping bodies skip the
narrow phase in both modes.

Fair timing: every Warp module the step uses is loaded before any clock. Two worlds of the scene,
one per mode, warm up identically in ``heterogeneous`` mode (the cheap one; the modes give the
same trajectories) until the bed is asleep (at most ``--max-warmup`` frames), then the second
switches to ``gpu_all``. The worlds then take turns for ``reps`` repetitions, their order reversed
every repetition: each runs ``frames`` frames, so both time the same simulated interval from the
same state. Figures are medians over the repetitions: IPS = contact substeps per second of
``World.step_frame`` wall time, realtime_factor = simulated s per wall s, and per mode the
fraction of the bodies that went through the narrow phase (active: mean per substep, i.e. over the
broad phases weighted by their substeps), and of those that flew free on the device, slept or were
flagged (touching something) at each frame's last broad phase. The worlds' body poses and fluid positions are compared
at the end: bit-identical on the CPU device.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

from ..sim.device import resolve_device
from ..sim.scenes import many_bodies
from ..sim.world import World
from .paper import _cpu_name, preload
from .report import write_result

MODES = ("heterogeneous", "gpu_all")
MAX_WARMUP_FRAMES = 30  # the bed falls asleep after sleep_time (0.2 s = 12 frames) plus its settling


def warm_up(world: World, bed: int, max_frames: int) -> int:
    """Step until the bed is asleep (``bed`` bodies sleeping), at most ``max_frames``; frames run."""
    done = 0
    while done < max_frames and world.last_frame_info().get("sleeping_bodies", 0) < bed:
        world.step_frame()
        done += 1
    return done


def timed_frames(world: World, frames: int) -> dict:
    """Run ``frames`` frames; their wall time, substeps and per-frame broad-phase figures."""
    device = world.model.device
    wp.synchronize_device(device)
    steps0, per_frame = world.substeps_total, []
    t0 = time.perf_counter()
    for _ in range(frames):
        world.step_frame()
        info = world.last_frame_info()
        per_frame.append({k: info.get(k, 0) for k in ("substeps", "fluid_steps", "broad_phases", "active_bodies",
                                                      "cpu_bodies", "sleeping_bodies", "flagged_bodies",
                                                      "broad_phase_ms")})
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    steps = world.substeps_total - steps0
    return {"wall_s": wall, "steps": steps, "ips": steps / wall,
            "realtime_factor": frames * world.model.config.frame_dt / wall, "frames": per_frame}


def _fractions(reps: list, bodies: int) -> dict:
    """Mean fractions of the bodies: per substep (active), at each frame's last broad phase (the rest)."""
    frames = [f for r in reps for f in r["frames"]]
    steps = sum(f["substeps"] for f in frames)
    windows = sum(f["broad_phases"] for f in frames)
    return {"active_fraction": sum(f["active_bodies"] * f["substeps"] for f in frames) / (steps * bodies),
            "free_fraction": sum(f["cpu_bodies"] for f in frames) / (len(frames) * bodies),
            "sleeping_fraction": sum(f["sleeping_bodies"] for f in frames) / (len(frames) * bodies),
            "flagged_fraction": sum(f["flagged_bodies"] for f in frames) / (len(frames) * bodies),
            "broad_phase_ms_per_window": sum(f["broad_phase_ms"] for f in frames) / max(windows, 1),
            "substeps_per_fluid_step": steps / max(sum(f["fluid_steps"] for f in frames), 1)}


def run(device: str, bodies: int = many_bodies.DEFAULT_BODIES, frames: int = 1, reps: int = 5,
        max_warmup: int = MAX_WARMUP_FRAMES, parameters: dict | None = None, progress=print) -> dict:
    """Both modes on the scene of ``bodies`` (see the module docstring); ``parameters`` override the
    scene's solver parameters (e.g. a shorter sleep_time for a test)."""
    preload(device)
    bed = many_bodies.bed_count(bodies)
    t0 = time.perf_counter()
    worlds = {m: World(many_bodies.scene(bodies, **(parameters or {})).finalize(device),
                       broad_phase="heterogeneous") for m in MODES}
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    warmups = {m: warm_up(w, bed, max_warmup) for m, w in worlds.items()}
    progress(f"many_bodies {bodies}: built in {build_s:.1f} s, warmed up {warmups} frames in "
             f"{time.perf_counter() - t0:.1f} s to t = {worlds['gpu_all'].time:.3f} s")
    worlds["gpu_all"].model.config.set("broad_phase", "gpu_all")
    runs = {m: [] for m in MODES}
    for rep in range(reps):
        for mode in (MODES if rep % 2 == 0 else MODES[::-1]):
            r = timed_frames(worlds[mode], frames)
            runs[mode].append(r)
            progress(f"rep {rep} {mode:13s}: {r['ips']:9.1f} IPS ({r['steps']} substeps, "
                     f"{r['frames'][-1]['active_bodies']:.0f} active, {r['frames'][-1]['cpu_bodies']} free, "
                     f"{r['frames'][-1]['sleeping_bodies']} asleep)")
    world = worlds["heterogeneous"]
    poses = {m: np.concatenate(w.body_poses()[1:], axis=1) for m, w in worlds.items()}
    fluid = {m: w.positions() for m, w in worlds.items()}
    pose_diff = float(np.abs(poses["heterogeneous"] - poses["gpu_all"]).max(initial=0.0))
    fluid_diff = float(np.abs(fluid["heterogeneous"].astype(np.float64) - fluid["gpu_all"]).max(initial=0.0)) \
        if fluid["heterogeneous"].shape == fluid["gpu_all"].shape else float("inf")
    modes = {}
    for mode, reps_of in runs.items():
        ips = [r["ips"] for r in reps_of]
        modes[mode] = {"ips": statistics.median(ips), "ips_all": ips,
                       "realtime_factor": statistics.median(r["realtime_factor"] for r in reps_of),
                       "steps_per_rep": [r["steps"] for r in reps_of], **_fractions(reps_of, bodies)}
    return {"suite": "many_bodies", "device": device, "device_name": wp.get_device(device).name,
            "cpu_name": _cpu_name(), "bodies": bodies, "bed": bed,
            "spheres": int(world.rigid.arrays.sphere_count.sum()), "fluid_particles": world.model.fluid_count,
            "parameters": dict(parameters or {}), "warmup_frames": warmups["heterogeneous"],
            "timed_from_s": round(world.time - reps * frames * world.model.config.frame_dt, 6),
            "frames": frames, "reps": reps, "build_s": build_s, "modes": modes,
            "speedup_het_over_gpu_all": modes["heterogeneous"]["ips"] / modes["gpu_all"]["ips"],
            "max_pose_difference": pose_diff, "max_fluid_difference_m": fluid_diff,
            "bit_identical": pose_diff == 0.0 and fluid_diff == 0.0}


def markdown(result: dict) -> str:
    r, m = result, result["modes"]
    lines = [f"# many_bodies: heterogeneous against gpu_all ({r['device_name']}; host {r['cpu_name']})", "",
             f"{r['bodies']:,} bodies ({r['spheres']:,} spheres; bed of {r['bed']:,}), {r['fluid_particles']:,} fluid "
             f"particles; timed from t = {r['timed_from_s']:.3f} s after {r['warmup_frames']} warm-up frames; "
             f"median of {r['reps']} runs of {r['frames']} frames per mode, alternating"
             + (f"; parameters {r['parameters']}." if r["parameters"] else "."), "",
             "| mode | IPS | realtime factor | active (narrow phase) | free flight | asleep | flagged | "
             "broad phase [ms/window] |", "|" + "---|" * 8]
    for mode in MODES:
        x = m[mode]
        lines.append(f"| {mode} | {x['ips']:,.1f} | {x['realtime_factor']:.4f} | {x['active_fraction']:.3f} | "
                     f"{x['free_fraction']:.3f} | {x['sleeping_fraction']:.3f} | {x['flagged_fraction']:.3f} | "
                     f"{x['broad_phase_ms_per_window']:.2f} |")
    lines += ["", f"heterogeneous / gpu_all = **{r['speedup_het_over_gpu_all']:.2f}**; max pose difference "
              f"{r['max_pose_difference']:.3g}, fluid {r['max_fluid_difference_m']:.3g} m "
              f"({'bit-identical' if r['bit_identical'] else 'not bit-identical'}).", ""]
    return "\n".join(lines)


def build_parser(p: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = p or argparse.ArgumentParser(prog="hetfluid-bench many_bodies", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="auto")
    p.add_argument("--bodies", type=int, default=many_bodies.DEFAULT_BODIES, help="16 s^2 (10000, 576, 64, ...)")
    p.add_argument("--frames", type=int, default=1, help="timed 1/60 s frames per run")
    p.add_argument("--reps", type=int, default=5, help="runs per mode (median reported)")
    p.add_argument("--max-warmup", type=int, default=MAX_WARMUP_FRAMES, help="most warm-up frames")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="solver parameter over the scene's (repeatable; the value is read as YAML), "
                        "e.g. broad_phase_interval=0.002")
    p.add_argument("--json", help="write the result here")
    p.add_argument("--out", help="write many_bodies_<bodies>_<card>.json and .md here")
    return p


def main_args(args) -> int:
    from .cli import _parse_set

    try:
        many_bodies.side_of(args.bodies)
        parameters = _parse_set(args.set)
        device = resolve_device(args.device)
    except ValueError as exc:
        print(f"hetfluid-bench many_bodies: error: {exc}", file=sys.stderr)
        return 2
    result = run(device, args.bodies, args.frames, args.reps, args.max_warmup, parameters,
                 progress=lambda s: print(s, file=sys.stderr, flush=True))
    write_result(result, args.json, echo=False)
    print(markdown(result))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        slug = "".join(c if c.isalnum() else "_" for c in result["device_name"].lower()).strip("_")
        name = f"many_bodies_{args.bodies}_{slug}" + "".join(f"_{k}_{v}" for k, v in parameters.items())
        name = name.replace(".", "p")
        (out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
        (out / f"{name}.md").write_text(markdown(result))
        print(f"wrote {out / name}.json, .md", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return main_args(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
