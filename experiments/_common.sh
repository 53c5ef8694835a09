# Shared helpers of the experiment scripts (sourced, not run).
#   run_one DIR ARGS...   train into DIR unless it already holds a finished run (summary.json);
#                         an unfinished one is resumed from its checkpoint, or moved aside to
#                         DIR.unfinished.<time> and retrained when it has none. RUN_PREFIX
#                         (words, e.g. "timeout -s TERM 490") is put before each training command.
#   run_group DIR "A B ..." ARGS...  train the algorithms as one program (jsrl.run --algo A,B,...)
#                         into DIR/<algo>/ each, unless every DIR/<algo> holds a finished run; an
#                         unfinished group is resumed or moved aside as run_one does.
#   finish OUT_ROOT LAYOUT... DIRS...  write OUT_ROOT/table.md (+ table.json) and one PNG per layout.
set -euo pipefail

PYTHON=${PYTHON:-python}
SCRIPT_ARGS=("$@")  # the sourcing script's arguments, for OUT_ROOT/command.txt
RUN_PREFIX=${RUN_PREFIX:-}

run_one() {
  local dir=$1 rc=0
  shift
  if [[ -f "$dir/summary.json" ]]; then
    echo "== $dir: finished run found, skipping"
    return 0
  fi
  if [[ -d "$dir/checkpoints" || -f "$dir/group.json" ]]; then
    echo "== $dir: resuming"
    $RUN_PREFIX "$PYTHON" -m jsrl.run --resume "$dir" || rc=$?
    [[ $rc == 0 ]] && return 0
    [[ $rc != 2 ]] && return $rc  # 3: non-finite loss, 130: interrupted -- stop the script
  fi
  if [[ -e "$dir" ]]; then  # an unfinished run that cannot be resumed: keep it aside, start over
    local aside="$dir.unfinished.$(date +%Y%m%d-%H%M%S)"
    echo "== $dir: cannot be resumed, moving it to $aside"
    mv "$dir" "$aside"
  fi
  echo "== $dir: $*"
  $RUN_PREFIX "$PYTHON" -m jsrl.run "$@" --out "$dir"
}

run_group() {
  local dir=$1 algos=($2) a finished=1
  shift 2
  if [[ ${#algos[@]} == 1 ]]; then run_one "$dir/${algos[0]}" --algo "${algos[0]}" "$@"; return; fi
  for a in "${algos[@]}"; do [[ -f "$dir/$a/summary.json" ]] || finished=0; done
  if [[ $finished == 1 ]]; then
    echo "== $dir: finished runs of ${algos[*]} found, skipping"
    return 0
  fi
  run_one "$dir" --algo "$(IFS=,; echo "${algos[*]}")" "$@"
}

# finish OUT_ROOT "layout1 layout2" DIR...  (SKIP_FINISH=1: train only, e.g. on a GPU machine
# without matplotlib; run the same script again elsewhere to draw them from the finished runs)
finish() {
  local root=$1 layouts=$2
  shift 2
  if [[ -n ${SKIP_FINISH:-} ]]; then echo "== SKIP_FINISH: no table or figures"; return 0; fi
  "$PYTHON" -m jsrl.table "$@" --out "$root/table.md" --beside-thesis
  # the result folder's own record: the command that made it and the settings it ran with
  local k settings=()
  for k in STEPS SEEDS TASKS ALGOS SORL_DELTA DELTAS EPISODES; do
    if [[ -n ${!k:-} ]]; then settings+=("$k=${!k}"); fi
  done
  printf '%q ' ${settings[@]+"${settings[@]}"} bash "$0" ${SCRIPT_ARGS[@]+"${SCRIPT_ARGS[@]}"} > "$root/command.txt"
  echo >> "$root/command.txt"
  "$PYTHON" - "$root/config.json" ${settings[@]+"${settings[@]}"} -- "$@" <<'PYEOF'
import json, sys
args = sys.argv[2:]
cut = args.index("--")
json.dump({"settings": dict(a.split("=", 1) for a in args[:cut]), "run_dirs": args[cut + 1:]},
          open(sys.argv[1], "w"), indent=2)
PYEOF
  for layout in $layouts; do
    "$PYTHON" -m jsrl.plot "$@" --layout "$layout" --out "$root/$layout.png"
  done
  "$PYTHON" -m jsrl.plot "$@" --out "$root/curves.png"
  echo "== table: $root/table.md, figures: $root/*.png"
}
