#!/usr/bin/env bash
# pareto: run time against error on the GPU (issue 8 section 2). Two sweeps through
# `hetfluid-bench pareto`, each capped with --max-wall (no new run starts after it; the JSON lists the
# runs not reached) and a hard timeout:
#   1. size 'default' (the same settings as the committed CPU sweep, so the README table can give the
#      GPU cost of each setting): dam_break, hydrostatic, impact_pressure (if landed), floating_box,
#      restitution; ladders first, then the one-factor runs;
#   2. size 'fine' (ladders to a/36, dx 0.005 m, H/60, 0.01 m): as far as 30 s reach (dam break first).
# Run from the repo root of a main checkout with warp installed (matplotlib optional: without it the
# PNGs come from the built-in plotter; redraw them on the dev machine with the last command).
# Expected wall time: ~3 min on an H100 (kernel compile ~30-60 s, then ~80 s + ~30 s of runs;
# hard limits 140 s + 50 s).
# Prints one line per run (error, wall-s and CPU-s per simulated second) and the error-budget table.
# Writes bench/results/pareto/gpu/{pareto_gpu.json,pareto_*_gpu.png} and bench/results/pareto/gpu_fine/ (commit both).
set -uo pipefail
export PYTHONPATH=$PWD:/root/site
PY=${PYTHON:-python}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true
timeout 140 $PY -m hetfluid_ros.bench.cli pareto --device cuda:0 --size default --max-wall 80 \
    --out bench/results/pareto/gpu --json bench/results/pareto/gpu/pareto_gpu.json 2>&1 | grep -v '^Module ' || true
timeout 50 $PY -m hetfluid_ros.bench.cli pareto --device cuda:0 --size fine --max-wall 30 \
    --out bench/results/pareto/gpu_fine --json bench/results/pareto/gpu_fine/pareto_gpu.json 2>&1 | grep -v '^Module ' || true
# the figures again from the JSON (a run cut by the timeout wrote none), then the README's table
for d in gpu gpu_fine; do
    [ -f bench/results/pareto/$d/pareto_gpu.json ] && $PY -m hetfluid_ros.bench.cli pareto --device cpu \
        --from-json bench/results/pareto/$d/pareto_gpu.json --out bench/results/pareto/$d 2>&1 | grep '^figure' || true
done
$PY -m hetfluid_ros.bench.cli pareto --device cpu --from-json bench/results/pareto/cpu/pareto_cpu.json \
    --from-json bench/results/pareto/gpu/pareto_gpu.json 2>&1 | grep '^|' || true
