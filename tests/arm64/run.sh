#!/usr/bin/env bash
# arm64: `cargo build --release --target aarch64-unknown-linux-gnu` with Debian's cross linker
# (.cargo/config.toml), then the unit and integration tests and `dogsync sim` under qemu-user.
# The integration tests start the dogsync binary (and their own children): the kernel runs those
# aarch64 binaries through qemu-user's binfmt_misc entry (qemu-user-static, enabled here), with
# QEMU_LD_PREFIX pointing at Debian's arm64 libc. `sim` must print exactly what the host's build prints.
#
# Installs what it needs on a fresh Debian machine (root): gcc-aarch64-linux-gnu,
# libc6-dev-arm64-cross, qemu-user-static, binfmt-support, and the rustup target. Where one of them
# cannot be had, it says so in one line and skips (exit 0).
# Which tests: the unit tests of dogsync, dogsync-base, -can, -sync and -plant, and the integration
# tests of the daemons and the CLI (closed_loop_daemons, gateway_daemon, decode_cli). Left to the
# native `cargo test`: dogsync-physics and dogsync-diagnose unit tests and the other integration
# tests (numeric fits and grids, fault-injection and fuzz corpora: 10-50x slower emulated, the
# physics unit tests still ran after 400 s here), and bus::tests::candump_replay_keeps_recorded_timing_scaled_
# without_drift (a wall-clock pacing bound that emulation cannot meet). ARM64_TESTS="..." replaces
# the dogsync selection (ARM64_TESTS="" runs every dogsync test).
# Ends with `arm64: N passed, M failed`.
set -euo pipefail
cd "$(dirname "$0")/../.."
T=aarch64-unknown-linux-gnu
TARGET=${CARGO_TARGET_DIR:-target}
TARGET=$(mkdir -p "$TARGET" && cd "$TARGET" && pwd -P)
WORK=$TARGET/arm64-test
t0=$(date +%s)
log() { echo "arm64: $*"; }
skip() { echo "arm64: skipped: $*"; exit 0; }

# ---- install --------------------------------------------------------------------------------------
need=()
command -v aarch64-linux-gnu-gcc >/dev/null || need+=(gcc-aarch64-linux-gnu)
[ -e /usr/aarch64-linux-gnu/lib/libc.so.6 ] || need+=(libc6-dev-arm64-cross)
command -v qemu-aarch64-static >/dev/null || need+=(qemu-user-static)
command -v update-binfmts >/dev/null || need+=(binfmt-support)
if [ ${#need[@]} -gt 0 ]; then
  log "installing ${need[*]}"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null; } \
    || skip "cannot install ${need[*]} (apt-get failed)"
fi
if ! rustup target list --installed 2>/dev/null | grep -qx $T; then
  rustup target add $T >/dev/null 2>&1 || skip "cannot install the Rust target $T (rustup target add failed)"
fi
# binfmt_misc: children the tests start (the dogsync binary) are aarch64 too
[ -e /proc/sys/fs/binfmt_misc/status ] || mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc 2>/dev/null || true
[ -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ] || update-binfmts --enable qemu-aarch64 >/dev/null 2>&1 || true
grep -qx enabled /proc/sys/fs/binfmt_misc/qemu-aarch64 2>/dev/null \
  || skip "no binfmt_misc entry for aarch64 (the tests start aarch64 binaries); mount binfmt_misc and run update-binfmts --enable qemu-aarch64"
export QEMU_LD_PREFIX=/usr/aarch64-linux-gnu
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64-static -L $QEMU_LD_PREFIX"
mkdir -p "$WORK"
pass=0; fail=0
ok() { pass=$((pass+1)); echo "PASS $*"; }
bad() { fail=$((fail+1)); echo "FAIL $*"; }

# ---- build ----------------------------------------------------------------------------------------
tb=$(date +%s)
if cargo build --release --quiet --target $T --bins 2>"$WORK/build.err"; then
  bin=$TARGET/$T/release/dogsync
  ok "cargo build --release --target $T ($(( $(date +%s) - tb )) s): $(file -b "$bin" | cut -d, -f1,2), $(stat -c %s "$bin") bytes"
else
  tail -30 "$WORK/build.err"; bad "cargo build --release --target $T"; echo "arm64: $pass passed, $fail failed"; exit 1
fi

# ---- tests under qemu-user ------------------------------------------------------------------------
tt=$(date +%s)
# shellcheck disable=SC2086
ARM64_TESTS=${ARM64_TESTS-"--lib --bins --test closed_loop_daemons --test gateway_daemon --test decode_cli"}
runs=(
  "-p dogsync $ARM64_TESTS"
  "-p dogsync-base -p dogsync-can -p dogsync-sync -p dogsync-plant --lib -- --skip candump_replay_keeps_recorded_timing_scaled_without_drift"
)
for r in "${runs[@]}"; do
  tt=$(date +%s)
  # shellcheck disable=SC2086
  if cargo test --release --target $T $r >"$WORK/test.out" 2>&1; then
    ok "cargo test --release --target $T $r under qemu-user ($(( $(date +%s) - tt )) s): $(awk '/^test result:/{p+=$4; f+=$6; i+=$8} END{print p" passed, "f" failed, "i" ignored"}' "$WORK/test.out") in $(grep -c '^test result:' "$WORK/test.out") test binaries"
  else
    grep -E '^(test .* FAILED|failures:|---- |thread .* panicked|error)' "$WORK/test.out" | head -40
    tail -20 "$WORK/test.out"; bad "cargo test --release --target $T $r under qemu-user ($(( $(date +%s) - tt )) s)"
  fi
done

# ---- sim: the same output on both architectures ---------------------------------------------------
host=${ARM64_HOST_DOGSYNC:-$TARGET/release/dogsync}   # the host build to compare with
[ -x "$host" ] || cargo build --release --quiet --bin dogsync
args=(sim --scenario mixed --shifts 200 --seed 3 --json)
ts=$(date +%s)
if "$bin" "${args[@]}" >"$WORK/sim-arm64.json" 2>"$WORK/sim-arm64.err"; then
  "$host" "${args[@]}" >"$WORK/sim-host.json" 2>/dev/null
  if cmp -s "$WORK/sim-arm64.json" "$WORK/sim-host.json"; then
    ok "dogsync ${args[*]} under qemu-user ($(( $(date +%s) - ts )) s): identical to the host's ($(wc -c <"$WORK/sim-host.json") bytes)"
  else
    diff "$WORK/sim-host.json" "$WORK/sim-arm64.json" | head -20; bad "dogsync sim: arm64 output differs from the host's"
  fi
else
  tail -20 "$WORK/sim-arm64.err"; bad "dogsync ${args[*]} under qemu-user"
fi
log "total $(( $(date +%s) - t0 )) s"
echo "arm64: $pass passed, $fail failed"
[ $fail = 0 ]
