#!/usr/bin/env bash
# An S3-compatible server for the tests: moto in server mode, pinned with its dependencies in
# requirements.txt, in a virtual environment this script makes (target/s3-venv, or $S3_VENV)
# on first use.
#
#   tools/s3/server.sh PORT          # serves http://127.0.0.1:PORT until killed
#   tools/s3/server.sh --check URL   # multipart, ranged reads and conditional writes (check.py)
set -euo pipefail
cd "$(dirname "$0")/../.."
here=tools/s3
venv=${S3_VENV:-target/s3-venv}
if [ ! -x "$venv/bin/moto_server" ] || ! cmp -s "$here/requirements.txt" "$venv/requirements.txt"; then
  (
    # Two tests may make it at once: one at a time, under a lock.
    mkdir -p "$(dirname "$venv")"
    exec 9>"$venv.lock"
    flock 9
    if [ ! -x "$venv/bin/moto_server" ] || ! cmp -s "$here/requirements.txt" "$venv/requirements.txt"; then
      rm -rf "$venv"
      python3 -m venv "$venv"
      "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$here/requirements.txt"
      cp "$here/requirements.txt" "$venv/requirements.txt"
    fi
  )
fi
if [ "${1:-}" = "--check" ]; then
  exec "$venv/bin/python" "$here/check.py" "$2"
fi
exec "$venv/bin/moto_server" -H 127.0.0.1 -p "$1"
