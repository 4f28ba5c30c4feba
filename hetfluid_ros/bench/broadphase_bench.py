"""Broad-phase benchmark and thread scaling on a teapot-rain-like scene (CPU only, no GPU needed).

A block of ~100k fluid particles sits in an open tank (floor and four walls as static AABBs);
small bodies (AABBs 6-12 cm wide, 76 spheres each like the paper's teapot) are scattered at
random over the tank, from inside the fluid up to ``--rain-top``: 10,000 of them (issue 10's
scaling figure) and 200 (teapot_rain's count). For each body count the benchmark times
:meth:`BroadPhase.run` at 1, 2, 4, 8 and 16 threads (the counts above the cores numba sees are
dropped, and the report says so), after a warm-up, and reports the median and p90 wall time per
call and the speed-up of the median against one thread; it also times building the fluid
occupancy from the particle positions. The thread counts take turns in short blocks, so they
see the same machine load; the load average before and after is reported, since other
processes on a shared machine change every timing. The machine is named by CPU model and cores.

    python -m hetfluid_ros.bench.broadphase_bench [--bodies 10000 --bodies 200] [--threads N ...]
        [--json F] [--markdown F]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import time

import numba
import numpy as np

from hetfluid_ros.sim.broadphase import (FLAG_BODY, FLAG_FLUID, FLAG_STATIC, MIN_BODIES_PER_THREAD, BroadPhase,
                                         FluidOccupancy)
from hetfluid_ros.sim.broadphase_kernels import core_count

SPACING = 0.04  # fluid particle spacing [m]
KERNEL_RADIUS = 2.0 * SPACING  # [m]
FLUID_LO, FLUID_HI = np.array([-1.2, -1.2, 0.0]), np.array([1.2, 1.2, 1.08])  # ~100k particles
TANK_HALF_WIDTH, TANK_HEIGHT, WALL_THICKNESS = 2.0, 6.5, 0.1  # [m]
RAIN_BOTTOM = 0.5  # lowest body centre [m]; the fluid surface is at 1.08 m
BODY_HALF_EXTENT = (0.03, 0.06)  # per-axis AABB half widths of the bodies [m]
SPHERES_PER_BODY = 76  # the paper's teapot
SUBSTEP_DT, FALL_SPEED = 1.0 / 600.0, 6.0  # margin = speed * dt [m]
BLOCK = 20  # timed calls per turn when configurations alternate
DEFAULT_BODIES = (10000, 200)  # issue 10's scaling figure; teapot_rain's body count
DEFAULT_THREADS = (1, 2, 4, 8, 16)
STAGES = ("tests", "pairs", "flags", "checks")  # BroadPhaseResult.stage_s


def fluid_block() -> np.ndarray:
    """Fluid particle positions on a lattice filling FLUID_LO..FLUID_HI: (n, 3) float32 [m]."""
    axes = [np.arange(lo + SPACING / 2, hi, SPACING) for lo, hi in zip(FLUID_LO, FLUID_HI)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1).astype(np.float32)


def static_boxes() -> tuple[np.ndarray, np.ndarray]:
    """Floor slab and four walls of the tank: two (5, 3) float64 arrays [m]."""
    w, t, h = TANK_HALF_WIDTH, WALL_THICKNESS, TANK_HEIGHT
    lo = [(-w - t, -w - t, -t), (-w - t, -w - t, 0.0), (w, -w - t, 0.0), (-w, -w - t, 0.0), (-w, w, 0.0)]
    hi = [(w + t, w + t, 0.0), (-w, w + t, h), (w + t, w + t, h), (w, -w, h), (w, w + t, h)]
    return np.array(lo), np.array(hi)


def raining_bodies(count: int, top: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """AABBs of ``count`` bodies with centres uniform over the tank between RAIN_BOTTOM and
    ``top`` [m] (some poke into the walls): two (count, 3) float64 arrays [m]."""
    w = TANK_HALF_WIDTH
    centre = rng.uniform([-w, -w, RAIN_BOTTOM], [w, w, top], size=(count, 3))
    half = rng.uniform(*BODY_HALF_EXTENT, size=(count, 3))
    return centre - half, centre + half


def time_calls(calls: list, repetitions: int, warmup: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall time [s] of each call, ``repetitions`` times after ``warmup`` untimed calls each:
    (repetitions, len(calls)), and the stages of each BroadPhase.run call (its ``stage_s``):
    (repetitions, len(calls), 4), zeros for other calls.

    The calls take turns in blocks of BLOCK timed calls (each block after two untimed ones,
    to wake the thread pool), so a load change on a shared machine affects them alike while
    each block still runs in a steady state.
    """
    for call in calls:
        for _ in range(warmup):
            call()
    times = np.empty((repetitions, len(calls)))
    stages = np.zeros((repetitions, len(calls), len(STAGES)))
    for first in range(0, repetitions, BLOCK):
        for c, call in enumerate(calls):
            call(), call()
            for k in range(first, min(first + BLOCK, repetitions)):
                start = time.perf_counter()
                result = call()
                times[k, c] = time.perf_counter() - start
                stages[k, c] = getattr(result, "stage_s", stages[k, c])
    return times, stages


def summary(times: np.ndarray) -> dict:
    return {"median_ms": 1e3 * float(np.median(times)), "p90_ms": 1e3 * float(np.percentile(times, 90))}


def machine() -> dict:
    """The CPU this runs on: model name, cores, and the threads numba may use."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu_model": model, "cpu_count": os.cpu_count(), "cores_available": cores,
            "numba_threads": core_count(), "numba_pool": numba.config.NUMBA_NUM_THREADS,
            "numba_threading_layer": _threading_layer(),
            "python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
            "load_average_1min": os.getloadavg()[0]}


def _threading_layer() -> str:
    try:
        return numba.threading_layer()
    except ValueError:  # no parallel function has run yet
        return "not yet chosen"


def run_scene(bodies: int, rain_top: float, thread_counts: list[int], repetitions: int, warmup: int,
              seed: int, particles: np.ndarray, fluid: FluidOccupancy) -> dict:
    """Time the broad phase of ``bodies`` bodies at each thread count."""
    rng = np.random.default_rng(seed)
    body_lo, body_hi = raining_bodies(bodies, rain_top, rng)
    static_lo, static_hi = static_boxes()
    spheres = np.full(bodies, SPHERES_PER_BODY)
    phases = [BroadPhase(threads=t, margin=FALL_SPEED * SUBSTEP_DT) for t in thread_counts]
    calls = [functools.partial(phase.run, body_lo, body_hi, fluid, static_lo, static_hi, spheres)
             for phase in phases]
    times, stages = time_calls(calls, repetitions, warmup)
    reference = calls[0]()
    rows = {}
    for column, (threads, call) in enumerate(zip(thread_counts, calls)):
        result = call()
        identical = all(np.array_equal(getattr(result, f), getattr(reference, f))
                        for f in ("flags", "active", "sphere_offset", "sphere_count", "pairs"))
        rows[str(threads)] = {**summary(times[:, column]), **_counts(result), "threads_used": result.threads,
                              "identical_to_1_thread": identical,
                              "stage_median_ms": dict(zip(STAGES, 1e3 * np.median(stages[:, column], axis=0)))}
    one = np.median(times[:, 0])
    for column, threads in enumerate(thread_counts):
        rows[str(threads)]["speedup_vs_1"] = float(one / np.median(times[:, column]))
    return {"bodies": bodies, "rain_top_m": rain_top, "static_boxes": len(static_lo),
            "margin_m": FALL_SPEED * SUBSTEP_DT, "broad_phase": rows}


def run_benchmark(body_counts: list[int], rain_top: float, thread_counts: list[int], repetitions: int,
                  warmup: int, seed: int) -> dict:
    cores = core_count()
    timed = [t for t in thread_counts if t <= cores] or [1]
    if 1 not in timed:
        timed = [1] + timed  # the speed-up's reference
    particles = fluid_block()

    def build_occupancy():
        return FluidOccupancy.from_positions(particles, 4.0 * KERNEL_RADIUS, padding=KERNEL_RADIUS)

    fluid = build_occupancy()
    report = {
        "machine": machine(),
        "threads_requested": list(thread_counts),
        "threads_timed": timed,
        "threads_dropped": [t for t in thread_counts if t > cores],
        "fluid": {"particles": len(particles), "occupied_cells": fluid.occupied_cell_count,
                  "cell_size_m": fluid.cell_size},
        "repetitions": repetitions,
        "occupancy_build": summary(time_calls([build_occupancy], repetitions, warmup)[0][:, 0]),
        "scenes": [run_scene(b, rain_top, timed, repetitions, warmup, seed, particles, fluid) for b in body_counts],
    }
    report["machine"]["numba_threading_layer"] = _threading_layer()
    report["machine"]["load_average_1min_at_end"] = os.getloadavg()[0]
    return report


def _counts(result) -> dict:
    flagged = {name: int(np.count_nonzero(result.flags & flag))
               for name, flag in (("fluid_flagged", FLAG_FLUID), ("body_flagged", FLAG_BODY),
                                  ("static_flagged", FLAG_STATIC))}
    return {"active_bodies": len(result.active), "active_spheres": result.total_active_spheres,
            "pairs": len(result.pairs), **flagged}


def markdown(report: dict) -> str:
    """The report as Markdown: the machine, then one table per body count."""
    m, fluid = report["machine"], report["fluid"]
    lines = [f"# Broad-phase thread scaling (`broadphase_bench`)", "",
             f"Machine: **{m['cpu_model']}**, {m['cpu_count']} CPUs ({m['cores_available']} available, "
             f"numba {m['numba']}: {m['numba_threads']} threads usable of a pool of {m['numba_pool']}, layer "
             f"{m['numba_threading_layer']}); "
             f"load average {m['load_average_1min']:.2f} at start, {m['load_average_1min_at_end']:.2f} at end "
             f"(other processes on a shared machine slow the runs with more threads most)."]
    if report["threads_dropped"]:
        lines.append(f"Thread counts {report['threads_dropped']} were not timed: this machine has "
                     f"{m['numba_threads']} cores for numba.")
    lines += ["", f"Fluid: {fluid['particles']} particles, {fluid['occupied_cells']} occupied cells of "
              f"{fluid['cell_size_m']:.2f} m; occupancy build from positions: median "
              f"{report['occupancy_build']['median_ms']:.2f} ms. Median and p90 of {report['repetitions']} "
              f"calls per thread count. 'ran on': threads the call used, at most one per "
              f"{MIN_BODIES_PER_THREAD} bodies (broadphase.MIN_BODIES_PER_THREAD).", ""]
    for scene in report["scenes"]:
        lines += [f"## {scene['bodies']} bodies (up to {scene['rain_top_m']:g} m, {scene['static_boxes']} static "
                  f"boxes, margin {scene['margin_m'] * 1e3:.0f} mm)", "",
                  "| threads | ran on | median ms | p90 ms | speed-up vs 1 | stages ms: tests / pairs / flags / checks "
                  "| active | pairs | fluid | body | static | same result as 1 thread |",
                  "|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---|"]
        for threads, row in scene["broad_phase"].items():
            stage = " / ".join(f"{row['stage_median_ms'][name]:.3f}" for name in STAGES)
            lines.append(f"| {threads} | {row['threads_used']} | {row['median_ms']:.3f} | {row['p90_ms']:.3f} | "
                         f"{row['speedup_vs_1']:.2f} | {stage} | "
                         f"{row['active_bodies']} | {row['pairs']} | {row['fluid_flagged']} | {row['body_flagged']} | "
                         f"{row['static_flagged']} | {'yes' if row['identical_to_1_thread'] else 'NO'} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bodies", type=int, action="append",
                        help=f"number of dynamic bodies (repeatable; default: {' and '.join(map(str, DEFAULT_BODIES))})")
    parser.add_argument("--rain-top", type=float, default=20.0,
                        help="highest body centre [m]; lower packs the bodies closer (more pairs)")
    parser.add_argument("--threads", type=int, action="append",
                        help=f"thread count to time (repeatable; default: {', '.join(map(str, DEFAULT_THREADS))}, "
                             "each up to the cores present)")
    parser.add_argument("--repetitions", type=int, default=200, help="timed calls per configuration")
    parser.add_argument("--warmup", type=int, default=10, help="untimed calls before timing")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the body placement")
    parser.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    parser.add_argument("--markdown", metavar="FILE", help="also write the report as Markdown")
    args = parser.parse_args(argv)
    bodies = args.bodies or list(DEFAULT_BODIES)
    if min(bodies) < 0 or args.repetitions < 1 or args.warmup < 0:
        parser.error("--bodies and --warmup must be >= 0, --repetitions >= 1")
    if not args.rain_top > RAIN_BOTTOM:
        parser.error(f"--rain-top must exceed {RAIN_BOTTOM} m")
    thread_counts = args.threads or list(DEFAULT_THREADS)
    if min(thread_counts) < 1:
        parser.error("--threads must be >= 1")
    report = run_benchmark(bodies, args.rain_top, thread_counts, args.repetitions, args.warmup, args.seed)
    text = markdown(report)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
