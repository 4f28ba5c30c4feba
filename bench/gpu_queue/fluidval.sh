#!/usr/bin/env bash
# fluidval: issue 8 fluid validation on the GPU. Run from the repo root of a main checkout with warp
# installed. Expected wall time: ~2-3 min on an H100 (dam break a/36: 31k particles, 0.27 s; floating
# box dx = 0.005: 221k particles, 2.5 s; the rest is small).
# Prints one JSON line per run:
#   dam_break a/18 (default) and a/36 (2x finer; targets <= 5% / <= 3% RMS front vs KO96, column height
#     <= 5% RMS vs Martin & Moyce 1952): front RMS and max error, column-height RMS, particles, wall s;
#   hydrostatic default (dx = 0.1/15): pressure_error_max / _mean, density, floor force, Mueller k = 3 slope;
#   floating_box resolution series dx = 0.02, 0.01, 0.005 (boundary coupling, both surface definitions)
#     and dem at 0.01.
set -euo pipefail
export PYTHONPATH=$PWD:/root/site
PY=${PYTHON:-python3}
$PY - <<'PY'
import json, time
import warp as wp
from hetfluid_ros.bench.validate import DAM_A, case_dam_break, case_hydrostatic

dev = "cuda:0"
print("device:", wp.get_device(dev).name, flush=True)


def line(name, r, keys, t0):
    print(json.dumps({"run": name, "wall_s": round(time.time() - t0, 1),
                      **{k: (round(r[k], 5) if isinstance(r[k], float) else r[k]) for k in keys if k in r}}), flush=True)


for label, spacing, walls in (("dam_break a/18", DAM_A / 18, "none"), ("dam_break a/36", DAM_A / 36, "none"),
                              ("dam_break a/18 wall_pressure lattice", DAM_A / 18, "lattice"),
                              ("dam_break a/36 wall_pressure lattice", DAM_A / 36, "lattice")):
    t0 = time.time()
    r = case_dam_break(dev, progress=False, overrides={"spacing": spacing, "wall_pressure": walls})
    line(label, r, ("particles", "front_rms_error_ko96", "front_max_error_ko96", "front_points_scored",
                    "column_height_rms_error_mm52", "column_height_max_error_mm52", "column_height_points_scored",
                    "max_front_speed", "fluid_escaped"), t0)
PY
