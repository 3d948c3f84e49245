# Bus-level fault: the plant (the gearbox I/O unit) is killed (SIGKILL) in the
# middle of the 1 -> 3 upshift and restarted 0.5 s later; the new plant starts its scenario again
# (launch and two upshifts).
# Pass: the gateway sends exhaust + enable off within 40 ms of the last GBX_SENSORS (canlog.py safe),
# logs the safe state entered and left, never actuates from stale or invalid inputs, and the
# restarted plant's launch and two upshifts all pass (engaged, one load phase, one dog enable).
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant
SC=$REPO/scenarios/launch_two_upshifts.toml
capture_start cap.log vcan0 vcan1
start_gateway gateway.log
t0=$EPOCHREALTIME
start_plant plant1.log "$SC"
# the scenario's clock starts when the plant does, and loading the binary in the emulated guest may
# take seconds: count from the plant's first GBX_SENSORS
wait_frame vcan1 0CFF1080 60 || { tail -20 plant1.log; fail "the plant sent no GBX_SENSORS within 60 s"; }
sleep 3.1                               # the 1 -> 3 request is at 3.0 s of the scenario
t_kill=$EPOCHREALTIME                   # before the kill: on a loaded host `wait` may return late
kill -KILL "$PLANT_PID"; wait "$PLANT_PID" 2>/dev/null || true
sleep 0.5
t_restart=$EPOCHREALTIME
start_plant plant2.log "$SC"
rc=0; wait "$PLANT_PID" || rc=$?
kill -0 "$GW_PID" 2>/dev/null || { tail -20 gateway.log; fail "the gateway died while the plant was away"; }
stop_gateway
sleep 0.2
capture_stop
[ $rc = 0 ] || { tail -20 plant2.log; fail "the restarted plant exited $rc"; }
# canlog safe: --after is seconds into the capture; the capture started before the gateway
cap0=$(head -1 cap.log | tr -d '()' | cut -d' ' -f1)
after=$(awk -v c="$cap0" -v k="$t_kill" 'BEGIN{printf "%.3f", k - c - 0.3}')
$CANLOG safe cap.log --after "$after" --gap 0.2 | tee safe.json || fail "the gateway was not safe within 40 ms of the plant's death"
$CANLOG unsafe cap.log | tee unsafe.json || fail "actuation from stale/invalid inputs"
entered=$(count_lines gateway.log "Entered the safe state")
left=$(count_lines gateway.log "Left the safe state")
echo "gateway: safe state entered $entered, left $left times"
[ "$entered" -ge 1 ] && [ "$left" -ge 1 ] || fail "the gateway's log does not show the safe state entered and left"
awk -v t="$t_restart" '{x=$1; gsub(/[()]/,"",x); if (x+0 >= t) print}' cap.log >cap2.log
$CANLOG shifts cap2.log --expect 1,3,5 | tee shifts.json || fail "the restarted plant's shifts failed"
result plant_restart "safe $(cat safe.json); gateway safe entered $entered, left $left"
result plant_restart_unsafe "$(cat unsafe.json)"
result plant_restart_shifts "$(cat shifts.json)"
