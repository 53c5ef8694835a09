#!/usr/bin/env bash
# The evidence runs of issues 3 and 4 that no GPU call has carried to 300k env steps yet
# (walker's sac_lag and meta_sac_lag did: benchmarks/results/gpu_h100_walker_e16u4/), all side by
# side in one call of TIME_S seconds. Run the same command again on the same warm machine to
# resume them; on an H100, 16 processes need about three such calls (see experiments/README.md).
#   device tool, carry [".whl"], timeout_s TIME_S + 75:  bash experiments/gpu_owed.sh 500
exec bash "$(dirname "$0")/gpu_call.sh" "${1:?TIME_S}" \
  walker_velocity:rcpo_sac walker_velocity:rcpo_meta_sac walker_velocity:meta_sac_lag_nl \
  walker_velocity:sorl walker_velocity:asorl walker_velocity:sac_c walker_velocity:sorl_delta \
  hopper_velocity:sac_lag:8 hopper_velocity:rcpo_sac hopper_velocity:rcpo_meta_sac \
  hopper_velocity:meta_sac_lag hopper_velocity:meta_sac_lag_nl \
  hopper_velocity:sorl hopper_velocity:asorl hopper_velocity:sac_c \
  ant_velocity:sorl_delta
