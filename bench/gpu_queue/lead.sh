#!/usr/bin/env bash
# lead: default-resolution validation and the stress cases issue 7 left open, on the GPU. ~4 min on an H100.
set -uo pipefail
export PYTHONPATH=$PWD:/root/site
PY=${PYTHON:-python3}
mkdir -p $OUT/lead
nvidia-smi --query-gpu=name --format=csv,noheader || true
timeout 150 $PY -m hetfluid_ros.bench.cli stress --device cuda:0 --case rest_demo --case overlap_10_bodies \
   --case mass_ratio_1000 --case impact_half_c --case heavy_body_on_fluid --json $OUT/lead/stress.json \
   --markdown $OUT/lead/stress.md 2>&1 | grep -v '^Module\|%)' | tail -8
timeout 200 $PY -m hetfluid_ros.bench.cli validate --device cuda:0 --json $OUT/lead/validate.json 2>&1 \
   | grep -v '^Module\|%)' | tail -20
