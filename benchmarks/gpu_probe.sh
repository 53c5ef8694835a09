#!/usr/bin/env bash
# One device-tool call that measures what the training evidence runs need to know:
# Phases run in order of importance; whatever the 10-minute limit cuts is the least needed.
#  A  jsrl sac_lag (1 seed) against Brax SAC at identical settings (thesis setting: 1 env, 1 update/step)
#  B  sac_lag vs meta_sac_lag, 8 seeds, same run (the meta-step cost)
#  C  latency levers, 8 seeds: the mjx_fast solver; while loops and conditionals in CUDA graphs;
#     then (after R) mjx_fast with branchless=true; brax's generalized and positional pipelines
#     (fixed-iteration solvers: no host round trips); 16 envs per seed with 4 updates per iteration
#  R  the main job, short: python -m jsrl.run --algo sac_lag --env walker_velocity --seeds 8 (sharded path)
# Everything is printed to $OUT/probe_log.txt (the device returns at most 8 files).
# Usage (device tool, carry .whl):  bash benchmarks/gpu_probe.sh
set -u
. "$(dirname "$0")/device_setup.sh"
python -c "import jax; print(jax.__version__, jax.devices())" | tee -a $OUT/gpu.txt
T="python benchmarks/throughput.py --env walker_velocity --backend mjx --steps 2000 --chunk-steps 1000"
log() { grep -v -i warn | tee -a $OUT/probe_log.txt; }
echo "== A $(date +%T)" | tee -a $OUT/probe_log.txt
timeout 130 $T --algo sac_lag --seeds 1 --brax-sac --out /tmp/A_brax_ratio.json 2>&1 | log
echo "== B $(date +%T)" | tee -a $OUT/probe_log.txt
timeout 90 $T --algo sac_lag,meta_sac_lag --seeds 8 --out /tmp/B_meta_cost.json 2>&1 | log
echo "== C $(date +%T)" | tee -a $OUT/probe_log.txt
timeout 60 $T --algo sac_lag --seeds 8 --backend mjx_fast --out /tmp/C_mjx_fast.json 2>&1 | log
timeout 60 $T --algo sac_lag --seeds 8 --backend mjx_fast --num-envs 4 --updates 4 --steps 8000 --chunk-steps 2000 --out /tmp/C_fast_e4u4.json 2>&1 | log
echo "== P $(date +%T) 4 processes at once (can separate runs share the card?)" | tee -a $OUT/probe_log.txt
for i in 1 2 3 4; do
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.2 timeout 90 $T --algo sac_lag --seeds 8 --backend mjx_fast --steps 3000 --out /tmp/P_$i.json > /tmp/P_$i.txt 2>&1 &
done; wait; cat /tmp/P_*.txt | grep impl | log
echo "== R $(date +%T)" | tee -a $OUT/probe_log.txt  # the main job (sharded path, 1 GPU), short
timeout 100 python -m jsrl.run --algo sac_lag --env walker_velocity --seeds 8 --steps 4000 --set chunk_steps=2000 \
  --set warmup_steps=1000 --set eval_episodes=2 --out /tmp/r1 > /tmp/r1.txt 2>&1; echo "jsrl.run exit $?" | log
tr '\r' '\n' < /tmp/r1.txt | grep -v -i warn | tail -n 6 | log; cp /tmp/r1/summary.json $OUT/ 2>/dev/null
XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL timeout 60 $T --algo sac_lag --seeds 8 --out /tmp/C_cmdbuf_while.json 2>&1 | log
timeout 60 $T --algo sac_lag --seeds 8 --backend mjx_fast --set branchless=true --out /tmp/C_mjx_fast_branchless.json 2>&1 | log
timeout 60 $T --algo sac_lag --seeds 8 --backend generalized --out /tmp/C_generalized.json 2>&1 | log
timeout 60 $T --algo sac_lag --seeds 8 --backend positional --out /tmp/C_positional.json 2>&1 | log
timeout 60 $T --algo sac_lag --seeds 8 --num-envs 16 --updates 4 --steps 24000 --chunk-steps 4000 --out /tmp/C_e16u4.json 2>&1 | log
echo "== end $(date +%T)" | tee -a $OUT/probe_log.txt
