#!/usr/bin/env bash
# Chapter 3: Meta SAC-Lag vs. the Lagrangian/RCPO baselines (Fig. 3.3, Table 3.3) on Table 3.3's
# five tasks, each task's algorithms (with the practical variants) in one program.
#   STEPS (300000) env steps per seed, SEEDS (5), OUT_ROOT (runs/experiments/meta_sac_lag), TASKS, ALGOS;
#   further arguments go to every `python -m jsrl.run` (e.g. --set num_envs=8 --devices 1).
source "$(dirname "$0")/_common.sh"
STEPS=${STEPS:-300000}
SEEDS=${SEEDS:-5}
OUT_ROOT=${OUT_ROOT:-runs/experiments/meta_sac_lag}
TASKS=${TASKS:-"humanoid_velocity franka_close_drawer car_circle fetch_push_topple egg_manipulate"}
ALGOS=${ALGOS:-"sac_lag rcpo_sac rcpo_meta_sac meta_sac_lag meta_sac_lag_nl meta_sac_lag_practical sac_lag_practical"}

dirs=()
for env in $TASKS; do  # one program per task: its algorithms as a group, OUT_ROOT/<task>/<algo>/ each
  run_group "$OUT_ROOT/$env" "$ALGOS" --env "$env" --seeds "$SEEDS" --steps "$STEPS" "$@"
  for algo in $ALGOS; do dirs+=("$OUT_ROOT/$env/$algo"); done
done
finish "$OUT_ROOT" "fig3_3" "${dirs[@]}"
