#!/usr/bin/env bash
# One device-tool call of issue 26's speed measurements, in order of importance, each step bounded
# by what is left of TOTAL_S (default 400); JSON per step under $OUT, the log in $OUT/speed_log.txt.
# Usage (device tool, carry .whl and one .warp part): bash benchmarks/gpu_speed.sh PHASE [TOTAL_S]
#   PHASE 1: sac_lag 8 seeds on mjx_fast (thesis setting); the 8-algorithm x 5-seed hopper group as
#            one program; sac_lag alone on hopper (5 seeds) for the per-program cost; sac_lag on mjx.
#   PHASE 2: needs warp-lang (benchmarks/warp_parts.sh): raw env step and sac_lag 8 seeds on warp.
# CPU rehearsal: DRY_RUN=1 OUT=/tmp/o SMALL=1 bash benchmarks/gpu_speed.sh 1 600
set -u
phase=${1:?PHASE}
total=${2:-400}
end=$(( $(date +%s) + total ))
. "$(dirname "$0")/device_setup.sh"
. "$(dirname "$0")/warp_parts.sh"
if [[ -n ${SMALL:-} ]]; then  # a CPU rehearsal: tiny networks and a few hundred steps
  tiny="--hidden 16 --batch 8"; S=400; C=200; E=point_hazard
else
  tiny=""; S=4000; C=2000; E=hopper_velocity
fi
FIG43=sorl,asorl,sac_c,sac_lag,sqrl,rrl_mf,rspo,rcpo
step() {  # step NOMINAL_S NAME ARGS... : one measurement for at most NOMINAL_S, or what is left
  local nominal=$1 name=$2; shift 2
  local left=$(( end - $(date +%s) - 5 ))
  (( left < 30 )) && { echo "== skip $name (${left}s left)" | tee -a $OUT/speed_log.txt; return; }
  (( nominal < left )) && left=$nominal
  echo "== $name $(date +%T) (at most ${left}s)" | tee -a $OUT/speed_log.txt
  timeout "$left" python "$@" 2>&1 | grep -v -i -E "warn|brax system" | tee -a $OUT/speed_log.txt
}
case $phase in
  1)
    step 100 a_sac_lag8 benchmarks/throughput.py --algo sac_lag --env walker_velocity --seeds 8 \
      --backend mjx_fast --steps $S --chunk-steps $C $tiny --out $OUT/a_sac_lag8.json
    step 300 b_group_hopper benchmarks/throughput.py --group --group-only --algo $FIG43 --env $E --seeds 5 \
      --backend mjx_fast --steps $S --chunk-steps $C $tiny --out $OUT/b_group_hopper.json
    step 90 b_single_sac_lag benchmarks/throughput.py --algo sac_lag --env $E --seeds 5 \
      --backend mjx_fast --steps $S --chunk-steps $C $tiny --out $OUT/b_single_sac_lag.json
    step 100 a_sac_lag8_mjx benchmarks/throughput.py --algo sac_lag --env walker_velocity --seeds 8 \
      --backend mjx --steps $((S / 2)) --chunk-steps $((C / 2)) $tiny --out $OUT/a_sac_lag8_mjx.json
    ;;
  2)
    step 120 warp_env_step benchmarks/env_step.py --env walker_velocity --backend warp,mjx_fast \
      --batch 8,64,1024 --steps 200 --repeats 5 --out $OUT/warp_env_step.json
    step 150 a_sac_lag8_warp benchmarks/throughput.py --algo sac_lag --env walker_velocity --seeds 8 \
      --backend warp --steps $S --chunk-steps $C $tiny --out $OUT/a_sac_lag8_warp.json
    ;;
  *) echo "error: PHASE $phase: expected 1 or 2" >&2; exit 2 ;;
esac
echo "== end $(date +%T)" | tee -a $OUT/speed_log.txt
