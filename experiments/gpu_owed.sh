#!/usr/bin/env bash
# The evidence runs of issues 3 and 4 that no GPU call has carried to 300k env steps yet, all
# side by side in one call of TIME_S seconds. Run the same command again on the same warm machine
# to resume them. Done at >= 300k (benchmarks/results/): walker sac_lag:8, meta_sac_lag
# (gpu_h100_walker_e16u4/), walker sac_c and hopper sac_lag:8, rcpo_sac, rcpo_meta_sac, sorl,
# sac_c (gpu_h200_e16u4_20261216/). The ten below need about 950 s of card time in all (see
# experiments/README.md, "What fits"): two calls of 500 s on one warm machine.
#   device tool, carry [".whl"], timeout_s TIME_S + 75:  bash experiments/gpu_owed.sh 500
exec bash "$(dirname "$0")/gpu_call.sh" "${1:?TIME_S}" \
  walker_velocity:rcpo_sac walker_velocity:rcpo_meta_sac walker_velocity:meta_sac_lag_nl \
  walker_velocity:sorl walker_velocity:asorl walker_velocity:sorl_delta \
  hopper_velocity:meta_sac_lag hopper_velocity:meta_sac_lag_nl hopper_velocity:asorl \
  ant_velocity:sorl_delta
