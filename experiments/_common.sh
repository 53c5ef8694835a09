# Shared helpers of the experiment scripts (sourced, not run).
#   run_one DIR ARGS...   train into DIR unless it already holds a finished run (summary.json);
#                         a run directory with checkpoints but no summary is resumed instead.
#   finish OUT_ROOT LAYOUT... DIRS...  write OUT_ROOT/table.md (+ table.json) and one PNG per layout.
set -euo pipefail

PYTHON=${PYTHON:-python}

run_one() {
  local dir=$1
  shift
  if [[ -f "$dir/summary.json" ]]; then
    echo "== $dir: finished run found, skipping"
  elif [[ -d "$dir/checkpoints" ]]; then
    echo "== $dir: resuming"
    "$PYTHON" -m jsrl.run --resume "$dir"
  else
    echo "== $dir: $*"
    "$PYTHON" -m jsrl.run "$@" --out "$dir"
  fi
}

# finish OUT_ROOT "layout1 layout2" DIR...
finish() {
  local root=$1 layouts=$2
  shift 2
  "$PYTHON" -m jsrl.table "$@" --out "$root/table.md"
  for layout in $layouts; do
    "$PYTHON" -m jsrl.plot "$@" --layout "$layout" --out "$root/$layout.png"
  done
  "$PYTHON" -m jsrl.plot "$@" --out "$root/curves.png"
  echo "== table: $root/table.md, figures: $root/*.png"
}
