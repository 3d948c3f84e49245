# Bus-level fault: the gateway is killed (SIGKILL) in the middle of the 1 -> 3
# upshift and restarted. There is no systemd in the VM: a supervisor loop emulates the unit's
# Restart=on-failure with RestartSec=500ms (systemd/dogsync-gateway.service): it restarts the
# gateway 0.5 s after any non-zero exit. The plant keeps running.
# Pass: during the gap the plant's 50 ms command timeout puts it in its safe state (its log counts
# the timeout, at 50 ms after the last command), the restarted gateway never actuates from stale or
# invalid inputs, and every synchronization ends engaged; the one after the restart with exactly
# one load phase and one dog enable.
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant
SC=$CASE_DIR/long.toml
cat >"$SC" <<'T'
name = "launch and two upshifts, time for a gateway restart"
end_s = 14.0
[[step]]
at_s = 0.2
gear = 1
[[step]]
at_s = 3.0
gear = 3
[[step]]
at_s = 10.0
gear = 5
T
capture_start cap.log vcan0 vcan1
: >gateway.log
supervise() { # Restart=on-failure, RestartSec=500ms
  local rc
  while :; do
    RUST_LOG=info "${RT[@]}" "$DOGSYNC" gateway --config "$GW_CONFIG" >>gateway.log 2>&1 &
    echo $! >gw.pid
    rc=0; wait $! || rc=$?
    echo "supervisor: gateway exited with status $rc" >>supervisor.log
    [ $rc = 0 ] && break
    sleep 0.5
    echo "supervisor: restarting the gateway (Restart=on-failure, RestartSec=500ms)" >>supervisor.log
  done
}
supervise &
SUP=$!
wait_frame vcan1 0CFF2003 120 || { tail -20 gateway.log; fail "the gateway sent no GW_CSB_CMD within 120 s"; }
start_plant plant.log "$SC"
sleep 3.15
gw1=$(cat gw.pid)
kill -KILL "$gw1"
t_kill=$EPOCHREALTIME
for _ in $(seq 100); do [ "$(cat gw.pid)" != "$gw1" ] && break; sleep 0.1; done
[ "$(cat gw.pid)" != "$gw1" ] || fail "the supervisor did not restart the gateway within 10 s"
wait_frame vcan1 0CFF2003 60 || fail "the restarted gateway sent nothing within 60 s"
t_back=$EPOCHREALTIME
echo "gateway back on the bus $(awk -v a="$t_kill" -v b="$t_back" 'BEGIN{printf "%.0f", (b-a)*1000}') ms after the kill"
rc=0; wait "$PLANT_PID" || rc=$?
kill -TERM "$(cat gw.pid)"; wait $SUP || true
sleep 0.2
capture_stop
cat supervisor.log
tail -30 plant.log
[ $rc = 0 ] || fail "the plant exited $rc"
grep -q "exited with status 137" supervisor.log || fail "the supervisor did not see the SIGKILL"
grep -q "exited with status 0" supervisor.log || fail "the restarted gateway did not exit cleanly on SIGTERM"
python3 - "$t_kill" "$t_back" <<'PY' | tee gap.json || fail "the bus does not show the gap as expected"
import json, sys, os
sys.path.insert(0, os.environ["REPO"] + "/tests/vcan")
import canlog
t_kill, t_back = map(float, sys.argv[1:3])
frames, _ = canlog.parse("cap.log")
cmds = [f.t for f in frames if canlog.pgn_of(f.id) == 0xFF20]
last = max(t for t in cmds if t <= t_kill)
first = min(t for t in cmds if t > t_kill)
print(json.dumps({"cmd_gap_ms": round((first - last) * 1e3, 1), "last_cmd_before_kill_ms": round((t_kill - last) * 1e3, 1)}))
sys.exit(0 if first - last > 0.5 else 1)
PY
timeouts=$(sed 's/\x1b\[[0-9;]*m//g' plant.log | grep -c -i "timeout" || true)
echo "plant log lines about the command timeout: $timeouts"
[ "$timeouts" -ge 1 ] || fail "the plant's log does not show the 50 ms command timeout during the gap"
$CANLOG unsafe cap.log | tee unsafe.json || fail "actuation from stale/invalid inputs"
t_strict=$(awk -v b="$t_back" 'BEGIN{printf "%.6f", b + 0.5}')
$CANLOG shifts cap.log --expect 1,3,5 --strict-after "$t_strict" | tee shifts.json || fail "shifts across the gateway restart"
result gateway_restart "$(cat gap.json); plant timeout lines $timeouts"
result gateway_restart_unsafe "$(cat unsafe.json)"
result gateway_restart_shifts "$(cat shifts.json)"
