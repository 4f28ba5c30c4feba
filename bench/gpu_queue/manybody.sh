#!/usr/bin/env bash
# manybody (issue 10, goal row 2): heterogeneous / gpu_all on the 10,000-body many_bodies scene, cuda:0.
# Run from the repo root of a main checkout (at or after the commit that adds hetfluid_ros/bench/
# many_bodies_bench.py) with warp installed (numba too, if broadphase.py uses it by then).
# Expected wall time: ~2 to 2.5 min on an H100: two worlds of 10,000 bodies (80,000 spheres, 4,500 fluid
# particles) built (~10 s each), each warmed up 13 frames until the bed of 2,500 sleeps (~0.22 s), then
# 5 alternating timed frames per mode; plus ~1 min of CUDA compilation on a fresh machine.
# Prints per repetition the IPS of each mode (stderr), then the Markdown table: median IPS per mode,
# realtime factor, the fractions of the bodies active (narrow phase) / flying free / asleep / flagged,
# broad-phase ms per window, the ratio heterogeneous / gpu_all, and the max pose difference between
# the two worlds (within float64 rounding on CUDA). JSON and Markdown land in $OUT/manybody.
set -u
nvidia-smi --query-gpu=name --format=csv,noheader
O=${OUT:-/tmp}/manybody; mkdir -p "$O"
start=$(date +%s)
timeout 170 python3 -m hetfluid_ros.bench.cli many_bodies --device cuda:0 --bodies 10000 --frames 1 --reps 3 \
  --out "$O" 2>&1 | grep -v "^Module "
echo "manybody: rc ${PIPESTATUS[0]} in $(( $(date +%s) - start )) s"
