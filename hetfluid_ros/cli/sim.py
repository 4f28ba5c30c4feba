"""hetfluid-sim: run a scene offline, show progress, optionally write a JSON summary.

Bad input (a flag, the scene, a budget, an existing --mcap file) ends with one line
``hetfluid-sim: error: ...`` on stderr and exit code 2; a diverged run exits 3. Warnings (fluid that
no container holds) go to stderr as ``hetfluid-sim: warning: ...`` and the run goes on.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from ..sim.budget import Budget
from ..sim.probes import ProbeSeries
from ..sim.device import resolve_device
from ..sim.scenes import SceneError, load_scene
from ..sim.world import SimulationDiverged, World

PROG = "hetfluid-sim"


class OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line (no usage block), exit code 2 like every other input error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _number(kind, low, label, inclusive):
    """An argparse type: a finite ``kind`` above ``low`` (or at it, if ``inclusive``)."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        if not math.isfinite(value) or value < low or (value == low and not inclusive):
            raise argparse.ArgumentTypeError(f"must be {label}, got {text!r}")
        return value
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", required=True, help="built-in scene name or YAML file")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda:N (auto: first GPU, else cpu)")
    run = p.add_mutually_exclusive_group()
    run.add_argument("--duration", type=_number(float, 0.0, "a finite number > 0", False),
                     help="simulated seconds, finite and > 0 (default: the scene's duration)")
    run.add_argument("--steps", type=_number(int, 1, "an integer >= 1", True), help="number of output frames (>= 1)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a solver parameter, e.g. --set spacing=0.01 (repeatable)")
    p.add_argument("--json", help="write a run summary to this file (with the scene's probe readings per frame)")
    p.add_argument("--probes-csv", metavar="FILE", help="write the scene's probe and gauge readings per frame to this "
                   "CSV (time_s, then one column per probe [Pa] or gauge [m])")
    p.add_argument("--mcap", help="record clouds, body poses and markers to this MCAP file (the node's layout); "
                   "an existing file is refused unless --force")
    p.add_argument("--force", action="store_true", help="let --mcap replace an existing file")
    d = Budget()
    p.add_argument("--max-particles", type=_number(int, 1, "an integer >= 1", True), default=d.max_particles,
                   help=f"most fluid particles plus boundary samples (default {d.max_particles:,})")
    p.add_argument("--max-bodies", type=_number(int, 1, "an integer >= 1", True), default=d.max_bodies,
                   help=f"most rigid bodies (default {d.max_bodies:,})")
    p.add_argument("--memory-headroom-mib", type=_number(float, 0.0, "a finite number >= 0", True),
                   default=d.memory_headroom_mib,
                   help=f"memory that must stay free after allocating the scene [MiB] (default {d.memory_headroom_mib:g})")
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


def _error(message) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.mcap and Path(args.mcap).exists() and not args.force:
        return _error(f"--mcap {args.mcap}: the file exists; pass --force to replace it")
    budget = Budget(args.max_particles, args.max_bodies, args.memory_headroom_mib)
    try:
        scene = load_scene(args.scene, parse_overrides(args.set), budget)  # before Warp starts: a bad scene is quick
        for warning in scene.warnings:
            print(f"{PROG}: warning: {warning}", file=sys.stderr)
        device = resolve_device(args.device)
        model = scene.finalize(device)
        world = World(model, budget=budget)  # adds the scene's bodies: a bad mesh is a ValueError
    except (SceneError, ValueError) as exc:
        return _error(exc)
    recording = None
    if args.mcap:
        from ..ros.recording import OfflineRecording

        try:
            if args.force:
                Path(args.mcap).unlink(missing_ok=True)
            recording = OfflineRecording(args.mcap, args.scene, scene, device, world, parse_overrides(args.set))
        except OSError as exc:
            return _error(f"--mcap {args.mcap}: {exc.strerror or exc}")
    if args.probes_csv and world.probes.empty:
        return _error(f"--probes-csv {args.probes_csv}: the scene has no probes (see docs/scene_format.md)")
    probes = None if world.probes.empty else ProbeSeries(world.probes.names())
    frame_dt = model.config.frame_dt
    frames = args.steps if args.steps is not None else max(1, round((args.duration or scene.duration) / frame_dt))
    print(f"scene {scene.name}: {model.fluid_count} fluid + {model.boundary_count} boundary particles "
          f"on {device}, {frames} frames of {frame_dt * 1e3:.2f} ms")
    t0 = time.perf_counter()
    body_load = BodyLoad()
    solver_load = {"substeps": 0, "density_iterations": 0.0, "divergence_iterations": 0.0}
    failure = None
    try:
        for k in range(frames):
            stats = world.step_frame()
            info = world.last_frame_info()
            body_load.add(info)
            if "dfsph_density_iterations" in info:  # DFSPH: iterations per substep, final residuals
                solver_load["substeps"] += stats.substeps
                solver_load["density_iterations"] += info["dfsph_density_iterations"] * stats.substeps
                solver_load["divergence_iterations"] += info["dfsph_divergence_iterations"] * stats.substeps
                solver_load.update({k_: v for k_, v in info.items() if k_.endswith("_residual")})
            if probes is not None:
                probes.add(world.time, world.probe_readings())
            if recording is not None:
                recording.after_frame(stats)
            if not args.quiet and (k % 10 == 0 or k == frames - 1):
                elapsed = time.perf_counter() - t0
                print(f"\r  frame {k + 1}/{frames}  t={stats.time:.3f}s  dt={stats.dt:.2e}s  "
                      f"substeps={stats.substeps}  vmax={stats.max_speed:.2f}m/s  wall={elapsed:.1f}s",
                      end="", flush=True)
    except SimulationDiverged as exc:
        failure = str(exc)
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
        "fluid_removed_outside_domain": world.fluid_removed,  # scene `domain`: particles that left it
        **body_load.summary(),
        "pressure_solver": model.config.pressure_solver,
        **_solver_summary(solver_load),
        "outcome": "diverged" if failure else "completed", "error": failure,
    }
    if probes is not None:
        summary["probes"] = probes.summary()
    if failure:
        print(f"\n{PROG}: error: {failure}", file=sys.stderr)
    else:
        print(f"\ndone: {summary['steps']} substeps, {world.time:.3f} s simulated in {wall:.2f} s wall "
              f"({summary['steps_per_second']:.1f} steps/s, {summary['particle_steps_per_second'] / 1e6:.3f} M particle-steps/s)")
    if args.json:  # also after a divergence: the summary says how far the run got and why it stopped
        try:
            _write_json(args.json, summary)
        except OSError as exc:
            return _error(f"--json {args.json}: {exc.strerror or exc}")
        print(f"summary written to {args.json}")
    if args.probes_csv:
        try:
            probes.write_csv(args.probes_csv)
        except OSError as exc:
            return _error(f"--probes-csv {args.probes_csv}: {exc.strerror or exc}")
        print(f"probe readings written to {args.probes_csv}")
    return 3 if failure else 0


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


def _solver_summary(load: dict) -> dict:
    """DFSPH: mean Jacobi iterations per substep over the run and the last frame's residuals."""
    n = load.pop("substeps")
    if not n:
        return {}
    return {"dfsph_density_iterations_per_substep": load.pop("density_iterations") / n,
            "dfsph_divergence_iterations_per_substep": load.pop("divergence_iterations") / n, **load}


def _write_json(path: str, data: dict) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
