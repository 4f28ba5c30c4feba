# thr (issue 10): fluid-only throughput at HEAD on cuda:0, 1e4..4e6 beside example_sph (same process), with the
# direct-launch latency beside the captured graphs up to 1e5. ~70 s on an H100.
export PYTHONPATH=$PWD:/root/site
nvidia-smi --query-gpu=name --format=csv,noheader
timeout 100 python3 -m hetfluid_ros.bench.cli throughput --device cuda:0 --particles 1e4,1e5,1e6,4e6 --min-wall 0.3 \
  --json ${OUT:-/tmp}/throughput_gpu.json 2>&1 | grep -E "^N=|^\|"
