#!/usr/bin/env bash
# One device-tool call of this session's evidence plan: the runs of one task side by side
# (benchmarks/gpu_evidence.sh) at 16 envs × 4 updates per iteration on mjx_fast.
#   bash experiments/gpu_call.sh TIME_S ENV ALGO[:SEEDS] ... [-- extra jsrl.run args]
# "sorl_delta:ENV" as an ALGO is the Fig. 4.2 sweep (3 seeds × Δ ∈ {-100, 50, 300, 500}) on ENV.
set -u
time_s=$1 env=$2; shift 2
steps=${STEPS:-300000}
common="--steps $steps --num-envs 16 --backend mjx_fast --set updates_per_iter=4 \
--set chunk_steps=16000 --set eval_every=32000 --set warmup_steps=10000"
specs=()
while [[ $# -gt 0 && $1 != -- ]]; do
  item=$1; shift
  if [[ $item == sorl_delta:* ]]; then
    e=${item#sorl_delta:}
    name=sorl_delta; [[ $e != "$env" ]] && name=sorl_delta_$e
    specs+=("$name --algo sorl --env $e --seeds 3 --sweep delta=-100,50,300,500 $common")
  else
    algo=${item%%:*} seeds=5; [[ $item == *:* ]] && seeds=${item#*:}
    specs+=("$algo --algo $algo --env $env --seeds $seeds $common")
  fi
done
[[ ${1:-} == -- ]] && shift && for i in "${!specs[@]}"; do specs[$i]="${specs[$i]} $*"; done
exec bash "$(dirname "$0")/../benchmarks/gpu_evidence.sh" "$time_s" "${specs[@]}"
