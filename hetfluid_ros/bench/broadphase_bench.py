"""Broad-phase benchmark on a teapot-rain-like scene (CPU only, no GPU needed).

A block of ~100k fluid particles sits in an open tank (floor and four walls as static AABBs);
10,000 small bodies (AABBs 6-12 cm wide, 76 spheres each like the paper's teapot) are
scattered at random over the tank, from inside the fluid up to ``--rain-top``. The benchmark times
:meth:`BroadPhase.run` for each thread count (after a warm-up) and, separately, building the
fluid occupancy from the particle positions; it reports median and p90 wall time per call.
The thread counts take turns in short blocks, so they see the same machine load; the load
average is reported too, since other processes on a shared machine change every timing.

    python -m hetfluid_ros.bench.broadphase_bench [--bodies 10000] [--rain-top 20] [--threads N] [--json F]
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import platform
import time

import numpy as np

from hetfluid_ros.sim.broadphase import FLAG_BODY, FLAG_FLUID, FLAG_STATIC, BroadPhase, FluidOccupancy

SPACING = 0.04  # fluid particle spacing [m]
KERNEL_RADIUS = 2.0 * SPACING  # [m]
FLUID_LO, FLUID_HI = np.array([-1.2, -1.2, 0.0]), np.array([1.2, 1.2, 1.08])  # ~100k particles
TANK_HALF_WIDTH, TANK_HEIGHT, WALL_THICKNESS = 2.0, 6.5, 0.1  # [m]
RAIN_BOTTOM = 0.5  # lowest body centre [m]; the fluid surface is at 1.08 m
BODY_HALF_EXTENT = (0.03, 0.06)  # per-axis AABB half widths of the bodies [m]
SPHERES_PER_BODY = 76  # the paper's teapot
SUBSTEP_DT, FALL_SPEED = 1.0 / 600.0, 6.0  # margin = speed * dt [m]
BLOCK = 20  # timed calls per turn when configurations alternate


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


def time_calls(calls: list, repetitions: int, warmup: int) -> np.ndarray:
    """Wall time [s] of each call, ``repetitions`` times after ``warmup`` untimed calls each:
    (repetitions, len(calls)).

    The calls take turns in blocks of BLOCK timed calls (each block after two untimed ones,
    to wake a thread pool), so a load change on a shared machine affects them alike while
    each block still runs in a steady state.
    """
    for call in calls:
        for _ in range(warmup):
            call()
    times = np.empty((repetitions, len(calls)))
    for first in range(0, repetitions, BLOCK):
        for c, call in enumerate(calls):
            call(), call()
            for k in range(first, min(first + BLOCK, repetitions)):
                start = time.perf_counter()
                call()
                times[k, c] = time.perf_counter() - start
    return times


def summary(times: np.ndarray) -> dict:
    return {"median_ms": 1e3 * float(np.median(times)), "p90_ms": 1e3 * float(np.percentile(times, 90))}


def run_benchmark(bodies: int, rain_top: float, thread_counts: list[int], repetitions: int, warmup: int,
                  seed: int) -> dict:
    rng = np.random.default_rng(seed)
    particles = fluid_block()
    body_lo, body_hi = raining_bodies(bodies, rain_top, rng)
    static_lo, static_hi = static_boxes()
    spheres = np.full(bodies, SPHERES_PER_BODY)

    def build_occupancy():
        return FluidOccupancy.from_positions(particles, 4.0 * KERNEL_RADIUS, padding=KERNEL_RADIUS)

    fluid = build_occupancy()
    report = {
        "machine": {"processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
                    "python": platform.python_version(), "numpy": np.__version__,
                    "load_average_1min": os.getloadavg()[0]},
        "scene": {"bodies": bodies, "rain_top_m": rain_top, "fluid_particles": len(particles),
                  "static_boxes": len(static_lo),
                  "occupied_cells": fluid.occupied_cell_count, "cell_size_m": fluid.cell_size,
                  "margin_m": FALL_SPEED * SUBSTEP_DT},
        "repetitions": repetitions,
        "occupancy_build": summary(time_calls([build_occupancy], repetitions, warmup)[:, 0]),
        "broad_phase": {},
    }
    with contextlib.ExitStack() as stack:
        phases = [stack.enter_context(BroadPhase(threads=t, margin=FALL_SPEED * SUBSTEP_DT)) for t in thread_counts]
        calls = [functools.partial(phase.run, body_lo, body_hi, fluid, static_lo, static_hi, spheres)
                 for phase in phases]
        times = time_calls(calls, repetitions, warmup)
        for column, (threads, call) in enumerate(zip(thread_counts, calls)):
            report["broad_phase"][str(threads)] = {**summary(times[:, column]), **_counts(call())}
    return report


def _counts(result) -> dict:
    flagged = {name: int(np.count_nonzero(result.flags & flag))
               for name, flag in (("fluid_flagged", FLAG_FLUID), ("body_flagged", FLAG_BODY),
                                  ("static_flagged", FLAG_STATIC))}
    return {"active_bodies": len(result.active), "active_spheres": result.total_active_spheres,
            "pairs": len(result.pairs), **flagged}


def print_table(report: dict) -> None:
    machine, scene = report["machine"], report["scene"]
    print(f"machine: {machine['processor']}, {machine['cpu_count']} CPUs, numpy {machine['numpy']}, "
          f"load average {machine['load_average_1min']:.2f} at start")
    print(f"scene: {scene['bodies']} bodies up to {scene['rain_top_m']:g} m, "
          f"{scene['fluid_particles']} fluid particles ({scene['occupied_cells']} occupied cells of "
          f"{scene['cell_size_m']:.2f} m), "
          f"{scene['static_boxes']} static boxes, margin {scene['margin_m'] * 1e3:.0f} mm")
    occupancy = report["occupancy_build"]
    print(f"occupancy build from positions: median {occupancy['median_ms']:.2f} ms, "
          f"p90 {occupancy['p90_ms']:.2f} ms")
    print(f"{'threads':>7} {'median ms':>10} {'p90 ms':>8} {'active':>7} {'spheres':>8} {'pairs':>6} "
          f"{'fluid':>6} {'body':>6} {'static':>6}")
    for threads, row in report["broad_phase"].items():
        print(f"{threads:>7} {row['median_ms']:>10.2f} {row['p90_ms']:>8.2f} {row['active_bodies']:>7} "
              f"{row['active_spheres']:>8} {row['pairs']:>6} {row['fluid_flagged']:>6} "
              f"{row['body_flagged']:>6} {row['static_flagged']:>6}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bodies", type=int, default=10000, help="number of dynamic bodies")
    parser.add_argument("--rain-top", type=float, default=20.0,
                        help="highest body centre [m]; lower packs the bodies closer (more pairs)")
    parser.add_argument("--threads", type=int, action="append",
                        help="thread count to time (repeatable; default: 1 and 2)")
    parser.add_argument("--repetitions", type=int, default=200, help="timed calls per configuration")
    parser.add_argument("--warmup", type=int, default=10, help="untimed calls before timing")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the body placement")
    parser.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    args = parser.parse_args(argv)
    if args.bodies < 0 or args.repetitions < 1 or args.warmup < 0:
        parser.error("--bodies and --warmup must be >= 0, --repetitions >= 1")
    if not args.rain_top > RAIN_BOTTOM:
        parser.error(f"--rain-top must exceed {RAIN_BOTTOM} m")
    thread_counts = args.threads or [1, 2]
    if min(thread_counts) < 1:
        parser.error("--threads must be >= 1")
    report = run_benchmark(args.bodies, args.rain_top, thread_counts, args.repetitions, args.warmup, args.seed)
    print_table(report)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
