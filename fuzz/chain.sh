#!/usr/bin/env bash
# Runs targets one after another, each for its own seconds (default: all, 600 s each):
#   fuzz/chain.sh [TARGET[:SECONDS]...]
cd "$(dirname "$0")"
specs=("$@"); [ ${#specs[@]} -eq 0 ] && specs=(ply gltf glb obj xyz detect job_json)
for s in "${specs[@]}"; do
  t=${s%%:*}; secs=600; [[ $s == *:* ]] && secs=${s##*:}
  echo "=== $t ${secs}s from $(date -u +%H:%M:%S)"
  ./run.sh "$t" "$secs" > /dev/null 2>&1 || echo "=== $t exited $? at $(date -u +%H:%M:%S)"
done
echo "=== done $(date -u +%H:%M:%S)"
