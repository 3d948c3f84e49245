#!/usr/bin/env bash
# Runs every command that prints JSON (or writes a data file) with two dogsync binaries on the same inputs
# and compares the outputs byte for byte, after dropping the keys that measure time (seconds, elapsed, ...).
# Usage: tools/compare-commands.sh OLD_BIN NEW_BIN   (run from the repository root; paths may be relative)
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 OLD_BIN NEW_BIN" >&2; exit 2; }
# the commands run in scratch directories: resolve both binaries from here first
old=$(realpath -e "$1") || { echo "$0: no binary at $1" >&2; exit 2; }
new=$(realpath -e "$2") || { echo "$0: no binary at $2" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
fail=0
strip() { # drop timing keys from JSON lines / objects
  python3 -c '
import json, sys
TIMING = ("seconds", "elapsed", "wall", "per_s", "duration_ms", "ms_per", "_us", "us_per", "_ns", "took")
def clean(v):
    if isinstance(v, dict):
        return {k: clean(x) for k, x in v.items() if not any(t in k for t in TIMING)}
    if isinstance(v, list):
        return [clean(x) for x in v]
    return v
text = sys.stdin.read()
try:
    print(json.dumps(clean(json.loads(text)), sort_keys=True))
except ValueError:
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            print(json.dumps(clean(json.loads(line)), sort_keys=True))
        except ValueError:
            print(line)
'
}
run() { # name, then the command's arguments
  local name=$1; shift
  local a b
  a=$(cd "$work/old" && "$old" "$@" 2>/dev/null | strip) || a="exit $?"
  b=$(cd "$work/new" && "$new" "$@" 2>/dev/null | strip) || b="exit $?"
  if [ "$a" == "$b" ]; then
    printf 'same    %-28s %s\n' "$name" "$(printf '%s' "$a" | wc -c) bytes"
  else
    printf 'DIFFER  %-28s\n' "$name"; diff <(printf '%s\n' "$a") <(printf '%s\n' "$b") | head -8 || true; fail=1
  fi
}
root=$(pwd)
for side in old new; do mkdir -p "$work/$side"; cp -r "$root/config" "$root/dbc" "$root/data" "$root/scenarios" "$work/$side/"; cp -r "$root/tests" "$work/$side/tests"; done
run prob-numerical      prob --model numerical --gear 3 --rig bench --dw 5 --p 300000 --json
run prob-analytical     prob --model analytical --gear 1 --rig vehicle --dw 2 --p 200000 --json
run map                 map --gear 2 --rig bench --dw 0:10:6 --p 104000:500000:5 --out map.csv --json
run stats               stats --json
run sim-demo            sim --json --svg demo.svg
run sim-mixed           sim --scenario mixed --shifts 200 --seed 3 --json
run sim-window          sim --scenario mixed --shifts 100 --seed 1 --algorithm window --json
run decode              decode tests/data/closed-loop.log --json
run decode-check        decode tests/data/closed-loop.log --check --json --message GBX_SENSORS
run identify            identify tests/data/bench-null-10s.log --json
run diagnose            diagnose tests/data/bench-null-10s.log --json --no-svg
run diagnose-stats      diagnose --stats data/engagement_statistics.csv --json
run replay-offline      replay tests/data/closed-loop.log --offline --json
run validate-gateway    validate --config config/gateway.toml
run validate-plant      validate --config config/plant.toml --scenario scenarios/launch_two_upshifts.toml
for cfg in config/bench/*.toml; do
  n=$(basename "$cfg" .toml)
  (cd "$work/old" && "$old" bench-session --config "$cfg" --out "bs-$n.log" >/dev/null 2>&1) || true
  (cd "$work/new" && "$new" bench-session --config "$cfg" --out "bs-$n.log" >/dev/null 2>&1) || true
  if cmp -s "$work/old/bs-$n.log" "$work/new/bs-$n.log"; then echo "same    bench-session $n"; else echo "DIFFER  bench-session $n"; fail=1; fi
  run "diagnose bench $n" diagnose "bs-$n.log" --json --no-svg
done
for cfg in config/sync/*.toml; do
  n=$(basename "$cfg" .toml)
  (cd "$work/old" && "$old" sync-session --config "$cfg" --out "ss-$n.log" >/dev/null 2>&1) || true
  (cd "$work/new" && "$new" sync-session --config "$cfg" --out "ss-$n.log" >/dev/null 2>&1) || true
  if cmp -s "$work/old/ss-$n.log" "$work/new/ss-$n.log"; then echo "same    sync-session $n"; else echo "DIFFER  sync-session $n"; fail=1; fi
done
(cd "$work/old" && "$old" curves --coarse --out lut-cmp --plots plots-cmp >/dev/null 2>&1) || true
(cd "$work/new" && "$new" curves --coarse --out lut-cmp --plots plots-cmp >/dev/null 2>&1) || true
if diff -rq "$work/old/lut-cmp" "$work/new/lut-cmp" >/dev/null; then echo "same    curves --coarse"; else echo "DIFFER  curves --coarse"; fail=1; fi
if cmp -s "$work/old/map.csv/map.csv" "$work/new/map.csv/map.csv" && cmp -s "$work/old/map.csv/map.svg" "$work/new/map.csv/map.svg"; then echo "same    map CSV and SVG"; else echo "DIFFER  map CSV and SVG"; fail=1; fi
[ $fail = 0 ] && echo "all outputs identical" || { echo "outputs differ"; exit 1; }
