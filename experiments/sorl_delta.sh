#!/usr/bin/env bash
# Chapter 4, §4.3.3: effect of the target aggressiveness Δ on SORL (Fig. 4.2) on
# walker_velocity and ant_velocity -- one vmapped `--sweep delta=...` run per task
# (all seeds × Δ values in one compiled program, common random numbers across Δ).
#   STEPS (300000), SEEDS (5), OUT_ROOT (runs/experiments/sorl_delta),
#   DELTAS (-100,-50,50,300,500: two "too aggressive" negative values as in the thesis);
#   further arguments go to every `python -m jsrl.run`.
source "$(dirname "$0")/_common.sh"
STEPS=${STEPS:-300000}
SEEDS=${SEEDS:-5}
OUT_ROOT=${OUT_ROOT:-runs/experiments/sorl_delta}
TASKS=${TASKS:-"walker_velocity ant_velocity"}
DELTAS=${DELTAS:-"-100,-50,50,300,500"}

dirs=()
for env in $TASKS; do
  dir="$OUT_ROOT/$env/sorl"
  run_one "$dir" --algo sorl --env "$env" --seeds "$SEEDS" --steps "$STEPS" --sweep "delta=$DELTAS" "$@"
  dirs+=("$dir")
done
finish "$OUT_ROOT" "fig4_2 fig4_5" "${dirs[@]}"
