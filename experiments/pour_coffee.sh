#!/usr/bin/env bash
# Chapter 3: Fig. 3.4 (§3.3.4): Meta SAC-Lag (literal and practical) on Pour Coffee Simulation #1-#4,
# both algorithms of a setting in one program, then Fig. 3.4's evaluation of every run
# (jsrl.pour_eval: success, the cup's mean jerk and acceleration, violations; twin and SimulatedArm).
#   STEPS (300000) env steps per seed, SEEDS (5), OUT_ROOT (runs/experiments/pour_coffee),
#   EPISODES (20) twin episodes per run; further arguments go to every `python -m jsrl.run`.
source "$(dirname "$0")/_common.sh"
STEPS=${STEPS:-300000}
SEEDS=${SEEDS:-5}
OUT_ROOT=${OUT_ROOT:-runs/experiments/pour_coffee}
EPISODES=${EPISODES:-20}
TASKS=${TASKS:-"pour_coffee_sim1 pour_coffee_sim2 pour_coffee_sim3 pour_coffee_sim4"}
ALGOS="meta_sac_lag meta_sac_lag_practical"

dirs=()
for env in $TASKS; do  # one program per setting: OUT_ROOT/<setting>/<algo>/ each
  run_group "$OUT_ROOT/$env" "$ALGOS" --env "$env" --seeds "$SEEDS" --steps "$STEPS" --set episode_length=200 "$@"
  for algo in $ALGOS; do dirs+=("$OUT_ROOT/$env/$algo"); done
done
finish "$OUT_ROOT" "" "${dirs[@]}"
"$PYTHON" -m jsrl.pour_eval "${dirs[@]}" --episodes "$EPISODES" --arm simulated \
  --table "$OUT_ROOT/fig3_4.md" --figure "$OUT_ROOT/fig3_4.png" > "$OUT_ROOT/fig3_4.json"
echo "== Fig. 3.4: $OUT_ROOT/fig3_4.md, $OUT_ROOT/fig3_4.png, $OUT_ROOT/fig3_4.json"
