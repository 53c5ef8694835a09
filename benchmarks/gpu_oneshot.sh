#!/usr/bin/env bash
# For a session that may get only ONE device call: the Brax ratio first (gpu_probe.sh's phase A),
# then, for what is left of the 10 minutes, walker_velocity training evidence side by side
# (benchmarks/gpu_evidence.sh): sac_lag 8 seeds, meta_sac_lag 5 seeds and the SORL Δ sweep
# (3 seeds × 5 Δ, one vmapped program). To reach ≥ 300k env steps inside one call they run
# with 16 envs per seed and 4 updates per iteration (0.25 updates per env step; the thesis
# setting is 1 env, 1 update) on the mjx_fast solver: not the thesis setting, and said so.
# Usage (device tool, carry .whl, timeout_s 600):  bash benchmarks/gpu_oneshot.sh
# LIMIT_S (600): the call's time limit, when less device time is left than 10 minutes.
set -u
start=$(date +%s)
. "$(dirname "$0")/device_setup.sh"
echo "== A $(date +%T) jsrl sac_lag vs Brax SAC, 1 seed, thesis setting" | tee -a $OUT/probe_log.txt
timeout 130 python benchmarks/throughput.py --env walker_velocity --backend mjx --steps 2000 --chunk-steps 1000 \
  --algo sac_lag --seeds 1 --brax-sac --out /tmp/A_brax_ratio.json 2>&1 | grep -v -i warn | tee -a $OUT/probe_log.txt
# gpu_evidence.sh stops runs with SIGTERM after TIME_S and allows 60 s more; leave 20 s to pack.
left=$(( ${LIMIT_S:-600} - ($(date +%s) - start) - 80 ))
echo "== evidence $(date +%T) for ${left}s" | tee -a $OUT/probe_log.txt
common="--env walker_velocity --steps 400000 --num-envs 16 --backend mjx_fast --set updates_per_iter=4 \
--set chunk_steps=16000 --set eval_every=32000 --set warmup_steps=10000"
bash benchmarks/gpu_evidence.sh "$left" \
  "sac_lag --algo sac_lag --seeds 8 $common" \
  "meta_sac_lag --algo meta_sac_lag --seeds 5 $common" \
  "sorl_delta --algo sorl --seeds 3 --sweep delta=-100,-50,50,300,500 $common"
