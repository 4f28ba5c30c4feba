#!/usr/bin/env bash
# dsph: impact_pressure (Lobovsky 2014, P1/P3/P4) convergence on the GPU: spacing H/15 (coarse), H/30
# (default), H/60 (2x finer), density diffusion off (the default) and delta = 0.1 at H/30 and H/60.
# Then fluid-only throughput (M particle-steps/s, a 100k-particle collapsing block) with density
# diffusion off and on: the cost of the continuity/diffusion passes.
# Run from the repo root of a main checkout with warp installed. Expected wall time: ~3 min on an H100
# (plus the first CUDA compile of the solver kernels on a fresh machine).
# Prints one JSON line per run: spacing, density_diffusion, per sensor peak p*, peak t*, arrival t*,
# mean p* over t* in [3, 6], their errors against the experiment, noise std, wall seconds.
set -euo pipefail
export PYTHONPATH=$PWD:/root/site
python - <<'PY'
import json, time
import warp as wp
from hetfluid_ros.bench.validate_impact import case_impact_pressure, H
print("device:", wp.get_device("cuda:0").name)
for spacing, delta in ((H / 15, 0.0), (H / 30, 0.0), (H / 60, 0.0), (H / 30, 0.1), (H / 60, 0.1)):
    t0 = time.time()
    r = case_impact_pressure("cuda:0", progress=False, overrides={"spacing": spacing, "density_diffusion": delta})
    keep = ("peak", "peak_time", "arrival_time", "mean_3_6", "noise_std", "zero_fraction", "peak_error",
            "peak_time_error", "arrival_time_error", "mean_error")
    out = {"spacing": round(spacing, 5), "density_diffusion": delta, "particles": r["particles"],
           "wall_s": round(time.time() - t0, 1),
           **{n: {k: round(v, 4) for k, v in s.items() if k in keep} for n, s in r["sensors"].items()}}
    print(json.dumps(out), flush=True)

from hetfluid_ros.sim.config import SolverConfig
from hetfluid_ros.sim.model import ModelBuilder
from hetfluid_ros.sim.world import World
for delta in (0.0, 0.1):
    dx, side = 0.01, 0.01 * (100000 / 2.0) ** (1 / 3)
    b = ModelBuilder(SolverConfig(spacing=dx, viscosity=0.5, density_diffusion=delta))
    b.add_fluid_box((0, 0, 0), (2 * side, side, side))
    b.add_tank((0, 0, 0), (4 * side, side, 2 * side), name="tank")
    world = World(b.finalize("cuda:0"))
    world.step_frame()
    wp.synchronize_device("cuda:0")
    s0, t0 = world.substeps_total, time.perf_counter()
    for _ in range(20):
        world.step_frame()
    wp.synchronize_device("cuda:0")
    rate = (world.substeps_total - s0) * world.state.count / (time.perf_counter() - t0)
    print(json.dumps({"throughput_density_diffusion": delta, "particles": world.state.count,
                      "M_particle_steps_per_s": round(rate / 1e6, 2)}), flush=True)
PY
