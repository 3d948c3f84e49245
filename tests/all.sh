#!/usr/bin/env bash
# The project's test command (README). Installs what it needs, then runs every tier.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
# Host tools some Rust tests call (they skip without them): systemd-analyze for the unit tests.
if ! command -v systemd-analyze >/dev/null; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends systemd >/dev/null
fi
cargo test --release 2>&1
# CAN codec vs cantools, candump files vs python-can / canplayer syntax (installs what it needs).
tests/can/tools.sh
# systemd units in systemd/ pass `systemd-analyze verify` (host; installs systemd if missing).
tests/systemd/verify.sh
# The Debian package: cargo deb, lintian, installed into a clean bookworm root (installs what it needs).
tests/deb/run.sh
# arm64: cross-built with Debian's cross linker, tests and sim under qemu-user (installs what it needs).
tests/arm64/run.sh
# Closed loop over real SocketCAN (vcan) inside a qemu VM; installs its own packages. Keep last.
tests/vcan/run.sh
echo "all tiers passed"
