#!/usr/bin/env bash
# Upload throughput to the blob store, the figure of issue 11 item 9 (not a timed test): the
# same large cloud POSTed to `cssm serve` with the default data folder and with
# `--blob-store s3://…` on moto (tools/s3/server.sh), N times each with fresh bytes (a new
# comment line, so nothing is deduplicated), each through curl; prints one JSON line per
# store with the median seconds and MB/s (the whole request: body streamed to the temporary
# file, parsed, stored, recorded).
#
#   tools/s3/bench_upload.sh [CLOUD] [N]     # CLOUD: a .ply/.xyz file (default: a 2M-point XYZ)
#
# Needs a release build (target/release/cssm, or $CSSM).
set -euo pipefail
cd "$(dirname "$0")/../.."
cssm=${CSSM:-${CARGO_TARGET_DIR:-target}/release/cssm}
n=${2:-5}
work=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; rm -rf "$work"; }
trap cleanup EXIT
cloud=${1:-}
if [ -z "$cloud" ]; then
  cloud=$work/cloud.xyz
  python3 - "$cloud" <<'PY'
import math, random, sys
random.seed(1)
with open(sys.argv[1], "w") as f:
    for i in range(2_000_000):
        z = random.uniform(-1, 1); t = random.uniform(0, 2 * math.pi); r = math.sqrt(1 - z * z)
        f.write(f"{r * math.cos(t):.6f} {r * math.sin(t):.6f} {z:.6f}\n")
PY
fi
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
s3port=$(free_port)
tools/s3/server.sh "$s3port" >/dev/null 2>&1 &
pids+=($!)
for _ in $(seq 600); do curl -s "http://127.0.0.1:$s3port" >/dev/null && break; sleep 0.5; done
curl -sf -X PUT "http://127.0.0.1:$s3port/bench" >/dev/null
export AWS_ENDPOINT_URL=http://127.0.0.1:$s3port AWS_ACCESS_KEY_ID=test AWS_SECRET_ACCESS_KEY=test AWS_REGION=us-east-1
bytes=$(stat -c %s "$cloud")
run() { # name, extra flags...
  local name=$1; shift
  local port; port=$(free_port)
  "$cssm" serve --addr "127.0.0.1:$port" --data-dir "$work/data-$name" --max-upload-bytes 4000000000 "$@" 2>"$work/$name.log" &
  local pid=$!
  pids+=($pid)
  for _ in $(seq 300); do curl -s "http://127.0.0.1:$port/healthz" >/dev/null && break; sleep 0.2; done
  local times=()
  for i in $(seq "$n"); do
    { printf '# run %s %s\n' "$name" "$i"; cat "$cloud"; } >"$work/body"
    local t
    t=$(curl -sf -o /dev/null -w '%{time_total}' -H 'Content-Type: application/octet-stream' \
      --data-binary @"$work/body" "http://127.0.0.1:$port/v1/clouds")
    times+=("$t")
  done
  kill "$pid"
  printf '%s\n' "${times[@]}" | python3 -c "
import json, statistics, sys
t = [float(x) for x in sys.stdin]
m = statistics.median(t)
print(json.dumps({'store': '$name', 'bytes': $bytes, 'runs': len(t), 'median_s': round(m, 3), 'min_s': round(min(t), 3), 'mb_per_s': round($bytes / m / 1e6, 1)}))"
}
run folder
run s3 --blob-store "s3://bench/run"
