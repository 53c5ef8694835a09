# Sourced at the end of a device-tool call that trained run directories under RUNS_ROOT: copies
# what jsrl.table and jsrl.plot read (config.json, group.json, metrics.*, summary.json) into
# $OUT/runs/, without the checkpoints (the replay buffers are far more than a call brings back).
( cd "${RUNS_ROOT:?}" && find . \( -name checkpoints -o -name tb \) -prune -o -type f \
    \( -name config.json -o -name group.json -o -name 'metrics.*' -o -name summary.json \) -print \
    | while read -r f; do mkdir -p "$OUT/runs/$(dirname "$f")" && cp "$f" "$OUT/runs/$f"; done )
echo "kept $(find "$OUT/runs" -type f | wc -l) files of $RUNS_ROOT in \$OUT/runs"
