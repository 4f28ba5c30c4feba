#!/usr/bin/env bash
# rigid (issue 8): the default-size `stack` validation case on the GPU, which the shared CPU cannot afford:
# the nested `stack` scene for 10 s, plus the aligned (sphere-on-sphere) stack with friction 0.5 (must hold
# within 2 deg) and friction 0 (must slide > 2 mm: the negative control), 10 s each.
# (restitution's 12 body landings and the incline's 5 runs were measured at default size on the CPU.)
# Run from the repo root of a main checkout with warp installed. Expected wall time: 2-3 min on an H100;
# cut at 170 s by `timeout` (then it prints "TIMEOUT" and no figures). Prints the case's JSON line
# (max_tilt_deg, aligned_max_tilt_deg, aligned_mu0_max_lateral_drift, passed) and the wall time.
set -uo pipefail
export PYTHONPATH=$PWD:/root/site
python -c "import warp as wp; wp.init(); print('device:', wp.get_device('cuda:0').name)"
t0=$(date +%s)
timeout 170 python -m hetfluid_ros.bench.cli validate --case stack --device cuda:0 --json /tmp/rigid_gpu_stack.json \
  | grep -E '^stack:' || echo "TIMEOUT or failure: stack"
echo "wall $(( $(date +%s) - t0 )) s"
