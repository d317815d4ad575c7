# Shared by the cluster benchmarks (tools/queue_bench.sh, tools/sse_bench.sh), sourced after
# they set $here (the repository root) and $CSSM (the binary): a temporary folder $tmp and the
# nodes' pids, removed and stopped on exit; `start ARGS…` runs `cssm serve ARGS…` on a free
# port and waits for /readyz (sets $base); `start_postgres` runs a PostgreSQL in $tmp/pg
# (initdb, pg_ctl; fsync on, as deployed) with a database `bench` (sets $pgport and $db);
# `psql_ DATABASE SQL`; `stop_nodes`.
[ -x "$CSSM" ] || { echo "no $CSSM: cargo build --release first" >&2; exit 1; }
pgbin=$("$here/tools/postgres/ensure.sh")
tmp=$(mktemp -d)
pids=()
run_pg() { if [ "$(id -u)" -eq 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi; }
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  if [ -f "$tmp/pg/PG_VERSION" ]; then
    run_pg "$pgbin/pg_ctl" -D "$tmp/pg" -m immediate stop >/dev/null 2>&1 || true
  fi
  rm -rf "$tmp"
}
trap cleanup EXIT
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

start() {
  local port log
  port=$(free_port)
  log="$tmp/node-$port.log"
  CSSM_LOG=warn "$CSSM" serve --addr "127.0.0.1:$port" "$@" 2>"$log" &
  pids+=($!)
  for _ in $(seq 300); do
    curl -sf "http://127.0.0.1:$port/readyz" >/dev/null 2>&1 && { base="http://127.0.0.1:$port"; return; }
    sleep 0.1
  done
  echo "a node did not start: $(cat "$log")" >&2
  exit 1
}

stop_nodes() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait "${pids[@]}" 2>/dev/null || true
  pids=()
}

psql_() { run_pg "$pgbin/psql" "postgres://cssm@127.0.0.1:$pgport/$1" -Atqc "$2"; }

start_postgres() {
  mkdir -p "$tmp/pg"
  if [ "$(id -u)" -eq 0 ]; then chown postgres:postgres "$tmp" "$tmp/pg"; fi
  run_pg "$pgbin/initdb" -A trust -U cssm -E UTF8 -D "$tmp/pg" >/dev/null
  pgport=$(free_port)
  run_pg "$pgbin/pg_ctl" -D "$tmp/pg" -o "-p $pgport -k $tmp -c listen_addresses=127.0.0.1 -c max_connections=200" -w -l "$tmp/pg.log" start >/dev/null
  psql_ postgres "CREATE DATABASE bench" >/dev/null
  db="postgres://cssm@127.0.0.1:$pgport/bench"
}
