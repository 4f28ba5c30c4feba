"""The paper's Tables 1-3 on our code: teapot_rain at CF x RB, modes cpu / gpu_all / heterogeneous.

``hetfluid-bench paper [--device auto] [--frames 6] [--reps 3] [--out DIR] [--quick]``

Scene: the built-in teapot_rain (CF = 4096 fluid particles in a 0.32 m cube, RB = 200 teapots
of ~76 spheres on a 5 x 4 x 10 grid); CF = 8192 doubles the fluid block along x, RB = 400
doubles the grid's layers (the rain reaches twice as high). Modes, as in the paper:

- ``cpu``: Warp's CPU device, every body through the narrow phase every step (the paper's CPU column);
- ``gpu_all``: the GPU, every body through the narrow phase every step (the paper's GPU column);
- ``heterogeneous``: the GPU with the CPU broad phase (the paper's Table 2).

Fair timing: every Warp module the step uses is loaded before any clock starts; each run warms
up in ``heterogeneous`` mode (cheap: the bodies fly free) until ``ACTIVE_FRACTION`` of the bodies
touch the fluid, another body or the tank (the warm-up length, in frames, is fixed by the first
run of a configuration and reused by every run of it), then switches to the measured mode, so
every mode times the same simulated interval from the same state (the modes give the same
trajectories: bit-identical on the CPU device). The modes take turns, their order reversed every
repetition, and each figure is the median of ``reps`` runs.

Figures: IPS = substeps per second of ``World.step_frame`` wall time. FPS as the paper's (one
iteration plus one render): 1 / (1/IPS + t_out), where t_out is the wall time of one frame's
output, i.e. the fluid cloud and the body poses read back and packed into ROS messages (the
same packing without message classes where ROS is not importable; the JSON says which).
``frames_per_s`` is our own output rate: 1/60 s frames (all their substeps) plus their output;
``realtime_factor`` simulated seconds per wall second (a substep is one contact substep; with
multi-rate stepping the fluid passes run only once per fluid step, so compare versions by this
figure as well as by IPS).
"""

from __future__ import annotations

import argparse
import importlib
import json
import statistics
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import warp as wp
import yaml

from ..sim.device import resolve_device
from ..sim.scenes import parse_scene
from ..sim.world import World

MODES = ("cpu", "gpu_all", "heterogeneous")
CONFIGS = ((4096, 200), (4096, 400), (8192, 200), (8192, 400))
QUICK_CONFIGS = ((512, 8),)
ACTIVE_FRACTION = 0.1  # warm up until this fraction of the bodies touches something
MAX_WARMUP_FRAMES = 60
QUICK_MAX_WARMUP = 1  # --quick checks the output's shape, not the rain

# The paper's own figures (Tesla C1060 GPU, Core 2 Quad Q6600 CPU), keyed by (CF, RB).
PAPER_TABLE1 = {  # GPU FPS, GPU IPS, CPU FPS, CPU IPS, speed-up (GPU IPS / CPU IPS)
    (4096, 200): (23.3, 82.0, 0.6, 0.6, 136.66), (4096, 400): (13.7, 36.5, 0.3, 0.3, 121.66),
    (8192, 200): (14.5, 40.1, 0.5, 0.5, 80.20), (8192, 400): (9.7, 22.2, 0.3, 0.3, 74.00)}
PAPER_TABLE2 = {  # CRP (rigid particles), TPS (total particles), heterogeneous FPS, IPS
    (4096, 200): (15200, 19296, 28.2, 290.2), (4096, 400): (30400, 34496, 17.9, 238.6),
    (8192, 200): (15200, 23392, 17.9, 120.5), (8192, 400): (30400, 38592, 12.9, 105.6)}
PAPER_TABLE3 = {(4096, 200): 3.54, (4096, 400): 6.54, (8192, 200): 3.0, (8192, 400): 4.7}  # het IPS / GPU IPS

# the Warp modules a WCSPH step with bodies launches (loaded before any clock starts)
STEP_MODULES = ("fluid", "neighbors", "boundary", "coupling", "contact", "occupancy", "rigid.bodies", "rigid.hydro")


def teapot_rain(fluid: int, bodies: int, **parameters):
    """The teapot_rain Scene with ``fluid`` in {512, 4096, 8192} and ``bodies`` = 200 k or 8."""
    root = resources.files("hetfluid_ros.sim.scenes")
    data = yaml.safe_load(root.joinpath("teapot_rain.yaml").read_text())
    box = data["fluid"][0]["box"]
    blocks = {512: (0.16, 0.16, 0.16), 4096: (0.32, 0.32, 0.32), 8192: (0.64, 0.32, 0.32)}
    if fluid not in blocks:
        raise ValueError(f"fluid particles must be one of {sorted(blocks)}, got {fluid}")
    box["hi"] = list(blocks[fluid])
    grid = data["bodies"][0]["grid"]
    if bodies == 8:
        grid["count"] = [2, 2, 2]
    elif bodies % 200 == 0 and bodies > 0:
        grid["count"] = [5, 4, 10 * (bodies // 200)]
    else:
        raise ValueError(f"bodies must be 8 or a multiple of 200, got {bodies}")
    return parse_scene(data, f"teapot_rain CF={fluid} RB={bodies}", Path(str(root)), parameters)


def preload(device: str) -> None:
    """Compile/load every module the step launches, so no run loads one inside its clock."""
    for name in STEP_MODULES:
        wp.load_module(importlib.import_module(f"hetfluid_ros.sim.{name}"), device=device)


def _ros_messages():
    try:
        from ..io import convert
    except ImportError:  # ROS message packages missing (e.g. a bare GPU machine)
        return None
    return convert


def frame_output(world: World, convert) -> int:
    """Read the fluid cloud and body poses back and pack them as the node does; returns bytes packed."""
    pos, rho, vel = world.positions(), world.densities(), world.velocities()
    _, bpos, bquat = world.body_poses()
    if convert is not None:
        cloud = convert.fluid_cloud(0, "world", pos, rho, vel)
        convert.pose_array(0, "world", bpos, bquat)
        return len(cloud.data)
    speed = np.linalg.norm(vel.astype(np.float64), axis=1).astype(np.float32)
    data = np.ascontiguousarray(np.concatenate([pos.astype(np.float32), rho[:, None], speed[:, None]], axis=1), "<f4")
    poses = [tuple(p) + tuple(q) for p, q in zip(bpos.tolist(), bquat.tolist())]
    return len(data.tobytes()) + 56 * len(poses)


def flagged_bodies(world: World) -> int:
    return int(world.last_frame_info().get("flagged_bodies", 0))


def run_once(fluid: int, bodies: int, mode: str, gpu: str, frames: int, warmup: int | None,
             max_warmup: int = MAX_WARMUP_FRAMES) -> dict:
    """One timed run; ``warmup`` None = warm up until ACTIVE_FRACTION of the bodies are flagged
    (at most ``max_warmup`` frames)."""
    device = "cpu" if mode == "cpu" else gpu
    preload(device)
    world = World(teapot_rain(fluid, bodies).finalize(device), broad_phase="heterogeneous")
    done = 0
    while (done < warmup) if warmup is not None else \
            (flagged_bodies(world) < ACTIVE_FRACTION * bodies and done < max_warmup):
        world.step_frame()
        done += 1
    world.model.config.set("broad_phase", "heterogeneous" if mode == "heterogeneous" else "gpu_all")
    convert = _ros_messages()
    wp.synchronize_device(device)
    steps0, step_wall, out_wall, flagged, out_bytes = world.substeps_total, 0.0, 0.0, 0, 0
    for _ in range(frames):
        t0 = time.perf_counter()
        world.step_frame()
        wp.synchronize_device(device)
        t1 = time.perf_counter()
        out_bytes = frame_output(world, convert)
        out_wall += time.perf_counter() - t1
        step_wall += t1 - t0
        flagged += flagged_bodies(world)
    steps = world.substeps_total - steps0
    ips = steps / step_wall
    t_out = out_wall / frames
    _, pos, quat = world.body_poses()
    return {"mode": mode, "device": device, "device_name": wp.get_device(device).name,
            "fluid_particles": world.model.fluid_count, "bodies": bodies,
            "rigid_particles": int(world.rigid.arrays.sphere_count.sum()),
            "boundary_particles": world.model.boundary_count, "warmup_frames": done, "frames": frames,
            "steps": steps, "step_wall_s": step_wall, "ips": ips, "output_ms": 1e3 * t_out,
            "output_bytes": out_bytes, "messages": "ros" if convert is not None else "payload",
            "fps": 1.0 / (1.0 / ips + t_out), "frames_per_s": frames / (step_wall + out_wall),
            "realtime_factor": frames * world.model.config.frame_dt / step_wall,  # simulated s per wall s
            "mean_flagged_bodies": flagged / frames, "final_poses": np.concatenate([pos, quat], 1).tolist()}


def _median_run(runs: list) -> dict:
    """The run with the median IPS (an actual run, so its figures belong together), plus the spread."""
    ordered = sorted(runs, key=lambda r: r["ips"])
    out = dict(ordered[len(ordered) // 2])
    out["ips_all"] = [r["ips"] for r in runs]
    out["fps_median"] = statistics.median(r["fps"] for r in runs)
    return out


def run(device: str, frames: int, reps: int, configs=CONFIGS, cpu_frames: int | None = None,
        modes=MODES, cpu_jobs: int = 1, max_warmup: int = MAX_WARMUP_FRAMES, progress=print) -> dict:
    """All runs; the GPU modes of a configuration take turns, then the cpu-mode runs follow
    (``cpu_jobs`` > 1: as parallel single-threaded processes, since Warp's CPU kernels use one thread)."""
    result = {"suite": "paper", "device": device, "device_name": wp.get_device(device).name,
              "cpu_name": _cpu_name(), "frames": frames, "cpu_frames": cpu_frames or frames, "reps": reps,
              "cpu_jobs": cpu_jobs, "configs": []}
    gpu_modes = [m for m in modes if m != "cpu"]
    runs, warmups = {}, {}
    for fluid, bodies in configs:
        key, warmup = (fluid, bodies), None
        runs[key] = {m: [] for m in modes}
        for rep in range(reps):
            for mode in (gpu_modes if rep % 2 == 0 else gpu_modes[::-1]):
                r = run_once(fluid, bodies, mode, device, frames, warmup, max_warmup)
                warmup = r["warmup_frames"]
                runs[key][mode].append(r)
                progress(f"CF={fluid} RB={bodies} {mode:13s} rep {rep}: {r['ips']:9.1f} IPS, "
                         f"{r['fps']:8.1f} FPS ({r['steps']} steps, {r['device_name']})")
        warmups[key] = warmup
    if "cpu" in modes:
        jobs = [(f, b, "cpu", device, cpu_frames or frames, warmups.get((f, b)), max_warmup)
                for f, b in configs for _ in range(reps)]
        for args, r in zip(jobs, _map_runs(jobs, cpu_jobs)):
            runs[args[:2]]["cpu"].append(r)
            progress(f"CF={args[0]} RB={args[1]} cpu           : {r['ips']:9.1f} IPS ({r['steps']} steps)")
    for (fluid, bodies), by_mode in runs.items():
        result["configs"].append(_row(fluid, bodies, by_mode))
    return result


def _map_runs(jobs: list, processes: int) -> list:
    if processes <= 1:
        return [run_once(*job) for job in jobs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    preload("cpu")  # compile once into the kernel cache before the workers load it
    with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(run_once, *zip(*jobs)))


def _row(fluid: int, bodies: int, runs: dict) -> dict:
    med = {m: _median_run(v) for m, v in runs.items() if v}
    row = {"fluid": fluid, "bodies": bodies, "warmup_frames": next(iter(med.values()))["warmup_frames"],
           "modes": {m: {k: v for k, v in r.items() if k != "final_poses"} for m, r in med.items()}}
    if "gpu_all" in med and "heterogeneous" in med:
        a = np.array(runs["gpu_all"][0]["final_poses"])
        b = np.array(runs["heterogeneous"][0]["final_poses"])
        row["max_pose_difference_m"] = float(np.abs(a - b).max(initial=0.0))
        row["speedup_het_over_gpu"] = med["heterogeneous"]["ips"] / med["gpu_all"]["ips"]
    if "gpu_all" in med and "cpu" in med:
        row["speedup_gpu_over_cpu"] = med["gpu_all"]["ips"] / med["cpu"]["ips"]
    if "heterogeneous" in med and "cpu" in med:
        row["speedup_het_over_cpu"] = med["heterogeneous"]["ips"] / med["cpu"]["ips"]
    row["paper"] = {"table1": PAPER_TABLE1.get((fluid, bodies)), "table2": PAPER_TABLE2.get((fluid, bodies)),
                    "table3": PAPER_TABLE3.get((fluid, bodies))}
    return row


def merge_results(results: list) -> dict:
    """One result from runs of the same configurations split by mode (e.g. the GPU modes and the
    cpu mode in separate calls): modes united per configuration, speed-ups recomputed."""
    out = dict(results[0], configs=[])
    rows: dict = {}
    for result in results:
        for row in result["configs"]:
            key = (row["fluid"], row["bodies"])
            merged = rows.setdefault(key, dict(row, modes={}))
            merged["modes"].update(row["modes"])
            if "max_pose_difference_m" in row:
                merged["max_pose_difference_m"] = row["max_pose_difference_m"]
        for k in ("cpu_frames", "cpu_jobs"):
            if any(r["modes"].get("cpu") for r in result["configs"]):
                out[k] = result[k]
    for row in rows.values():
        ips = {m: r["ips"] for m, r in row["modes"].items()}
        for name, (a, b) in {"speedup_het_over_gpu": ("heterogeneous", "gpu_all"),
                             "speedup_gpu_over_cpu": ("gpu_all", "cpu"),
                             "speedup_het_over_cpu": ("heterogeneous", "cpu")}.items():
            if a in ips and b in ips:
                row[name] = ips[a] / ips[b]
        out["configs"].append(row)
    return out


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or "unknown CPU"


def _fmt(value, digits=1) -> str:
    if value is None:
        return "-"
    return f"{value:,.{digits}f}"


def markdown(result: dict) -> str:
    """Tables 1-3 of the paper, its figures beside ours."""
    card, cpu = result["device_name"], result["cpu_name"]
    lines = [f"# The paper's Tables 1-3 on hetfluid_ros ({card}; CPU mode on {cpu})", "",
             f"teapot_rain, median of {result['reps']} runs of {result['frames']} frames (1/60 s each) after the "
             "bodies became active; IPS = substeps/s; FPS = 1/(1/IPS + one frame's cloud and pose output), "
             "the paper's one iteration plus one render. Paper: Tesla C1060 + Core 2 Quad Q6600.", ""]
    lines += ["## Table 1: all bodies every step, GPU against CPU", "",
              "| CF | RB | TPS | GPU FPS | GPU IPS | CPU FPS | CPU IPS | speed-up | paper GPU FPS | paper GPU IPS "
              "| paper CPU FPS | paper CPU IPS | paper speed-up |", "|" + "---|" * 13]
    for row in result["configs"]:
        m, p = row["modes"], row["paper"]["table1"] or (None,) * 5
        g, c = m.get("gpu_all", {}), m.get("cpu", {})
        tps = row["fluid"] + (g or c).get("rigid_particles", 0)
        lines.append(f"| {row['fluid']} | {row['bodies']} | {tps} | {_fmt(g.get('fps'))} | {_fmt(g.get('ips'))} | "
                     f"{_fmt(c.get('fps'))} | {_fmt(c.get('ips'))} | {_fmt(row.get('speedup_gpu_over_cpu'), 2)} | "
                     + " | ".join(_fmt(v, 2 if k == 4 else 1) for k, v in enumerate(p)) + " |")
    lines += ["", "## Table 2: heterogeneous (CPU broad phase + GPU)", "",
              "| CF | RB | CRP | TPS | FPS | IPS | paper CRP | paper TPS | paper FPS | paper IPS |", "|" + "---|" * 10]
    for row in result["configs"]:
        h, p = row["modes"].get("heterogeneous", {}), row["paper"]["table2"] or (None,) * 4
        crp = h.get("rigid_particles", 0)
        lines.append(f"| {row['fluid']} | {row['bodies']} | {crp} | {row['fluid'] + crp} | {_fmt(h.get('fps'))} | "
                     f"{_fmt(h.get('ips'))} | " + " | ".join(_fmt(v, 0 if k < 2 else 1) for k, v in enumerate(p)) + " |")
    lines += ["", "## Table 3: heterogeneous over GPU-bound", "",
              "| CF | RB | GPU IPS | het. IPS | speed-up | paper GPU IPS | paper het. IPS | paper speed-up "
              "| max pose difference [m] |", "|" + "---|" * 9]
    for row in result["configs"]:
        m, key = row["modes"], (row["fluid"], row["bodies"])
        p1, p2 = row["paper"]["table1"], row["paper"]["table2"]
        diff = row.get("max_pose_difference_m")
        lines.append(f"| {row['fluid']} | {row['bodies']} | {_fmt(m.get('gpu_all', {}).get('ips'))} | "
                     f"{_fmt(m.get('heterogeneous', {}).get('ips'))} | {_fmt(row.get('speedup_het_over_gpu'), 2)} | "
                     f"{_fmt(p1[1] if p1 else None)} | {_fmt(p2[3] if p2 else None)} | "
                     f"{_fmt(PAPER_TABLE3.get(key), 2)} | {'-' if diff is None else f'{diff:.3g}'} |")
    lines += ["", "Output per frame: " + ", ".join(
        f"CF={r['fluid']} RB={r['bodies']}: {r['modes'][m]['output_ms']:.2f} ms ({m})"
        for r in result["configs"] for m in r["modes"]) + f"; messages: "
        + next(iter(result["configs"][0]["modes"].values()))["messages"] + ".", ""]
    return "\n".join(lines)


def bar_chart(result: dict, path: Path) -> Path:
    """IPS per configuration and mode (log scale), ours beside the paper's; PNG."""
    labels = [f"{r['fluid']}/{r['bodies']}" for r in result["configs"]]
    series = {f"{m} (ours)": [r["modes"].get(m, {}).get("ips") for r in result["configs"]] for m in MODES}
    paper = {"cpu": 3, "gpu_all": 1}
    for m, col in paper.items():
        series[f"{m} (paper)"] = [(r["paper"]["table1"] or [None] * 5)[col] for r in result["configs"]]
    series["heterogeneous (paper)"] = [(r["paper"]["table2"] or [None] * 4)[3] for r in result["configs"]]
    from .figures import pyplot

    plt = pyplot()
    if plt is None:
        return _builtin_bars(labels, series, path)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    width = 0.8 / len(series)
    for k, (name, values) in enumerate(series.items()):
        xs = [i + (k - len(series) / 2 + 0.5) * width for i in range(len(labels))]
        ax.bar(xs, [v or 0 for v in values], width, label=name, hatch="//" if "paper" in name else None)
    ax.set_yscale("log")
    ax.set_xticks(range(len(labels)), [f"CF/RB {lab}" for lab in labels])
    ax.set_xlabel("configuration: fluid particles (CF) / rigid bodies (RB)")
    ax.set_ylabel("simulation steps per second (IPS) [1/s]")
    ax.set_title(f"teapot_rain: ours on {result['device_name']} vs the paper (Tesla C1060)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _builtin_bars(labels, series, path: Path) -> Path:
    """The same chart with the project's own plotter: y = log10(IPS), one colour per series."""
    from .plot import BarPlot

    values = [v for vals in series.values() for v in vals if v]
    plot = BarPlot((-0.5, len(labels) - 0.5), (min(0.0, np.floor(np.log10(min(values)))),
                                                np.ceil(np.log10(max(values)))))
    width = 0.8 / len(series)
    for k, values in enumerate(series.values()):
        xs = [i + (k - len(series) / 2 + 0.5) * width for i in range(len(labels))]
        plot.bars(xs, [np.log10(v) if v else 0.0 for v in values], width)
    plot.save(path)
    return path


def write_outputs(result: dict, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    slug = "".join(c if c.isalnum() else "_" for c in result["device_name"].lower()).strip("_")
    paths = [out / f"paper_{slug}.json", out / f"paper_{slug}.md", out / f"paper_{slug}.png"]
    paths[0].write_text(json.dumps(result, indent=2) + "\n")
    paths[1].write_text(markdown(result))
    bar_chart(result, paths[2])
    return paths


def build_parser(p: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = p or argparse.ArgumentParser(prog="hetfluid-bench paper", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="auto", help="the GPU (cpu mode always runs on Warp's CPU device)")
    p.add_argument("--frames", type=int, default=6, help="timed 1/60 s frames per run")
    p.add_argument("--cpu-frames", type=int, default=1, help="timed frames per cpu-mode run")
    p.add_argument("--reps", type=int, default=3, help="runs per mode and configuration (median reported)")
    p.add_argument("--config", action="append", metavar="CF,RB", help="e.g. 4096,200 (repeatable; default: all four)")
    p.add_argument("--mode", action="append", choices=MODES, help="repeatable; default: all three")
    p.add_argument("--cpu-jobs", type=int, default=1, help="cpu-mode runs in parallel processes (one core each)")
    p.add_argument("--quick", action="store_true", help="CF=512 RB=8, one run of one frame per mode (the test suite)")
    p.add_argument("--out", help="write paper_<card>.json, .md and .png here")
    p.add_argument("--merge", nargs="+", metavar="JSON", help="no runs: merge saved results (split by mode) into --out")
    return p


def main_args(args) -> int:
    if args.merge:
        result = merge_results([json.loads(Path(f).read_text()) for f in args.merge])
        print(markdown(result))
        for path in write_outputs(result, Path(args.out or ".")):
            print(f"wrote {path}", file=sys.stderr)
        return 0
    device = resolve_device(args.device)
    if args.quick:
        configs, frames, reps, cpu_frames, max_warmup = QUICK_CONFIGS, 1, 1, 1, QUICK_MAX_WARMUP
    else:
        configs = [tuple(int(v) for v in c.split(",")) for c in args.config] if args.config else CONFIGS
        frames, reps, cpu_frames, max_warmup = args.frames, args.reps, args.cpu_frames, MAX_WARMUP_FRAMES
    modes = tuple(m for m in MODES if m in args.mode) if args.mode else MODES
    result = run(device, frames, reps, configs, cpu_frames, modes, 1 if args.quick else args.cpu_jobs, max_warmup,
                 progress=lambda s: print(s, file=sys.stderr))
    print(markdown(result))
    if args.out:
        for path in write_outputs(result, Path(args.out)):
            print(f"wrote {path}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return main_args(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
