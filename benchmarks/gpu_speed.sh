#!/usr/bin/env bash
# Issue 26's GPU measurements as four device-tool calls back to back on one warm machine (it keeps
# /tmp between calls), each step bounded by what is left of TOTAL_S (default 540); JSON per step
# under $OUT, the log in $OUT/speed_log.txt. Usage: bash benchmarks/gpu_speed.sh PHASE [TOTAL_S]
#   PHASE 1 (carry .whl and .warp/part.00): sac_lag 8 seeds on walker, mjx_fast, with the reset
#            pool (branching and branchless); jsrl sac against Brax SAC with the pool (Brax's own
#            auto-reset restores a cached first state).
#   PHASE 2 (carry .warp/part.01): the 8-algorithm x 5-seed hopper group as one program.
#   PHASE 3 (carry .warp/part.02: warp-lang is then unpacked): the raw env step and sac_lag 8 seeds
#            on warp, at the thesis setting and with the pool.
#   PHASE 4: the group's 8 programs alone, compiled 8 at a time, then timed one by one.
# The first process on a fresh machine pays CUDA's start and an empty autotuning cache: a
# sac_lag 8-seed mjx_fast step then needs about 90 s (compile 38 s), not the 60 s of a warm one.
# A call carries at most 64 MiB with the working tree: after shared/tools/split-wheel.sh, run
# benchmarks/warp_recut.sh so that part.00 fits beside .whl.
# POOL keeps a run's updates but changes how initial states are drawn (docs/architecture.md).
# CPU rehearsal: DRY_RUN=1 OUT=/tmp/o SMALL=1 bash benchmarks/gpu_speed.sh 1 600
set -u
phase=${1:?PHASE}
total=${2:-540}
end=$(( $(date +%s) + total ))
. "$(dirname "$0")/device_setup.sh"
. "$(dirname "$0")/warp_parts.sh"
if [[ -n ${SMALL:-} ]]; then  # a CPU rehearsal: tiny networks and a few hundred steps
  tiny="--hidden 16 --batch 8"; S=400; C=200; E=point_hazard; W=walker_velocity; G=sac_lag,sac_c,sorl
  GS=400; GC=200
else
  tiny=""; S=4000; C=2000; E=hopper_velocity; W=walker_velocity; G=sorl,asorl,sac_c,sac_lag,sqrl,rrl_mf,rspo,rcpo
  GS=3000; GC=1000
fi
POOL="--set reset_pool=256"
step() {  # step NOMINAL_S NAME ARGS... : one measurement for at most NOMINAL_S, or what is left
  local nominal=$1 name=$2; shift 2
  local left=$(( end - $(date +%s) - 5 ))
  (( left < 30 )) && { echo "== skip $name (${left}s left)" | tee -a $OUT/speed_log.txt; return; }
  (( nominal < left )) && left=$nominal
  echo "== $name $(date +%T) (at most ${left}s)" | tee -a $OUT/speed_log.txt
  timeout "$left" python "$@" 2>&1 | grep -v -i -E "warn|brax system" | tee -a $OUT/speed_log.txt
}
sac_lag8() {  # sac_lag8 NOMINAL_S NAME BACKEND [STEPS] [extra args]: sac_lag, 8 seeds, walker
  local nominal=$1 name=$2 backend=$3 steps=${4:-$S}; shift 4
  step "$nominal" "$name" benchmarks/throughput.py --algo sac_lag --env $W --seeds 8 --backend "$backend" \
    --steps "$steps" --chunk-steps $((steps / 2)) $tiny "$@" --out $OUT/$name.json
}
case $phase in
  1)
    sac_lag8 150 a_mjx_fast mjx_fast $S
    sac_lag8 100 a_mjx_fast_pool mjx_fast $S $POOL
    sac_lag8 100 a_mjx_fast_branchless_pool mjx_fast $S $POOL --set branchless=true
    step 180 d_sac_vs_brax_pool benchmarks/throughput.py --algo sac --env $W --seeds 1 --backend mjx_fast \
      --steps $S --chunk-steps $C $tiny $POOL --set branchless=true --brax-sac --out $OUT/d_sac_vs_brax_pool.json
    ;;
  2)
    step 570 b_group_hopper benchmarks/throughput.py --group --group-only --algo $G --env $E --seeds 5 \
      --backend mjx_fast --steps $GS --chunk-steps $GC $tiny --out $OUT/b_group_hopper.json
    ;;
  3)
    step 90 warp_env_step benchmarks/env_step.py --env $W --backend warp --batch 8,64 --steps 200 \
      --repeats 5 --out $OUT/warp_env_step.json
    sac_lag8 150 a_warp warp $S
    sac_lag8 120 a_warp_pool warp $S $POOL
    sac_lag8 120 a_warp_branchless_pool warp $S $POOL --set branchless=true
    ;;
  4)
    step 570 b_separate_hopper benchmarks/throughput.py --compile-threads 8 --algo $G --env $E --seeds 5 \
      --backend mjx_fast --steps $GS --chunk-steps $GC $tiny --out $OUT/b_separate_hopper.json
    ;;
  *) echo "error: PHASE $phase: expected 1, 2, 3 or 4" >&2; exit 2 ;;
esac
echo "== end $(date +%T)" | tee -a $OUT/speed_log.txt
