#!/usr/bin/env bash
# The evidence runs of issues 3 and 4 that no GPU call has carried to 300k env steps yet, as
# groups that each finish from zero inside one call: a warm machine can be taken back between
# calls (it was on 2026-12-16, losing every checkpoint), so no group relies on resuming. Each group
# is four programs (the hopper Meta SAC-Lag pair is one vmapped program, walker's SORL is the Δ = 50
# slice of its Δ sweep): ≈ 18,750 iterations × 18.8 ms ≈ 355 s of card time each (experiments/
# README.md, "What fits"; the 2026-12-16 calls ran ~15 % slower than that), plus ~100 s of
# compiling. A finishes issue 3's runs, B issue 4's.
#   device tool, carry [".whl"] (and ".jax_cache" if present), timeout_s TIME_S + 75:
#   bash experiments/gpu_owed.sh A 500 [-- extra jsrl.run args]
# CPU rehearsal (four MJX programs compiled for over 17 min on 2 cores, so give it time):
#   DRY_RUN=1 OUT=/tmp/o STEPS=8000 bash experiments/gpu_owed.sh A 3600 -- --set warmup_steps=2000
# Done at >= 300k (benchmarks/results/): walker sac_lag:8, meta_sac_lag (gpu_h100_walker_e16u4/);
# walker sac_c, hopper sac_lag:8, rcpo_sac, rcpo_meta_sac, sorl, sac_c (gpu_h200_e16u4_20261216/).
# Owed: A = walker rcpo_sac, rcpo_meta_sac, meta_sac_lag_nl, hopper meta_sac_lag + _nl;
#       B = walker sorl (Δ sweep), walker asorl, hopper asorl, ant's Δ sweep.
set -u
case ${1:?GROUP (A or B)} in
  A) runs=(walker_velocity:rcpo_sac walker_velocity:rcpo_meta_sac walker_velocity:meta_sac_lag_nl
           hopper_velocity:meta_sac_lag_pair) ;;
  B) runs=(walker_velocity:sorl_delta:5 walker_velocity:asorl hopper_velocity:asorl ant_velocity:sorl_delta) ;;
  *) echo "error: group $1: expected A or B" >&2; exit 2 ;;
esac
exec bash "$(dirname "$0")/gpu_call.sh" "${2:?TIME_S}" "${runs[@]}" "${@:3}"  # e.g. -- --set k=v
