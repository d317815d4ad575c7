#!/usr/bin/env bash
# SSE fan-out (issue 11's benchmark; figures for the note, not a test): N followers (default
# 1000) on one job's event stream, in two setups:
#   1. cluster mode: two --role api nodes (the followers spread over both) and one --role
#      worker on a PostgreSQL started here in a temporary folder (initdb, pg_ctl; fsync on):
#      every event reaches the followers through NOTIFY, the node's relay and the table;
#   2. the single-node default: one `cssm serve` on SQLite, all N followers on it.
# The job: f = 12, 60 epochs on igea-50k, a progress event every 0.05 s, queued behind one
# that keeps the one worker busy while the followers connect. Each row's insert
# time is recorded for the measure only (a column with a clock default on PostgreSQL, a
# trigger on SQLite, both added to this run's throwaway database); a delivery's latency is
# its arrival at the follower minus its row's insert, counted over the events stored after
# the follower's stream opened. Followers: tools/sse_followers.py (asyncio, in
# $FOLLOWER_PROCESSES processes, default 2; its CPU time is reported: on a small machine the
# clients share the cores with the servers).
# Usage: tools/sse_bench.sh [N]. Needs target/release/cssm (or $CSSM), python3, sqlite3 and
# PostgreSQL's server programs (tools/postgres/ensure.sh). Prints one JSON line per setup.
set -euo pipefail
N=${1:-1000}
here=$(cd "$(dirname "$0")/.." && pwd)
CSSM=${CSSM:-${CARGO_TARGET_DIR:-$here/target}/release/cssm}
CLOUD=${CLOUD:-$here/../shared/data/igea-50k.ply}
. "$here/tools/bench_nodes.sh"
ulimit -n "$(ulimit -Hn)"
json_field() { python3 -c "import json,sys; print(json.load(sys.stdin)[\"$1\"])"; }

# Uploads the cloud to $1 and queues two jobs: one that keeps the one worker busy while the
# N followers connect (over the bases $2…) to the second, the measured one, which they
# follow until it ends; sets $job.
run() {
  local api=$1 cloud
  shift
  cloud=$(curl -sf -X POST --data-binary @"$CLOUD" -H 'Content-Type: application/octet-stream' \
    "$api/v1/clouds" | json_field id)
  curl -sf -o /dev/null -X POST -H 'Content-Type: application/json' \
    -d "{\"cloud_id\": \"$cloud\", \"frequency\": 12, \"epochs\": 40, \"coarse_to_fine\": false, \"refine_iterations\": 0, \"seed\": 2}" \
    "$api/v1/jobs"
  job=$(curl -sf -X POST -H 'Content-Type: application/json' \
    -d "{\"cloud_id\": \"$cloud\", \"frequency\": 12, \"epochs\": 60, \"coarse_to_fine\": false, \"refine_iterations\": 2}" \
    "$api/v1/jobs" | json_field id)
  python3 "$here/tools/sse_followers.py" follow "$job" "$N" "$tmp/run.json" "$@"
}

report() {
  local label=$1
  python3 "$here/tools/sse_followers.py" report "$tmp/run.json" "$tmp/appended.tsv" \
    "$label (load average before: $load0)"
}

settings=(--progress-interval-s 0.05 --queue-capacity 1000 --max-queued-per-owner 0)

# 1. PostgreSQL, two API nodes, one worker.
start_postgres
mkdir -p "$tmp/shared"
start --role api --node-id api-0 --database-url "$db" --data-dir "$tmp/shared" "${settings[@]}"
api0=$base
start --role api --node-id api-1 --database-url "$db" --data-dir "$tmp/shared" "${settings[@]}"
api1=$base
start --role worker --node-id worker-0 --database-url "$db" --data-dir "$tmp/shared" --workers 1 "${settings[@]}"
psql_ bench "ALTER TABLE job_events ADD COLUMN bench_appended_at double precision DEFAULT extract(epoch FROM clock_timestamp())" >/dev/null
load0=$(cut -d' ' -f1 /proc/loadavg)
run "$api0" "$api0" "$api1"
psql_ bench "SELECT seq || chr(9) || bench_appended_at FROM job_events WHERE job_id = '$job' ORDER BY seq" > "$tmp/appended.tsv"
report "postgres, 2 api nodes + 1 worker, followers split over both api nodes"
stop_nodes

# 2. The single-node default: SQLite in the data folder, the API and the worker in one process.
mkdir -p "$tmp/single"
start --data-dir "$tmp/single" --workers 1 "${settings[@]}"
sqlite3 "$tmp/single/cssm.sqlite" "PRAGMA busy_timeout = 5000;
  ALTER TABLE job_events ADD COLUMN bench_appended_at REAL;
  CREATE TRIGGER bench_appended AFTER INSERT ON job_events BEGIN
    UPDATE job_events SET bench_appended_at = (julianday('now') - 2440587.5) * 86400.0
     WHERE job_id = NEW.job_id AND seq = NEW.seq;
  END;" >/dev/null
load0=$(cut -d' ' -f1 /proc/loadavg)
run "$base" "$base"
sqlite3 -separator $'\t' "$tmp/single/cssm.sqlite" "SELECT seq, bench_appended_at FROM job_events WHERE job_id = '$job' ORDER BY seq" > "$tmp/appended.tsv"
report "sqlite, one node (the default), every follower on it"
echo "{\"cpu\": \"$(lscpu | sed -n 's/^Model name: *//p' | head -1)\", \"cores\": $(nproc), \"load_1m_after\": $(cut -d' ' -f1 /proc/loadavg)}"
