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
# wall-clock milliseconds, without forking `date` (a fork + exec costs tens of ms in the emulated guest)
now_ms() { local t=${EPOCHREALTIME/[.,]/}; echo $(( t / 1000 )); }
# ---- daemons (the closed-loop, fault and soak cases) ----
# RT: run a daemon with the real-time priority the gateway's systemd unit gives it
# (CPUSchedulingPolicy=fifo, CPUSchedulingPriority=40): on the emulated guest CPU the daemons would
# otherwise wait behind the capture and the case scripts. VCAN_RT_PRIO= (empty) runs them unchanged.
# Use as a command prefix, "${RT[@]}" CMD (chrt execs CMD: $! is the daemon's own pid).
VCAN_RT_PRIO=${VCAN_RT_PRIO-40}
RT=()
if [ -n "$VCAN_RT_PRIO" ]; then RT=(chrt -f "$VCAN_RT_PRIO"); fi
GW_CONFIG=${GW_CONFIG:-$REPO/config/gateway.toml}
PLANT_CONFIG=${PLANT_CONFIG:-$REPO/config/plant.toml}
# `start_gateway LOG [ARGS...]`: dogsync gateway in the background ($GW_PID); returns once it sends
# GW_CSB_CMD on ${GW_GEARBOX:-vcan1} (the look-up table may take a while under the emulated CPU).
start_gateway() {
  local log=$1; shift
  RUST_LOG=${RUST_LOG:-info} "${RT[@]}" "$DOGSYNC" gateway --config "$GW_CONFIG" "$@" >"$log" 2>&1 &
  GW_PID=$!
  wait_frame "${GW_GEARBOX:-vcan1}" 0CFF2003 120 || { tail -20 "$log"; fail "the gateway sent no GW_CSB_CMD within 120 s"; }
}
# `start_plant LOG SCENARIO [ARGS...]`: dogsync plant in the background ($PLANT_PID).
start_plant() {
  local log=$1 sc=$2; shift 2
  RUST_LOG=${RUST_LOG:-info} "${RT[@]}" "$DOGSYNC" plant --config "$PLANT_CONFIG" --scenario "$sc" "$@" >"$log" 2>&1 &
  PLANT_PID=$!
}
# `stop_gateway`: SIGTERM, wait; fails the case on a non-zero exit status.
stop_gateway() {
  kill -TERM "$GW_PID" 2>/dev/null || true
  local rc=0; wait "$GW_PID" || rc=$?
  [ $rc = 0 ] || fail "gateway exit status $rc after SIGTERM"
}
# `rss_kb PID`: resident set size from /proc (kB), empty when the process is gone.
rss_kb() { local l; while read -r l; do [[ $l == VmRSS:* ]] && { set -- $l; echo "$2"; return; }; done <"/proc/$1/status" 2>/dev/null; }
# `log_field LOG MESSAGE FIELD`: values of a structured field (`FIELD=VALUE`) on every line of a
# daemon's log containing MESSAGE, one per line (ANSI colours removed).
log_field() { sed 's/\x1b\[[0-9;]*m//g' "$1" | grep -F -- "$2" | grep -o "[ ]$3=[^ ]*" | cut -d= -f2- || true; }
# `count_lines LOG TEXT`: lines of a log containing TEXT.
count_lines() { grep -c -F -- "$2" "$1" || true; }
