#!/usr/bin/env bash
# One device-tool call of evidence runs side by side (benchmarks/gpu_evidence.sh) at 16 envs × 4
# updates per iteration on mjx_fast (0.25 updates per env step; the thesis setting is 1 env and
# 1 update per env step, so say so with the results).
#   bash experiments/gpu_call.sh TIME_S ENV:ALGO[:SEEDS] ... [-- extra jsrl.run args]
# SEEDS defaults to 5. "ENV:sorl_delta" is the Fig. 4.2 sweep on ENV (3 seeds × Δ ∈ {-100, 50,
# 300, 500}, one vmapped program; its Δ = 50 runs are sorl at its default Δ). "ENV:meta_sac_lag_pair"
# is meta_sac_lag and meta_sac_lag_nl in one vmapped program (--sweep epsilon_nl_weight=0,1; the
# tables label its halves by those names): a card runs it for about the time of one of them. Each run lives in EVIDENCE_ROOT/ENV/ALGO/run, so the same
# command again on the same warm machine resumes every unfinished run (give the device call
# TIME_S + 75 s). STEPS (default 300000) is the length of every run. A run's folder is named by
# ENV/ALGO only: runs with other "--" args need their own EVIDENCE_ROOT, or they would resume these.
set -u
time_s=$1; shift
steps=${STEPS:-300000}
total=$(( (steps + 7999) / 8000 * 8000 ))  # a run's env steps: whole 8000-step chunks
# buffer_size: D never holds more than a run's env steps, so a D of that size samples exactly as
# Table 4.2's 1e6 one does and keeps 16+ processes' buffers and checkpoints small. 8000-step
# chunks end within ~40 s even at 200 env steps/s per run, inside gpu_evidence.sh's 60-s grace.
# An evaluation is 1000 sequential env steps whatever the policy: an estimated 15 % of a 300k run's
# time if taken every 32k steps, so every 96k here (the figures use the training metrics; J_r
# uses the final evaluation, always taken). A checkpoint every 48k bounds what a SIGKILL (a chunk
# outlasting the grace) can lose; writing one blocks only its own process.
common="--steps $steps --num-envs 16 --backend mjx_fast --set updates_per_iter=4 \
--set chunk_steps=8000 --set eval_every=96000 --set checkpoint_every=48000 --set warmup_steps=10000 \
--set buffer_size=$total"
specs=()
while [[ $# -gt 0 && $1 != -- ]]; do
  item=$1; shift
  IFS=: read -r env algo seeds <<<"$item"
  if [[ -z $algo ]]; then echo "error: $item: expected ENV:ALGO[:SEEDS]" >&2; exit 2; fi
  if [[ $algo == sorl_delta ]]; then
    specs+=("$env/sorl_delta --algo sorl --env $env --seeds ${seeds:-3} --sweep delta=-100,50,300,500 $common")
  elif [[ $algo == meta_sac_lag_pair ]]; then
    specs+=("$env/$algo --algo meta_sac_lag --env $env --seeds ${seeds:-5} --sweep epsilon_nl_weight=0,1 $common")
  else
    specs+=("$env/$algo --algo $algo --env $env --seeds ${seeds:-5} $common")
  fi
done
[[ ${1:-} == -- ]] && shift && for i in "${!specs[@]}"; do specs[$i]="${specs[$i]} $*"; done
exec bash "$(dirname "$0")/../benchmarks/gpu_evidence.sh" "$time_s" "${specs[@]}"
