#!/usr/bin/env bash
# Builds the Debian package: target/debian/dogsync_<version>_<arch>.deb (`cargo deb`, installed
# with `cargo install --locked cargo-deb` when missing). Arguments go to cargo deb, e.g.
# `--target aarch64-unknown-linux-gnu` for the arm64 package.
set -euo pipefail
cd "$(dirname "$0")/../.."
packaging/deb/stage.sh
command -v cargo-deb >/dev/null || cargo install --locked cargo-deb@3.8.0
exec cargo deb -p dogsync "$@"
