#!/usr/bin/env bash
# The project's test command (README). Installs what it needs, then runs every tier.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
cargo test --release 2>&1
echo "all tiers passed"
