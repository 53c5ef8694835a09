#!/usr/bin/env bash
# One device-tool call that trains several runs side by side on one GPU, resuming across calls.
#   bash benchmarks/gpu_evidence.sh TIME_S "NAME jsrl.run-args..." ["NAME args..." ...]
# Every run starts at once (its own process; XLA_PYTHON_CLIENT_MEM_FRACTION shares the card)
# and gets SIGTERM TIME_S seconds after the call began (jsrl.run then finishes its chunk and
# writes a checkpoint; SIGKILL 60 s later). Give the device call TIME_S + 75 s.
# Runs live in EVIDENCE_ROOT (default /tmp/jsrl_evidence), which a warm machine keeps between
# calls: the same command again, on the same machine, skips finished runs and resumes the others
# from their checkpoints (experiments/_common.sh's run_one). A fresh machine starts from zero.
# Every 30 s, and at the end, each run's config.json, metrics.csv, summary.json and logs are
# packed into $OUT/runs.tar.gz (the device returns at most 8 files), so a lost machine loses
# only what came after the last call's pack.
set -u
time_s=$1; shift
end=$(( $(date +%s) + time_s ))
. "$(dirname "$0")/device_setup.sh"
export XLA_PYTHON_CLIENT_MEM_FRACTION=$(python3 -c "print(round(0.9 / $#, 3))")
root=${EVIDENCE_ROOT:-/tmp/jsrl_evidence}
mkdir -p "$root"
pack() {
  (cd "$root" && tar czf /tmp/runs.tmp.tar.gz --exclude=checkpoints --exclude=tb */ 2>/dev/null) \
    && mv /tmp/runs.tmp.tar.gz $OUT/runs.tar.gz
}
# The training command's prefix: SIGTERM at the call's deadline, whichever attempt is running.
# At least 1 s: `timeout 0` would mean no limit at all (an attempt started at the deadline).
bounded() {
  local left=$(( end - $(date +%s) ))
  timeout -s TERM -k 60 $(( left < 1 ? 1 : left )) "$@"
}
pids=()
for spec in "$@"; do
  read -r name args <<<"$spec"
  mkdir -p "$root/$name"
  echo "$(date +%T) $name: $args" | tee -a $OUT/evidence_log.txt
  ( . "$(dirname "$0")/../experiments/_common.sh"; RUN_PREFIX=bounded
    run_one "$root/$name/run" $args ) >> "$root/$name/stdout.txt" 2>> "$root/$name/stderr.txt" &
  pids+=($!)
done
(while sleep 30; do pack; done) &
packer=$!
for i in "${!pids[@]}"; do
  wait "${pids[$i]}"; rc=$?; echo "$(date +%T) exit $rc ${@:$((i + 1)):1}" | tee -a $OUT/evidence_log.txt
done
kill $packer; pack
for spec in "$@"; do
  read -r name _ <<<"$spec"; echo "== $name"; tail -c 600 "$root/$name/stderr.txt"; echo
done >> $OUT/evidence_log.txt
[[ -z ${DRY_RUN:-} ]] && nvidia-smi --query-gpu=memory.used --format=csv,noheader >> $OUT/evidence_log.txt
df -h /tmp | tail -1 >> $OUT/evidence_log.txt
# The compilation cache, for the next fresh machine (device_setup.sh), if it fits beside .whl/
# (43 MiB) in the device tool's 64-MiB carry.
if [[ -d $JAX_COMPILATION_CACHE_DIR ]]; then
  tar czf /tmp/jax_cache.tar.gz -C "$JAX_COMPILATION_CACHE_DIR" . \
    && (( $(stat -c %s /tmp/jax_cache.tar.gz) <= 20 * 1024 * 1024 )) && mv /tmp/jax_cache.tar.gz $OUT/ \
    || echo "compilation cache not returned (over 20 MiB or unreadable)" >> $OUT/evidence_log.txt
fi
