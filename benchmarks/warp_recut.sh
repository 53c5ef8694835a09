#!/usr/bin/env bash
# Re-cut the parts of shared/tools/split-wheel.sh (43 MB each) so that gpu_speed.sh's calls can
# carry them: a call carries at most 64 MiB with the working tree, so part.00 (beside .whl) is
# 36 MB, part.01 56 MB, part.02 the rest. Usage, from the repository root, after
#   bash ../shared/tools/split-wheel.sh warp-lang==1.18.0 .warp
# run: bash benchmarks/warp_recut.sh .warp
set -eu
dir=${1:-.warp}
tmp=$(mktemp)
cat "$dir"/part.* > "$tmp" && rm "$dir"/part.*
head -c 36000000 "$tmp" > "$dir/part.00"
tail -c +36000001 "$tmp" | head -c 56000000 > "$dir/part.01"
tail -c +92000001 "$tmp" > "$dir/part.02"
cat "$dir"/part.* | cmp - "$tmp" && rm "$tmp" && ls -l "$dir"
