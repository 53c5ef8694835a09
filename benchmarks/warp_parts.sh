# Sourced by device-tool scripts after device_setup.sh: brings warp-lang onto the GPU machine in
# parts. Its wheel (~150 MB) is more than one call may carry (64 MiB), so
# shared/tools/split-wheel.sh packs it into .warp/part.00, part.01, ... and warp_recut.sh re-cuts
# them so that part.00 fits beside .whl; carry ".whl" with part.00, then one part per call, back
# to back on the warm machine (it keeps /tmp between calls).
# Each call copies the parts it carries into /tmp/warp_parts; once all WARP_PARTS of them are
# there they are unpacked into /tmp/warp_site, which goes on PYTHONPATH (then and in every later
# call). DRY_RUN=1 (a CPU rehearsal) uses the system's warp, if any, and touches nothing.
if [[ -z ${DRY_RUN:-} ]]; then
  mkdir -p /tmp/warp_parts
  cp .warp/part.* /tmp/warp_parts/ 2>/dev/null
  have=$(ls /tmp/warp_parts | wc -l)
  if [[ ! -d /tmp/warp_site/warp && $have -ge ${WARP_PARTS:-3} ]]; then
    mkdir -p /tmp/warp_site && cat /tmp/warp_parts/part.* | xz -d | tar x -C /tmp/warp_site \
      && echo "warp-lang unpacked from $have parts"
  fi
  if [[ -d /tmp/warp_site/warp ]]; then
    export PYTHONPATH=/tmp/warp_site:$PYTHONPATH
  else
    echo "warp-lang: $have of ${WARP_PARTS:-3} parts on this machine"
  fi
fi
