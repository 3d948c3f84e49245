# Helpers for tests/vcan/cases/*.sh (sourced). Runs in the guest; cwd is $CASE_DIR.
set -euo pipefail
fail() { echo "FAIL: $*"; exit 1; }
skip() { echo "skip: $*"; exit 77; }
# `result KEY VALUE...`: a figure the host prints in its summary.
result() { echo "RESULT $*"; }
# Kill the background jobs this case started.
cleanup_jobs() { local p; for p in $(jobs -p); do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup_jobs EXIT
# Number of CAN_RAW receivers bound in the kernel (all interfaces, with or without filters).
# (bash builtins only: spawning processes is slow in the emulated guest under load)
can_receivers() {
  local n=0 l f
  for f in /proc/net/can/rcvlist_*; do
    while IFS= read -r l; do [[ $l == *" raw" ]] && n=$((n + 1)); done <"$f"
  done
  echo $n
}
# `listen CMD...`: start a receiving command in the background ($LAST_PID) and return once it has
# bound its CAN socket, so that no frame sent afterwards is missed (fixed sleeps are flaky here).
listen() {
  local n0 i
  n0=$(can_receivers)
  "$@" &
  LAST_PID=$!
  for i in $(seq 200); do
    [ "$(can_receivers)" -gt "$n0" ] && { sleep 0.05; return 0; }
    kill -0 "$LAST_PID" 2>/dev/null || return 0 # already done (or failed): nothing to wait for
    sleep 0.025
  done
  echo "warning: $1 bound no CAN socket within 5 s"
}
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
  listen candump -L -r 8388608 "$@" >"$f"
  CAPTURE_PID=$LAST_PID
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
