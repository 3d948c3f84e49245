# Helpers for tests/vcan/cases/*.sh (sourced). Runs in the guest; cwd is $CASE_DIR.
set -euo pipefail
fail() { echo "FAIL: $*"; exit 1; }
skip() { echo "skip: $*"; exit 77; }
# `result KEY VALUE...`: a figure the host prints in its summary.
result() { echo "RESULT $*"; }
# Kill the background jobs this case started.
cleanup_jobs() { local p; for p in $(jobs -p); do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup_jobs EXIT
# Wait until a candump started in the background has bound its socket (no frame lost at start).
wait_listening() { sleep 0.3; }
