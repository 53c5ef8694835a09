#!/usr/bin/env bash
# One device-tool call that trains several runs side by side on one GPU.
#   bash benchmarks/gpu_evidence.sh TIME_S "NAME jsrl.run-args..." ["NAME args..." ...]
# Every run starts at once (its own process; XLA_PYTHON_CLIENT_MEM_FRACTION shares the card)
# and is stopped by SIGTERM after TIME_S (jsrl.run then stops at a chunk boundary).
# Every 30 s, and at the end, each run's config.json, metrics.csv, summary.json and stderr
# tail are packed into $OUT/runs.tar.gz (the device returns at most 8 files).
set -u
time_s=$1; shift
. "$(dirname "$0")/device_setup.sh"
export XLA_PYTHON_CLIENT_MEM_FRACTION=$(python3 -c "print(round(0.9 / $#, 3))")
# A fresh folder per call: a warm machine keeps /tmp between calls, and a run directory
# that already holds a run is refused (and would be packed again).
root=$(mktemp -d /tmp/runs.XXXX)
pack() {
  (cd $root && tar czf /tmp/runs.tmp.tar.gz --exclude=checkpoints --exclude=tb */ 2>/dev/null) \
    && mv /tmp/runs.tmp.tar.gz $OUT/runs.tar.gz
}
pids=()
for spec in "$@"; do
  read -r name args <<<"$spec"
  mkdir -p $root/$name
  echo "$(date +%T) start $name: $args" | tee -a $OUT/evidence_log.txt
  timeout -s TERM -k 60 "$time_s" python -m jsrl.run $args --out $root/$name/run \
    > $root/$name/stdout.txt 2> $root/$name/stderr.txt &
  pids+=($!)
done
(while sleep 30; do pack; done) &
packer=$!
for i in "${!pids[@]}"; do
  wait "${pids[$i]}"; rc=$?; echo "$(date +%T) exit $rc ${@:$((i + 1)):1}" | tee -a $OUT/evidence_log.txt
done
kill $packer; pack
for d in $root/*/; do echo "== $d"; tail -c 600 $d/stderr.txt; echo; done >> $OUT/evidence_log.txt
nvidia-smi --query-gpu=memory.used --format=csv,noheader >> $OUT/evidence_log.txt
