"""hetfluid-sim: run a scene offline, show progress, optionally write a JSON summary."""

from __future__ import annotations

import argparse
import json
import sys
import time

from ..sim.device import resolve_device
from ..sim.scenes import SceneError, load_scene
from ..sim.world import SimulationDiverged, World


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hetfluid-sim", description=__doc__)
    p.add_argument("--scene", required=True, help="built-in scene name or YAML file")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda:N (auto: first GPU, else cpu)")
    run = p.add_mutually_exclusive_group()
    run.add_argument("--duration", type=float, help="simulated seconds (default: the scene's duration)")
    run.add_argument("--steps", type=int, help="number of output frames to run")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a solver parameter, e.g. --set spacing=0.01 (repeatable)")
    p.add_argument("--json", help="write a run summary to this file")
    p.add_argument("--mcap", help="record clouds, body poses and markers to this MCAP file (the node's layout)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def parse_overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise SceneError(f"--set {item!r}: expected NAME=VALUE")
        try:
            out[name] = json.loads(value)
        except json.JSONDecodeError:
            out[name] = value
    return out


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        device = resolve_device(args.device)
        scene = load_scene(args.scene, parse_overrides(args.set))
        model = scene.finalize(device)
    except (SceneError, ValueError) as exc:
        print(f"hetfluid-sim: error: {exc}", file=sys.stderr)
        return 2
    world = World(model)
    recording = None
    if args.mcap:
        from ..ros.recording import OfflineRecording

        recording = OfflineRecording(args.mcap, args.scene, scene, device, world, parse_overrides(args.set))
    frame_dt = model.config.frame_dt
    frames = args.steps if args.steps is not None else max(1, round((args.duration or scene.duration) / frame_dt))
    print(f"scene {scene.name}: {model.fluid_count} fluid + {model.boundary_count} boundary particles "
          f"on {device}, {frames} frames of {frame_dt * 1e3:.2f} ms")
    t0 = time.perf_counter()
    body_load = BodyLoad()
    try:
        for k in range(frames):
            stats = world.step_frame()
            body_load.add(world.last_frame_info())
            if recording is not None:
                recording.after_frame(stats)
            if not args.quiet and (k % 10 == 0 or k == frames - 1):
                elapsed = time.perf_counter() - t0
                print(f"\r  frame {k + 1}/{frames}  t={stats.time:.3f}s  dt={stats.dt:.2e}s  "
                      f"substeps={stats.substeps}  vmax={stats.max_speed:.2f}m/s  wall={elapsed:.1f}s",
                      end="", flush=True)
    except SimulationDiverged as exc:
        print(f"\nhetfluid-sim: error: {exc}", file=sys.stderr)
        return 3
    finally:
        if recording is not None:
            recording.close()
    wall = time.perf_counter() - t0
    summary = {
        "scene": scene.name, "device": str(device), "fluid_particles": model.fluid_count,
        "boundary_particles": model.boundary_count, "frames": frames, "steps": world.substeps_total,
        "simulated_time": world.time, "wall_time": wall, "steps_per_second": world.substeps_total / wall,
        "particle_steps_per_second": world.substeps_total * model.fluid_count / wall,
        "bodies": len(world.body_names()),
        **body_load.summary(),
    }
    print(f"\ndone: {summary['steps']} substeps, {world.time:.3f} s simulated in {wall:.2f} s wall "
          f"({summary['steps_per_second']:.1f} steps/s, {summary['particle_steps_per_second'] / 1e6:.3f} M particle-steps/s)")
    if args.json:
        _write_json(args.json, summary)
        print(f"summary written to {args.json}")
    return 0


class BodyLoad:
    """Per-run body statistics: mean active bodies per substep and total broad-phase wall time."""

    def __init__(self):
        self.substeps = 0
        self.active_body_substeps = 0.0
        self.broad_phase_ms = 0.0

    def add(self, info: dict) -> None:
        n = int(info.get("substeps", 0))
        self.substeps += n
        self.active_body_substeps += float(info.get("active_bodies", 0)) * n
        self.broad_phase_ms += float(info.get("broad_phase_ms", 0.0))

    def summary(self) -> dict:
        return {"mean_active_bodies_per_step": self.active_body_substeps / max(self.substeps, 1),
                "broad_phase_wall_time": self.broad_phase_ms / 1e3}


def _write_json(path: str, data: dict) -> None:
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
