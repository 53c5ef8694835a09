#!/usr/bin/env bash
# One device-tool call: where an iteration's milliseconds go (benchmarks/latency_parts.py) at the
# thesis setting (1 env, 1 update per env step), 8 seeds: sac_lag and meta_sac_lag in the same
# process (the meta step's cost at identical settings), the mjx and mjx_fast solvers, and XLA's
# command buffers for while loops and conditionals. Printed to $OUT/profile_log.txt; every
# measurement's JSON line is printed as soon as it is taken, so a step cut short keeps the rest.
# Usage (device tool, carry .whl):  bash benchmarks/gpu_profile.sh [TOTAL_S]
# TOTAL_S (default 480) bounds the whole call; the steps run in order of importance.
set -u
total=${1:-480}
end=$(( $(date +%s) + total ))
. "$(dirname "$0")/device_setup.sh"
P="python benchmarks/latency_parts.py --env walker_velocity --seeds 8 --iters 100 --repeats 3"
log() { grep -v -i warn | tee -a $OUT/profile_log.txt; }
# step NOMINAL_S NAME "ENV=VALUE ..." ARGS...: one measurement for at most NOMINAL_S, or what is left.
step() {
  local nominal=$1 name=$2 vars=$3; shift 3
  local left=$(( end - $(date +%s) - 5 ))
  (( left < 30 )) && { echo "== skip $name (${left}s left)" | tee -a $OUT/profile_log.txt; return; }
  (( nominal < left )) && left=$nominal
  echo "== $name $(date +%T) (at most ${left}s)" | tee -a $OUT/profile_log.txt
  env $vars timeout "$left" $P "$@" --out $OUT/parts_$name.json 2>&1 | log
}
# An earlier call measured the first row only (sac_lag, mjx: env 13.9 of 15.8 ms); what it
# left owed comes first. The compilation cache (device_setup.sh) lets later steps reuse earlier
# compiles, so a compile_s after the first of its program is a cache hit.
step 70 mjx_fast "" --algo sac_lag --backend mjx_fast
step 70 mjx_cmdbuf XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL --algo sac_lag --backend mjx
step 70 mjx_fast_cmdbuf XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL --algo sac_lag --backend mjx_fast
step 200 meta_ratio "" --algo sac_lag,meta_sac_lag --backend mjx --iteration-only
step 150 mjx "" --algo meta_sac_lag,sac_lag --backend mjx
echo "== end $(date +%T)" | tee -a $OUT/profile_log.txt
