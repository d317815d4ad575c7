#!/usr/bin/env bash
# Jobs through the queue per second (issue 11's benchmark; a figure for the note, not a test):
# N tiny jobs (f = 1, 1 epoch, refine off, on a 500-point cloud) submitted 8 at a time, timed
# from the first submission to the last success.
#   1. cluster mode: one --role api node and four --role worker nodes (--workers 1 each) on a
#      PostgreSQL started here in a temporary folder (initdb, pg_ctl; fsync on, as deployed);
#   2. the single-node default: one `cssm serve` on SQLite with --workers 4.
# Usage: tools/queue_bench.sh [N] (default 200). Needs target/release/cssm (or $CSSM) and
# PostgreSQL's server programs (tools/postgres/ensure.sh). Prints one JSON line per setup.
set -euo pipefail
N=${1:-200}
here=$(cd "$(dirname "$0")/.." && pwd)
CSSM=${CSSM:-${CARGO_TARGET_DIR:-$here/target}/release/cssm}
. "$here/tools/bench_nodes.sh"

# A 500-point cloud on the unit sphere (a golden spiral: deterministic).
awk 'BEGIN { n = 500; pi = 3.141592653589793; g = pi * (3 - sqrt(5));
  for (i = 0; i < n; i++) { y = 1 - 2 * (i + 0.5) / n; r = sqrt(1 - y * y); t = g * i;
    printf "%.6f %.6f %.6f\n", r * cos(t), y, r * sin(t) } }' > "$tmp/cloud.xyz"

# Submits N jobs to $1, 8 at a time; waits until $2 (a node's /metrics) counts N succeeded.
run() {
  local api=$1 metrics=$2 label=$3 cloud t0 t1 done
  cloud=$(curl -sf -X POST --data-binary @"$tmp/cloud.xyz" -H 'Content-Type: application/octet-stream' \
    "$api/v1/clouds" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
  t0=$(date +%s.%N)
  seq "$N" | xargs -P 8 -I{} curl -sf -o /dev/null -X POST -H 'Content-Type: application/json' \
    -d "{\"cloud_id\": \"$cloud\", \"frequency\": 1, \"epochs\": 1, \"refine_iterations\": 0, \"coarse_to_fine\": false, \"seed\": {}}" \
    "$api/v1/jobs"
  while :; do
    done=$(curl -sf "$metrics/metrics" | awk '/^cssm_jobs\{state="succeeded"\}/ { print $2 }')
    [ "${done:-0}" -ge "$N" ] && break
    sleep 0.02
  done
  t1=$(date +%s.%N)
  python3 -c "import json; n=$N; s=$t1-$t0; print(json.dumps({'setup': '$label', 'jobs': n, 'seconds': round(s, 3), 'jobs_per_s': round(n / s, 1), 'cores': $(nproc), 'load_1m': $(cut -d' ' -f1 /proc/loadavg)}))"
}

limits=(--queue-capacity 100000 --max-queued-per-owner 0 --progress-interval-s 1)

# 1. PostgreSQL, one API node, four workers.
start_postgres
mkdir -p "$tmp/shared"
start --role api --database-url "$db" --data-dir "$tmp/shared" "${limits[@]}"
api=$base
for _ in 1 2 3 4; do
  start --role worker --database-url "$db" --data-dir "$tmp/shared" --workers 1 "${limits[@]}"
done
run "$api" "$api" "postgres, 1 api node + 4 workers (--workers 1 each)"
stop_nodes

# 2. The single-node default: SQLite in the data folder, four workers in one process.
mkdir -p "$tmp/single"
start --data-dir "$tmp/single" --workers 4 "${limits[@]}"
run "$base" "$base" "sqlite, one node (--workers 4)"
