#!/usr/bin/env bash
# Long fuzz runs (nightly + cargo-fuzz): every target for RUNS executions (default 10 million), no
# sanitizer (safe Rust; libFuzzer coverage only), inputs capped at 512 bytes (log files: 4 KiB, MF4 16 KiB). Prints one line per
# target: executions, exec/s, wall time, peak RSS. Exits non-zero on the first crash; the input
# is then in fuzz/artifacts/<target>/ — add it to tests/fuzz_regressions/ (see docs/reliability.md).
#   fuzz/run.sh                         # all targets, 10 M each
#   RUNS=1000000 fuzz/run.sh frame_decode
set -euo pipefail
cd "$(dirname "$0")"
RUNS=${RUNS:-10000000}
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=($(cargo +nightly fuzz list))
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR_FUZZ:-$PWD/target}
cargo +nightly fuzz build -O -s none >/dev/null
for t in "${TARGETS[@]}"; do
  log=$(mktemp)
  start=$(date +%s)
  case $t in log_mf4) ml=16384 ;; log_*) ml=4096 ;; *) ml=512 ;; esac  # a minimal MF4 file is ~8 KiB
  if ! cargo +nightly fuzz run -O -s none "$t" -- -runs="$RUNS" -max_len=$ml \
      -print_final_stats=1 >"$log" 2>&1; then
    tail -40 "$log"; echo "fuzz: $t FAILED (input in fuzz/artifacts/$t/)"; exit 1
  fi
  end=$(date +%s)
  n=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
  r=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log")
  m=$(sed -n 's/^stat::peak_rss_mb: *//p' "$log")
  c=$(grep -o 'corp: [0-9]*' "$log" | tail -1)
  echo "fuzz: $t executions=$n exec_per_s=$r wall_s=$((end-start)) peak_rss_mb=$m $c"
  rm -f "$log"
done
