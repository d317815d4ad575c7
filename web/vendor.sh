#!/bin/sh
# Regenerates web/vendor/ from the npm packages pinned in web/package-lock.json: the page's
# only front-end library is three.js, and `cargo build` embeds these copies, so building the
# binary needs neither npm nor the network. Run it after changing three's version
# (`npm install --save-exact three@X` in web/), then commit web/vendor/.
#
#   web/vendor.sh            # npm ci into a temporary folder, copy the files, remove it
#
# tests/web.rs runs the same `npm ci` and checks that every file here is byte-identical to
# the lockfile's package (and that nothing else is here).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cp "$here/package.json" "$here/package-lock.json" "$tmp/"
(cd "$tmp" && npm ci --no-audit --no-fund --loglevel=error --ignore-scripts)
rm -rf "$here/vendor"
while read -r file; do
  [ -n "$file" ] || continue
  mkdir -p "$here/vendor/$(dirname "$file")"
  cp "$tmp/node_modules/$file" "$here/vendor/$file"
done < "$here/vendor.list"
echo "vendored $(wc -l < "$here/vendor.list") files into $here/vendor"
