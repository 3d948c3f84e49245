#!/usr/bin/env bash
# Writes the files of the Debian package that differ from the repository's by their paths only, into
# packaging/deb/stage/ (not versioned): config/gateway.toml and config/plant.toml with the paths of
# the installed layout (/etc/dogsync/dbc/, /usr/share/dogsync/scenarios/) and the systemd unit with
# the binary at /usr/bin/dogsync. Run before `cargo deb` (packaging/deb/build.sh does both).
set -euo pipefail
cd "$(dirname "$0")/../.."
out=packaging/deb/stage
rm -rf "$out"; mkdir -p "$out"
# edit one file, and fail if a pattern that must change does not occur (the source moved on)
edit() { # edit SRC DEST SED_EXPR...
  local src=$1 dst=$2; shift 2
  cp "$src" "$dst"
  local e
  for e in "$@"; do
    local from=${e#s#}; from=${from%%#*}
    grep -q -- "$from" "$dst" || { echo "stage.sh: '$from' not found in $src" >&2; exit 1; }
    sed -i -e "$e" "$dst"
  done
}
edit config/gateway.toml "$out/gateway.toml" 's#"\.\./dbc/#"dbc/#g'
edit config/plant.toml "$out/plant.toml" 's#"\.\./dbc/#"dbc/#g' 's#"\.\./scenarios/#"/usr/share/dogsync/scenarios/#g'
edit systemd/dogsync-gateway.service "$out/dogsync-gateway.service" 's#/usr/local/bin/dogsync#/usr/bin/dogsync#g'
