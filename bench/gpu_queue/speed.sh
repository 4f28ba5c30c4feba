# speed (issue 10): teapot_rain, session start of yesterday (63f182c) against HEAD, one card; HEAD's paper
# figure (median of 3), fluid throughput 1e4..1e6 beside example_sph (graphs on, and off up to 1e5), and
# where a heterogeneous teapot_rain frame goes (device activity vs wall). ~4.5 min on an H100.
set -u
nvidia-smi --query-gpu=name --format=csv,noheader
O=${OUT:-/tmp}/speed; mkdir -p $O; HEAD_DIR=$PWD; BASE=$PWD/.device_lead/old/63f182c
het() { (cd $1 && PYTHONPATH=$1:/root/site timeout 75 python3 -m hetfluid_ros.bench.heterogeneous_bench --warmup 18 --frames 6 \
  --json $O/het_$2.json > $O/het_$2.log 2>&1; python3 -c "import json; r=json.load(open('$O/het_$2.json')); print('$2', r['device_name'], [(x['mode'], round(x['steps_per_s'])) for x in r['runs']], 'speedup', round(r['speedup'], 2), 'pose diff', r['max_pose_difference'])" || tail -5 $O/het_$2.log); }
het $HEAD_DIR head
timeout 80 python3 -m hetfluid_ros.bench.cli paper --config 4096,200 --mode gpu_all --mode heterogeneous \
  --frames 3 --reps 3 --out $O 2>&1 | grep -E "IPS|^\| 4096"
timeout 60 python3 -m hetfluid_ros.bench.cli throughput --particles 1e4,1e5,1e6 --min-wall 0.3 --json $O/thr.json 2>&1 \
  | grep -E "^N=|^\|"
het $BASE base
timeout 45 python3 -m hetfluid_ros.bench.step_profile --scene teapot_rain --mode heterogeneous --device cuda:0 \
  --warmup 20 --frames 2 --top 25 > $O/profile_het.txt 2>&1; grep -A30 "device activity" $O/profile_het.txt; head -3 $O/profile_het.txt | grep steps
