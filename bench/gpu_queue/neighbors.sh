#!/usr/bin/env bash
# neighbors (issue 10, fluid throughput): fluid-only particle-steps/s at 1e5, 1e6 and 4e6 beside Warp's
# example_sph (same process), for main before the neighbour list (75d497f) and HEAD, on one card; then, on
# HEAD, the step cost on a late-time (1 s) mixed 1M-particle state as it is, sorted by cell and shuffled
# (is a cell reorder worth it?).
# Run from the repo root of a main checkout with warp installed. Expected wall time: ~2.5 min on an H100
# (CUDA compilation of both versions included). Without git here, the base row is skipped: compare HEAD
# with the committed H100 figure (README: 267 M particle-steps/s at 0.99 M, 0.51x example_sph).
set -u
nvidia-smi --query-gpu=name --format=csv,noheader || true
O=${OUT:-/tmp}/neighbors; mkdir -p $O; HEAD_DIR=$PWD; BASE=/tmp/neighbors_base
PY=${PYTHON:-python3}; N=${NEIGHBORS_N:-1e5,1e6,4e6}; DEV=${NEIGHBORS_DEVICE:-cuda:0}
rm -rf $BASE; mkdir -p $BASE
thr() { (cd $1 && PYTHONPATH=$1:/root/site timeout $3 $PY -m hetfluid_ros.bench.throughput --device $DEV --particles $N \
  --min-wall 0.3 --json $O/throughput_$2.json 2>&1 | grep -E "^N=|^\|" | sed "s/^/$2 /"); }
if [ -d $HEAD_DIR/.device_lead/old/75d497f ]; then BASE=$HEAD_DIR/.device_lead/old/75d497f; thr $BASE base 75; else
  echo "base: no git here, skipped"; fi
thr $HEAD_DIR head 75
cat > $O/reorder.py <<'EOF'
"""Step cost of one 1M-particle block after 1 s (mixed): as it is, sorted by cell, shuffled."""
import sys, time, numpy as np, warp as wp
wp.config.quiet = True
from hetfluid_ros.bench.perf import build_block
from hetfluid_ros.sim.world import World
dev, n = sys.argv[1], int(float(sys.argv[2]))
w = World(build_block(n, dev))
t0 = time.perf_counter()
while w.time < 1.0 and time.perf_counter() - t0 < 25:
    w.step_frame()
print(f"late state: t = {w.time:.2f} s after {w.substeps_total} steps, {w.state.count} particles", flush=True)
x, v = w.positions().astype(np.float64), w.velocities().astype(np.float64)
c = np.floor(x / w.model.h).astype(np.int64)
for name, o in [("as is", np.arange(len(x))), ("cell sorted", np.lexsort((c[:, 0], c[:, 1], c[:, 2]))),
                ("shuffled", np.random.default_rng(0).permutation(len(x)))]:
    w._replace_state(x[o], v[o]); w.step_frame()
    wp.synchronize_device(dev); s0, t = w.substeps_total, time.perf_counter()
    for _ in range(3):
        w.step_frame()
    wp.synchronize_device(dev)
    st = w.substeps_total - s0
    print(f"{name:12s}: {1e3 * (time.perf_counter() - t) / st:.3f} ms/step over {st} steps", flush=True)
EOF
(cd $HEAD_DIR && PYTHONPATH=$HEAD_DIR:/root/site timeout 60 $PY $O/reorder.py $DEV ${NEIGHBORS_REORDER_N:-1e6} 2>&1 \
  | grep -E "late state|ms/step")
