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
CANLOG="python3 $REPO/tests/vcan/canlog.py"
# `need_dogsync SUB...`: skip the case while a dogsync subcommand does not exist yet.
need_dogsync() {
  local s
  [ -x "$DOGSYNC" ] || skip "no dogsync binary at $DOGSYNC"
  for s in "$@"; do "$DOGSYNC" "$s" --help >/dev/null 2>&1 || skip "dogsync $s does not exist yet"; done
}
# `capture_start FILE IFACE...`: independent candump capture (log form, kernel timestamps, big buffer).
capture_start() {
  local f=$1; shift
  candump -L -r 8388608 "$@" >"$f" &
  CAPTURE_PID=$!
  wait_listening
}
# `capture_stop`: call once the traffic of interest is over. candump, slow under the VM's emulated
# CPU, may still be reading queued frames, and it exits on SIGINT without draining its socket, so
# wait until the file has not grown for 1 s (candump writes in 4 KiB blocks) before stopping it.
capture_stop() {
  local f=/proc/$CAPTURE_PID/fd/1 last=-1 size quiet=0 i
  for i in $(seq 60); do
    size=$(stat -L -c %s "$f" 2>/dev/null || echo gone)
    [ "$size" = gone ] && break
    if [ "$size" = "$last" ]; then quiet=$((quiet+1)); [ $quiet -ge 2 ] && break; else quiet=0; fi
    last=$size; sleep 0.5
  done
  kill -INT "$CAPTURE_PID" 2>/dev/null || true; wait "$CAPTURE_PID" 2>/dev/null || true
}
# `wait_frame IFACE ID_HEX SECONDS`: wait until a frame with that 29-bit id appears on IFACE.
# (candump -T exits 0 on timeout too, so look at what it printed)
wait_frame() { [ -n "$(candump -L -n 1 -T $(( ${3:-30} * 1000 )) "$1,$2:1FFFFFFF")" ]; }
# monotonic milliseconds
now_ms() { echo $(( $(date +%s%N) / 1000000 )); }
