#!/usr/bin/env bash
# The Poisson reference of `cssm bench --shapes --anchor`: Open3D's screened Poisson
# (pinned with everything it pulls in, in requirements.txt) on one cloud, QEM-decimated to
# the given vertex counts. Arguments go to anchor.py; its JSON is the last line of stdout.
#
#   tools/anchor/run.sh ../shared/data/igea-50k.ply --vertices 2562,10242 --out /tmp/anchor
#
# On first use it makes a virtual environment in tools/anchor/.venv (or $ANCHOR_VENV; about
# 630 MiB, gitignored) under a file lock, so concurrent runs install once; it reinstalls when
# requirements.txt changes. Open3D's library needs libusb-1.0: when it is missing and this
# runs as root with apt-get, it installs Debian's libusb-1.0-0, otherwise it says so and stops.
# Python >= 3.9 (the pins were checked with 3.11). Everything but the JSON goes to stderr.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
venv=${ANCHOR_VENV:-$here/.venv}

ready() {
  [ -x "$venv/bin/python" ] && cmp -s "$here/requirements.txt" "$venv/requirements.txt"
}

if ! ready; then
  exec 9>"$here/.install.lock"
  flock 9
  if ! ready; then
    echo "anchor: installing Open3D into $venv (first use; a few minutes)" >&2
    rm -rf "$venv"
    python3 -m venv "$venv" >&2
    "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$here/requirements.txt" >&2
    # Written last: an interrupted install is redone next time.
    cp "$here/requirements.txt" "$venv/requirements.txt"
  fi
  exec 9>&-
fi

if ! "$venv/bin/python" -c 'import open3d' 2>/dev/null; then
  if ! "$venv/bin/python" -c 'import open3d' 2>&1 | grep -q 'libusb-1.0'; then
    "$venv/bin/python" -c 'import open3d' >&2
    exit 1
  fi
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "anchor: Open3D needs libusb-1.0; installing Debian's libusb-1.0-0" >&2
    (apt-get install -y -qq libusb-1.0-0 || { apt-get update -qq && apt-get install -y -qq libusb-1.0-0; }) >&2
  else
    echo "anchor: Open3D needs libusb-1.0 (Debian/Ubuntu: apt-get install libusb-1.0-0)" >&2
    exit 1
  fi
fi

exec "$venv/bin/python" "$here/anchor.py" "$@"
