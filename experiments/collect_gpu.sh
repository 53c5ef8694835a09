#!/usr/bin/env bash
# Unpack a device call's runs.tar.gz into DEST and draw its tables and figures.
#   bash experiments/collect_gpu.sh FILES_AT DEST [RUN_DIR...]
# FILES_AT: the folder the device tool copied $OUT to (runs.tar.gz, gpu.txt, evidence_log.txt).
# RUN_DIR...: earlier run directories to draw and tabulate with these (e.g. another call's runs).
# Runs are found as DEST/ENV/ALGO/run or DEST/NAME/run; every task
# is a column of the figures, and each run's algorithm and task come from its config.json.
# table.md, fig3_3 and fig4_5 hold registered algorithms only (--algorithms-only): a SORL Δ
# sweep adds its configured-Δ seeds there as "sorl" (walker's SORL is its Δ = 50 slice), and all
# its Δ go to table_delta.md and fig4_2.
set -euo pipefail
src=$1 dest=$2; shift 2
mkdir -p "$dest"
tar xzf "$src/runs.tar.gz" -C "$dest"
cp "$src"/gpu.txt "$src"/evidence_log.txt "$dest"/ 2>/dev/null || true
mapfile -t found < <(find "$dest" -path '*/checkpoints' -prune -o -name config.json -path '*/run/*' -printf '%h\n' | sort)
runs=("${found[@]}" "$@")
# "ALGO SWEPT_KEYS" of a run directory (keys joined by ",", "-" when not swept), from its config.json
describe() { python -c "import json,sys; from jsrl import sweeps; c = json.load(open(sys.argv[1] + '/config.json')); print(c['algo'], ','.join(sweeps.keys(sweeps.from_json(c.get('sweep')))) or '-')" "$1"; }
meta=(); cmp=(); delta=(); single=()
for r in "${runs[@]}"; do
  read -r a swept <<<"$(describe "$r")"
  if [[ $swept == delta ]]; then
    delta+=("$r")
    [[ $a == sorl ]] || continue  # else its configured Δ is SORL itself: on to table.md and fig4_5
  fi
  single+=("$r")  # unswept, or a sweep whose configured or jsrl/variants.py values are algorithms
  [[ " sac_lag rcpo_sac rcpo_meta_sac meta_sac_lag meta_sac_lag_nl " == *" $a "* ]] && meta+=("$r")
  [[ " sorl asorl sac_c sac_lag " == *" $a "* ]] && cmp+=("$r")
done
[[ ${#single[@]} -gt 0 ]] && python -m jsrl.table "${single[@]}" --algorithms-only --out "$dest/table.md"
[[ ${#meta[@]} -gt 0 ]] && python -m jsrl.plot "${meta[@]}" --algorithms-only --layout fig3_3 --out "$dest/fig3_3.png"
[[ ${#cmp[@]} -gt 0 ]] && python -m jsrl.plot "${cmp[@]}" --algorithms-only --layout fig4_5 --out "$dest/fig4_5.png"
if [[ ${#delta[@]} -gt 0 ]]; then
  python -m jsrl.table "${delta[@]}" --out "$dest/table_delta.md"
  python -m jsrl.plot "${delta[@]}" --layout fig4_2 --out "$dest/fig4_2.png"
fi
echo "== $dest: table.md, table_delta.md, fig*.png"
