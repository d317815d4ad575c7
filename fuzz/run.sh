#!/usr/bin/env bash
# Runs one fuzz target for SECONDS (default 600) with the project's limits, on one core:
#   fuzz/run.sh TARGET [SECONDS] [extra libFuzzer flags...]
# It runs the binary `cargo +nightly fuzz build` left (building it first when missing), so
# that editing the crate while a chain of runs goes on does not rebuild in the middle.
# New corpus entries go to fuzz/corpus/TARGET (ignored by git), findings to
# fuzz/artifacts/TARGET, the log to fuzz/logs/TARGET.log.
set -euo pipefail
cd "$(dirname "$0")"
target=$1; secs=${2:-600}; shift; shift || true
bin=target/x86_64-unknown-linux-gnu/release/$target
[ -x "$bin" ] || cargo +nightly fuzz build "$target"
mkdir -p "corpus/$target" "artifacts/$target" logs
"$bin" -artifact_prefix="artifacts/$target/" "corpus/$target" "seeds/$target" \
  -dict="dicts/$target.dict" -max_total_time="$secs" -print_final_stats=1 \
  -rss_limit_mb=1024 -malloc_limit_mb=256 -max_len=1048576 -timeout=10 "$@" \
  2>&1 | tee "logs/$target.log"
