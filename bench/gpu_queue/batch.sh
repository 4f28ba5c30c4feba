#!/usr/bin/env bash
# Lead's GPU batch: every queued script in turn, each under its own time limit (seconds after the name).
# Logs and bench/results come back as one archive ($OUT holds at most 8 files).
source .device_lead/install3.sh || exit 1
export PYTHON=python3
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv,noheader
tag=$1; shift; L=/tmp/logs_$tag; mkdir -p $L; export OUT_SCRIPT=$L
while [ $# -gt 1 ]; do
  name=$1; limit=$2; shift 2; start=$(date +%s)
  echo "=== $name (limit $limit s)"
  OUT=$L timeout $limit bash ".device_lead/queue/$name.sh" > "$L/$name.log" 2>&1
  echo "rc $? in $(( $(date +%s) - start )) s"; grep -v "^Module\|%)\|ncalls\|^ *[0-9]*/*[0-9]* *[0-9.]* *[0-9.]* *[0-9.]* *[0-9.]* .*py:" "$L/$name.log" | tail -25
done
tar czf $OUT/batch_$tag.tgz -C /tmp logs_$tag -C $PWD bench/results 2>/dev/null
true
