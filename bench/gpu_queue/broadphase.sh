#!/usr/bin/env bash
# broadphase: the CPU broad phase's thread scaling on the GPU machine's cores (issue 10 goal: 10,000 bodies,
# 16 threads vs 1 >= 6x). broadphase_bench times BroadPhase.run (numba prange loops, sim/broadphase_kernels.py)
# at 1, 2, 4, 8, 16 threads for 10,000 and 200 bodies (teapot_rain's count) and checks that every thread count
# gives the same flags, pairs and compacted arrays as 1 thread. CPU only: no GPU work.
# Needs: repo root of a main checkout (commit 5c85207 or later), numba + llvmlite importable (cp312 wheels).
# Expected wall time: ~30-60 s (the first call compiles the kernels into __pycache__: ~10-30 s; then ~10 s).
# Prints: numba version / threading layer / cores, the compile time, the Markdown table (median ms, p90,
# speed-up vs 1 thread per body count), and writes broadphase_scaling.{json,md} to $OUT (or /tmp).
set -euo pipefail
export PYTHONPATH=$PWD:/root/site
DEST=${OUT:-/tmp}
python - <<'PY'
import os, time
import numba
print("numba", numba.__version__, "threads", numba.config.NUMBA_NUM_THREADS, "cpus", os.cpu_count(), flush=True)
t0 = time.time()
from hetfluid_ros.sim import broadphase
broadphase.warm_up()
print(f"broad-phase kernels compiled/loaded in {time.time() - t0:.1f} s; threading layer {numba.threading_layer()}",
      flush=True)
PY
python -m hetfluid_ros.bench.broadphase_bench --threads 1 --threads 2 --threads 4 --threads 8 --threads 16 \
    --bodies 10000 --bodies 200 --repetitions 200 \
    --json "$DEST/broadphase_scaling.json" --markdown "$DEST/broadphase_scaling.md"
