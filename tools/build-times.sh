#!/usr/bin/env bash
# Build times of a checkout: a clean release build, then the rebuild after touching one CLI file and
# after touching one physics file (seconds, wall clock). Uses its own target directory, removed first.
# Usage: tools/build-times.sh CHECKOUT CLI_FILE PHYSICS_FILE   (files relative to CHECKOUT)
# e.g.   tools/build-times.sh . src/cli/prob.rs crates/physics/src/numerical.rs
set -euo pipefail
[ $# -eq 3 ] || { echo "usage: $0 CHECKOUT CLI_FILE PHYSICS_FILE" >&2; exit 2; }
cd "$1"
for f in "$2" "$3"; do [ -f "$f" ] || { echo "$0: no file $f in $1" >&2; exit 2; }; done
export CARGO_TARGET_DIR="$PWD/target-build-times"
rm -rf "$CARGO_TARGET_DIR"
timed() {
  local s e
  s=$(date +%s.%N)
  cargo build --release >/dev/null 2>&1 || { echo "$0: cargo build --release failed in $PWD" >&2; exit 1; }
  e=$(date +%s.%N)
  awk -v s="$s" -v e="$e" 'BEGIN { printf "%.1f", e - s }'
}
clean=$(timed)
touch "$2"; cli=$(timed)
touch "$3"; physics=$(timed)
echo "clean ${clean} s, after touching $2 ${cli} s, after touching $3 ${physics} s"
rm -rf "$CARGO_TARGET_DIR"
