#!/usr/bin/env bash
# Chapter 4, §4.3.4-4.3.5: SORL and ASORL vs. Fig. 4.3's six baselines on its seven tasks, with the
# practical variants (return / failure-rate rows of Fig. 4.3, λ and Δ traces of
# Fig. 4.5, and a Table 3.3-style summary); each task's algorithms in one program.
#   STEPS (300000), SEEDS (5), OUT_ROOT (runs/experiments/sorl_compare),
#   SORL_DELTA (unset: jsrl's default Δ for sorl; the thesis tunes it per task), ALGOS;
#   further arguments go to every `python -m jsrl.run`.
source "$(dirname "$0")/_common.sh"
STEPS=${STEPS:-300000}
SEEDS=${SEEDS:-5}
OUT_ROOT=${OUT_ROOT:-runs/experiments/sorl_compare}
TASKS=${TASKS:-"cheetah_noflip ant_velocity hopper_velocity walker_velocity ant_circle drone_circle egg_manipulate"}
ALGOS=${ALGOS:-"sorl asorl sac_c sac_lag sqrl rrl_mf rspo rcpo sorl_practical asorl_practical sac_lag_practical"}

extra=()  # sorl's Δ alone (asorl has a delta too); "sorl:" scopes it to that member of the group
if [[ " $ALGOS " == *" sorl "* && -n ${SORL_DELTA:-} ]]; then
  if [[ $ALGOS == sorl ]]; then extra=(--set "delta=$SORL_DELTA"); else extra=(--set "sorl:delta=$SORL_DELTA"); fi
fi
dirs=()
for env in $TASKS; do  # one program per task: its algorithms as a group, OUT_ROOT/<task>/<algo>/ each
  run_group "$OUT_ROOT/$env" "$ALGOS" --env "$env" --seeds "$SEEDS" --steps "$STEPS" ${extra[@]+"${extra[@]}"} "$@"
  for algo in $ALGOS; do dirs+=("$OUT_ROOT/$env/$algo"); done
done
finish "$OUT_ROOT" "fig4_3 fig4_5 fig4_2 fig3_3" "${dirs[@]}"
