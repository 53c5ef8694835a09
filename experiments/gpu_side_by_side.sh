#!/usr/bin/env bash
# The GPU evidence of issues 2-4 for one task, as ONE device-tool call: every algorithm of
# Fig. 3.3 and Fig. 4.5 and (optionally) the SORL Δ sweep of Fig. 4.2 train side by side
# on one GPU (benchmarks/gpu_evidence.sh), each for TIME_S seconds or STEPS env steps.
#   bash experiments/gpu_side_by_side.sh TIME_S ENV SWEEP_ENV [extra jsrl.run args...]
# SWEEP_ENV: the task of the Δ sweep ("-" for none). STEPS (300000), SEEDS (5).
set -u
time_s=$1 env=$2 sweep_env=$3; shift 3
steps=${STEPS:-300000} seeds=${SEEDS:-5} extra="$*"
common="--steps $steps $extra"
specs=("sac_lag --algo sac_lag --env $env --seeds 8 $common")
for algo in rcpo_sac rcpo_meta_sac meta_sac_lag meta_sac_lag_nl sorl asorl sac_c; do
  specs+=("$algo --algo $algo --env $env --seeds $seeds $common")
done
[[ $sweep_env != - ]] && specs+=("sorl_delta --algo sorl --env $sweep_env --seeds 3 --sweep delta=-100,-50,50,300,500 $common")
exec bash "$(dirname "$0")/../benchmarks/gpu_evidence.sh" "$time_s" "${specs[@]}"
