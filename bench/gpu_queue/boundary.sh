#!/usr/bin/env bash
# boundary: lattice walls with a pressure of their own (wall_pressure: lattice, sim/boundary.py) against
# Akinci's single wall term (wall_pressure: none, the default), on the GPU:
#  1. impact_pressure (Lobovsky 2014, P1/P3/P4, the scene's delta-SPH 0.1) at H/30 (default) and H/60;
#  2. the hydrostatic Tait column at the default resolution (dx = 0.1/15, 1.5 s).
# Run from the repo root of a main checkout (boundary branch landed) with warp installed.
# Expected wall time: ~3 min on an H100 (plus the first CUDA compile of the solver kernels).
# Prints one JSON line per run: its settings, per-sensor peak / peak time / post-impact mean and their
# errors, or the hydrostatic figures; wall seconds.
set -euo pipefail
export PYTHONPATH=$PWD:/root/site
python - <<'PY'
import json, time
import warp as wp
from hetfluid_ros.bench.validate import case_hydrostatic
from hetfluid_ros.bench.validate_impact import case_impact_pressure, H
print("device:", wp.get_device("cuda:0").name, flush=True)
for mode in ("none", "lattice"):
    t0 = time.time()
    f = case_hydrostatic("cuda:0", quick=False, progress=False, overrides={"wall_pressure": mode})
    print(json.dumps({"case": "hydrostatic", "wall_pressure": mode, "wall_s": round(time.time() - t0, 1),
                      **{k: round(f[k], 4) for k in ("pressure_error_max", "pressure_error_mean", "pressure_bias_mean",
                                                      "density_error_mean", "floor_force_error", "tank_load_error",
                                                      "mueller_slope_error")}}), flush=True)
keep = ("peak", "peak_time", "mean_3_6", "noise_std", "peak_error", "peak_time_error", "mean_error")
for spacing in (H / 30, H / 60):
    for mode in ("none", "lattice"):
        t0 = time.time()
        r = case_impact_pressure("cuda:0", progress=False, overrides={"spacing": spacing, "wall_pressure": mode})
        print(json.dumps({"case": "impact_pressure", "spacing": round(spacing, 5), "wall_pressure": mode,
                          "particles": r["particles"], "wall_s": round(time.time() - t0, 1),
                          "max_peak_error": round(r["max_peak_error"], 4), "max_mean_error": round(r["max_mean_error"], 4),
                          **{n: {k: round(v, 4) for k, v in s.items() if k in keep} for n, s in r["sensors"].items()}}),
              flush=True)
PY
