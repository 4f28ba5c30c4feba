# hostwindow (issue 10): teapot_rain heterogeneous steps/s at HEAD, and the host work + transfers of one
# broad-phase window on the card; with HOSTWINDOW_BASE=1 also 94a9b12 (before this work) when git is there.
# Run from the repo root of a main checkout with warp and numba installed (PYTHONPATH must not pin another
# hetfluid_ros ahead of the cwd). Expected wall time: ~1.5 min on an H100 (CUDA compilation included; ~2.5 min
# with HOSTWINDOW_BASE=1). Prints: per version, heterogeneous_bench (18 warm-up frames so bodies are active,
# 6 timed frames: het and gpu_all steps/s, pose difference); then window_profile on cuda:0 at HEAD
# (host us per window and function with launches/transfers excluded, reads/uploads/launches per window).
set -u
nvidia-smi --query-gpu=name --format=csv,noheader
O=${OUT:-/tmp}/hostwindow; mkdir -p $O; HEAD_DIR=$PWD; BASE=/tmp/hostwindow_base
het() { (cd $1 && timeout 70 python3 -m hetfluid_ros.bench.heterogeneous_bench --device cuda:0 --warmup 18 --frames 6 \
  --json $O/het_$2.json > $O/het_$2.log 2>&1; python3 -c "import json; r=json.load(open('$O/het_$2.json')); print('$2', r['device_name'], [(x['mode'], round(x['steps_per_s'])) for x in r['runs']], 'speedup', round(r['speedup'], 2), 'pose diff', r['max_pose_difference'])" || tail -3 $O/het_$2.log); }
het $HEAD_DIR head
if [ "${HOSTWINDOW_BASE:-0}" = 1 ]; then rm -rf $BASE; mkdir -p $BASE
  if git archive 94a9b12 hetfluid_ros 2>/dev/null | tar -x -C $BASE; then het $BASE base_94a9b12; else echo "no git here: base skipped"; fi
fi
timeout 45 python3 -m hetfluid_ros.bench.window_profile --device cuda:0 --warmup-active 2 --max-warmup 18 --frames 2 \
  2>&1 | grep -vE "^(Warp|Module|   )"
