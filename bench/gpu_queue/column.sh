#!/usr/bin/env bash
# column: dam-break residual column height vs Martin & Moyce 1952 (and the KO96 front) at 2x finer
# resolution, a/36 (31104 particles), with the scene's single wall term and with lattice walls.
# docs/dam_break.md has the CPU series a/12 / a/18 / a/24 (single term 0.068 / 0.058 / 0.049).
# Run from the repo root of a main checkout (column branch landed, ac6bd79 or later) with warp installed.
# Expected wall time: ~2-3 min on an H100 (two runs of 0.35 s simulated, plus the first CUDA compile).
# Prints one JSON line per run: wall_pressure, particles, column RMS (SPH wall surface and top particle),
# H at tau = 1 / 1.5 / 2 (MM52: 0.80 / 0.66 / 0.50), front RMS/max vs KO96, wall seconds.
set -euo pipefail
export PYTHONPATH=$PWD:/root/site
PY=${PYTHON:-python3}
$PY - <<'PY'
import json, time
import numpy as np
import warp as wp
from hetfluid_ros.bench.validate import DAM_A, case_dam_break
print("device:", wp.get_device("cuda:0").name, flush=True)
for mode in ("none", "lattice"):
    t0 = time.time()
    r = case_dam_break("cuda:0", progress=False, overrides={"spacing": DAM_A / 36, "wall_pressure": mode})
    h = np.array(r["column_height"])
    print(json.dumps({"case": "dam_break", "spacing": "a/36", "wall_pressure": mode, "particles": r["particles"],
                      "column_rms": round(r["column_height_rms_error_mm52"], 4),
                      "column_top_particle_rms": round(r["column_top_particle_rms_error_mm52"], 4),
                      "H_tau_1_1.5_2": [round(float(np.interp(t, h[:, 0], h[:, 1])), 3) for t in (1.0, 1.5, 2.0)],
                      "front_rms": round(r["front_rms_error_ko96"], 4), "front_max": round(r["front_max_error_ko96"], 4),
                      "wall_s": round(time.time() - t0, 1)}), flush=True)
PY
