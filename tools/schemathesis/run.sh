#!/usr/bin/env bash
# The contract, fuzzed: schemathesis (pinned in requirements.txt) generates requests from
# openapi.yaml against a live `cssm serve` and checks that no answer is a 5xx and that every
# answer (status, content type, headers, body) is one the document allows.
#
#   tools/schemathesis/run.sh            # from the repository root; about a minute
#   MAX_EXAMPLES=100 tools/schemathesis/run.sh
#
# It makes a virtual environment (target/schemathesis-venv, or $SCHEMATHESIS_VENV), starts
# the release binary on a free loopback port with a temporary data folder, runs, and stops
# the server whatever happens. The server reads CSSM_DATABASE_URL like any other setting:
# set it (to an empty PostgreSQL database, say) to fuzz that backend instead of SQLite.
set -euo pipefail
cd "$(dirname "$0")/../.."
here=tools/schemathesis
venv=${SCHEMATHESIS_VENV:-target/schemathesis-venv}
max_examples=${MAX_EXAMPLES:-15}

if [ ! -x "$venv/bin/schemathesis" ] || ! cmp -s "$here/requirements.txt" "$venv/requirements.txt"; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$here/requirements.txt"
  cp "$here/requirements.txt" "$venv/requirements.txt"
fi

# The binary exactly as `cargo test --release` builds it (a plain `cargo build` resolves
# other dependency features and would rebuild, and make the next test run rebuild again),
# in $CARGO_TARGET_DIR when that is set.
cargo test --release --no-run --quiet 2>/dev/null
bin=${CARGO_TARGET_DIR:-target}/release/cssm
data=$(mktemp -d)
log="$data/server.log"
server=
cleanup() {
  if [ -n "$server" ]; then kill -TERM "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true; fi
  rm -rf "$data"
}
trap cleanup EXIT

# Small limits keep the jobs that fuzzing starts short; the document does not depend on them.
CSSM_LOG=info "$bin" serve --addr 127.0.0.1:0 --data-dir "$data/data" \
  --max-frequency 8 --max-epochs 5 --max-upload-bytes 1048576 --workers 1 2>"$log" &
server=$!
addr=
for _ in $(seq 1 300); do
  addr=$(sed -n 's/.*listening.*addr=\([0-9.:]*\).*/\1/p' "$log" | head -n1)
  [ -n "$addr" ] && break
  kill -0 "$server" 2>/dev/null || { cat "$log"; exit 1; }
  sleep 0.1
done
[ -n "$addr" ] || { echo "the server did not start"; cat "$log"; exit 1; }
echo "schemathesis against http://$addr (max $max_examples examples per operation)"

# One worker: with two, CPython 3.11's ast.parse, called from two threads at once while
# hypothesis describes its filter lambdas, fails with "SystemError: AST constructor recursion
# depth mismatch" in the coverage phase (a race in the AST recursion-depth bookkeeping,
# apparently CPython gh-106905), which fails the run without any answer being wrong. One
# worker is no slower here (the server runs one job at a time).
"$venv/bin/schemathesis" run openapi.yaml --url "http://$addr" \
  --checks not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,response_schema_conformance \
  --phases examples,coverage,fuzzing \
  --max-examples "$max_examples" --seed 1 --workers 1 --request-timeout 30 \
  --generation-database none --no-color \
  --suppress-health-check all
