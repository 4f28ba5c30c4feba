"""Fluid-only throughput: particle-steps per second of our solver, and of Warp's example_sph.

Both run on the same device in the same process at (about) the same particle count. Compile
time is excluded (one warm-up frame each) and the device is synchronised before the clock stops.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from ..sim.config import SolverConfig
from ..sim.model import ModelBuilder
from ..sim.world import World


def build_block(particles: int, device: str, spacing: float = 0.01, graph_capture: str = "on"):
    """A resting-then-collapsing fluid block (2:1:1) in a tank twice its length: ~``particles``."""
    side = spacing * (particles / 2.0) ** (1.0 / 3.0)
    cfg = SolverConfig(spacing=spacing, viscosity=0.5, graph_capture=graph_capture)
    b = ModelBuilder(cfg)
    b.add_fluid_box((0, 0, 0), (2 * side, side, side))
    b.add_tank((0, 0, 0), (4 * side, side, 2 * side), name="tank")
    return b.finalize(device)


def _timed_frames(step, frames: int | None, min_wall: float, device: str) -> tuple[int, float, float]:
    """(frames run, wall [s], process CPU [s]): ``frames`` calls of step(), or (frames None) calls
    until ``min_wall``. On the CPU device (Warp runs kernels on the calling thread) the process CPU
    time is the wall time of an idle machine, so it is the figure to compare on a shared one."""
    wp.synchronize_device(device)
    done, t0, c0 = 0, time.perf_counter(), time.process_time()
    while (done < frames) if frames is not None else (done == 0 or time.perf_counter() - t0 < min_wall):
        step()
        done += 1
        if frames is None:
            wp.synchronize_device(device)
    wp.synchronize_device(device)
    return done, time.perf_counter() - t0, time.process_time() - c0


def _rates(particles: int, frames: int, steps: int, wall: float, cpu: float) -> dict:
    return {"frames": frames, "substeps": steps, "wall_s": wall, "process_cpu_s": cpu, "steps_per_s": steps / wall,
            "step_latency_ms": 1e3 * wall / steps, "particle_steps_per_s": particles * steps / wall,
            "particle_steps_per_cpu_s": particles * steps / cpu}


def measure_ours(particles: int, device: str, frames: int | None, min_wall: float = 0.5,
                 graph_capture: str = "on") -> dict:
    model = build_block(particles, device, graph_capture=graph_capture)
    world = World(model)
    world.step_frame()  # compiles kernels, sizes the hash grid
    steps0 = world.substeps_total
    done, wall, cpu = _timed_frames(world.step_frame, frames, min_wall, device)
    steps = world.substeps_total - steps0
    return {"fluid_particles": model.fluid_count, "boundary_particles": model.boundary_count,
            **_rates(model.fluid_count, done, steps, wall, cpu)}


def measure_warp_example(particles: int, device: str, frames: int | None, min_wall: float = 0.5) -> dict:
    """Warp's own example_sph, with its smoothing length rescaled to reach ``particles``."""
    from warp.examples.core import example_sph as ex

    with wp.ScopedDevice(device):
        e = ex.Example(stage_path=None)
        h = e.smoothing_length * (e.n / particles) ** (1.0 / 3.0)
        # re-derive the example's own size-dependent settings for the new smoothing length
        e.smoothing_length = h
        e.particle_mass = 0.01 * h**3
        e.dt = 0.01 * h
        e.n = int(e.height * (e.width / 4.0) * (e.height / 4.0) / h**3)
        e.sim_step_to_frame_ratio = int(32 / h)
        e.density_normalization = (315.0 * e.particle_mass) / (64.0 * np.pi * h**9)
        e.pressure_normalization = -(45.0 * e.particle_mass) / (np.pi * h**6)
        e.viscous_normalization = (45.0 * e.dynamic_visc * e.particle_mass) / (np.pi * h**6)
        e.x = wp.empty(e.n, dtype=wp.vec3)
        e.v = wp.zeros(e.n, dtype=wp.vec3)
        e.rho = wp.zeros(e.n, dtype=float)
        e.a = wp.zeros(e.n, dtype=wp.vec3)
        wp.launch(ex.initialize_particles, e.n, [e.x, h, e.width, e.height, e.length])
        grid = int(e.height / (4.0 * h))
        e.grid = wp.HashGrid(grid, grid, grid)
        e.step()  # warm-up / compile
        done, wall, cpu = _timed_frames(e.step, frames, min_wall, device)
    return {"fluid_particles": e.n, **_rates(e.n, done, done * e.sim_step_to_frame_ratio, wall, cpu)}


def run(particles: int, device: str, frames: int, compare_example: bool) -> dict:
    out = {"suite": "perf", "device": str(wp.get_device(device)), "device_name": wp.get_device(device).name,
           "requested_particles": particles, "ours": measure_ours(particles, device, frames)}
    if compare_example:
        out["warp_example_sph"] = measure_warp_example(particles, device, max(1, frames // 4))
        out["ratio_vs_example"] = (out["ours"]["particle_steps_per_s"]
                                   / out["warp_example_sph"]["particle_steps_per_s"])
    return out
