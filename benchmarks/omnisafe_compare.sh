#!/usr/bin/env bash
# Issue 26(e): jsrl `sac_lag` against OmniSafe 0.5's SACLag on walker velocity (CPU), both at
# OmniSafe's default sizes (2x256 networks, batch 256, one update per env step), the runs
# alternated in ROUNDS rounds so that both see the same phases of machine speed. Each round:
# OmniSafe (TORCH_THREADS torch threads) on SafetyWalker2dVelocity-v1, then jsrl on
# walker_velocity with 1 seed on mjx and on positional, then 8 vmapped seeds on mjx; then the same
# task on MuJoCo's C engine (walker_velocity_mujoco, stepped from a host callback: the physics
# OmniSafe's Safety-Gymnasium also steps), 1 seed and 8 seeds.
# jsrl's sac_lag has twin cost critics where OmniSafe's has one, and updates its actor, target
# networks and alpha every step (OmniSafe: actor and targets every 2nd step, a fixed alpha).
#   OMNISAFE_PYTHON (the python of OmniSafe's virtual environment; see benchmarks/README.md),
#   ROUNDS (2), STEPS (3000) timed env steps per jsrl measurement, OUT (results/omnisafe_compare).
# Prints one JSON line per measurement into $OUT/log.jsonl, then the table ($OUT/table.md,
# omnisafe_table.py).
set -euo pipefail
cd "$(dirname "$0")"
OMNISAFE_PYTHON=${OMNISAFE_PYTHON:?the python of OmniSafe 0.5 virtual environment}
ROUNDS=${ROUNDS:-2}; STEPS=${STEPS:-3000}; TORCH_THREADS=${TORCH_THREADS:-2}
OUT=${OUT:-results/omnisafe_compare}
mkdir -p "$OUT"; : > "$OUT/log.jsonl"
record() {  # record ROUND: the JSON line on stdin, tagged with its round, appended to the log
  grep '^{' | python -c "import json,sys; r=json.loads(sys.stdin.read()); r['round']=$1; print(json.dumps(r))" \
    >> "$OUT/log.jsonl"
}
jsrl() {  # jsrl SEEDS BACKEND ROUND [ENV]
  python throughput.py --algo sac_lag --env "${4:-walker_velocity}" --seeds "$1" --backend "$2" --steps "$STEPS" \
    --chunk-steps $((STEPS / 2)) --hidden 256,256 --batch 256 2>/dev/null | record "$3"
}
for round in $(seq 1 "$ROUNDS"); do
  echo "== round $round: OmniSafe"
  (cd /tmp && "$OMNISAFE_PYTHON" "$OLDPWD/omnisafe_speed.py" --threads "$TORCH_THREADS" --warmup 1000 \
     --steps-per-epoch 1000 --epochs "$(( STEPS / 1000 ))" 2>/dev/null) | record "$round"
  echo "== round $round: jsrl"
  jsrl 1 mjx "$round"; jsrl 1 positional "$round"; jsrl 8 mjx "$round"
  jsrl 1 mujoco "$round" walker_velocity_mujoco; jsrl 8 mujoco "$round" walker_velocity_mujoco
done
python omnisafe_table.py "$OUT"
