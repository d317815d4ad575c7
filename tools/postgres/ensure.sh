#!/usr/bin/env bash
# PostgreSQL's server programs from Debian's `postgresql` package, for the tests (which start
# their own server in a temporary folder, on their own port, with initdb and pg_ctl). Installs
# the package when no initdb is found and this runs as root (as in CI); prints the folder of
# the server programs. Also `openssl` (the TLS test makes its certificates with it), when it
# is missing.
set -euo pipefail
find_bin() {
  ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n1
}
bin=$(find_bin)
if [ -z "$bin" ] || [ ! -x "$bin/initdb" ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "PostgreSQL's server programs are missing: apt-get install postgresql (as root)" >&2
    exit 1
  fi
  (
    exec 9>/tmp/cssm-postgres-install.lock
    flock 9
    if [ -z "$(find_bin)" ]; then
      export DEBIAN_FRONTEND=noninteractive
      apt-get update -qq >&2
      apt-get install -y -qq --no-install-recommends postgresql >&2
    fi
  )
  bin=$(find_bin)
fi
if ! command -v openssl >/dev/null 2>&1; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "openssl is missing: apt-get install openssl (as root)" >&2
    exit 1
  fi
  (
    exec 9>/tmp/cssm-postgres-install.lock
    flock 9
    if ! command -v openssl >/dev/null 2>&1; then
      export DEBIAN_FRONTEND=noninteractive
      apt-get update -qq >&2
      apt-get install -y -qq --no-install-recommends openssl >&2
    fi
  )
fi
echo "$bin"
