#!/usr/bin/env bash
# Unpack one gpu_call.sh (gpu_evidence.sh) call's runs.tar.gz into DEST and draw its tables and figures.
#   bash experiments/collect_gpu.sh FILES_AT DEST
# FILES_AT: the folder the device tool copied $OUT to (runs.tar.gz, gpu.txt, evidence_log.txt).
set -euo pipefail
src=$1 dest=$2
mkdir -p "$dest"
tar xzf "$src/runs.tar.gz" -C "$dest"
cp "$src"/gpu.txt "$src"/evidence_log.txt "$dest"/ 2>/dev/null || true
d=$dest
meta=(); cmp=()
for a in sac_lag rcpo_sac rcpo_meta_sac meta_sac_lag meta_sac_lag_nl; do [[ -d $d/$a/run ]] && meta+=("$d/$a/run"); done
for a in sorl asorl sac_c sac_lag; do [[ -d $d/$a/run ]] && cmp+=("$d/$a/run"); done
all=("${meta[@]}" "${cmp[@]:0:3}")
python -m jsrl.table "${all[@]}" --out "$d/table.md"
[[ ${#meta[@]} -gt 0 ]] && python -m jsrl.plot "${meta[@]}" --layout fig3_3 --out "$d/fig3_3.png"
[[ ${#cmp[@]} -gt 0 ]] && python -m jsrl.plot "${cmp[@]}" --layout fig4_5 --out "$d/fig4_5.png"
for sweep in "$d"/sorl_delta*/; do  # sorl_delta (this task) or sorl_delta_<other task>
  [[ -d $sweep/run ]] || continue
  tag=$(basename "$sweep"); tag=${tag#sorl_delta}
  python -m jsrl.table "$sweep/run" --out "$d/table_delta$tag.md"
  python -m jsrl.plot "$sweep/run" --layout fig4_2 --out "$d/fig4_2$tag.png"
done
echo "== $d: table.md, fig*.png"
