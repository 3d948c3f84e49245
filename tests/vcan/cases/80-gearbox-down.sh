# Bus-level fault: the gearbox interface goes down between the 1 -> 3 and the 3 -> 5 upshift of
# scenarios/launch_two_upshifts.toml (`ip link set vcan1 down` at 4.6 s of the scenario, 300 ms, `up`).
# Pass: the gateway logs the socket failure and the reopen, never actuates from stale or invalid
# inputs (canlog.py unsafe, 40 ms), is safe (exhaust + enable off) in its first frames after the
# link is back and until GBX_SENSORS flows again, and every shift ends engaged (the one after the
# fault with exactly one load phase and one dog enable; one more load phase for each stale-input safe
# entry inside it: the emulated plant's GBX_SENSORS come late now and then). What a link fault in
# the middle of a synchronization does with the simulated I/O unit: docs/reliability.md.
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant
capture_start cap.log -D vcan0 vcan1    # -D: candump survives vcan1 going down
start_gateway gateway.log
start_plant plant.log "$REPO/scenarios/launch_two_upshifts.toml"
# the scenario's clock starts with the plant's first GBX_SENSORS (loading the binary may take
# seconds in the emulated guest)
wait_frame vcan1 0CFF1080 60 || fail "no GBX_SENSORS from the plant"
t_plant=$(now_ms)
sleep 4.6                               # 1 -> 3 is requested at 3.0 s and engaged by 4.2 s, 3 -> 5 at 5.5 s
t_down=$EPOCHREALTIME
ip link set vcan1 down
sleep 0.3
ip link set vcan1 up
t_up=$EPOCHREALTIME
echo "vcan1 down at $(( $(now_ms) - t_plant - 300 )) ms of the scenario, for 300 ms"
rc=0; wait "$PLANT_PID" || rc=$?
kill -0 "$GW_PID" 2>/dev/null || { tail -20 gateway.log; fail "the gateway died after the link went down"; }
stop_gateway
sleep 0.2
capture_stop
tail -30 plant.log; tail -30 gateway.log
[ $rc = 0 ] || fail "the plant exited $rc (it must survive its interface going down)"
fails=$(count_lines gateway.log "CAN socket failed")
reopens=$(count_lines gateway.log "Reopened the CAN socket")
echo "gateway: $fails socket failures, $reopens reopens logged"
[ "$fails" -ge 1 ] || fail "the gateway logged no socket failure while vcan1 was down"
[ "$reopens" -ge 1 ] || fail "the gateway logged no reopen after vcan1 came back"
$CANLOG unsafe cap.log | tee unsafe.json || fail "actuation from stale/invalid inputs"
# first GW_CSB_CMD after the link is back: safe, and everything safe until the first GBX_SENSORS
python3 - "$t_up" <<'PY' | tee after_up.json || fail "the gateway was not safe after the link came back"
import json, sys
sys.path.insert(0, __import__("os").environ["REPO"] + "/tests/vcan")
import canlog
t_up = float(sys.argv[1])
frames, _ = canlog.parse("cap.log")
after = [f for f in frames if f.t >= t_up and f.iface == "vcan1"]
sens = next((f.t for f in after if canlog.pgn_of(f.id) == 0xFF10), None)
cmds = [(f.t, canlog.decode("GW_CSB_CMD", f.data)) for f in after if canlog.pgn_of(f.id) == 0xFF20]
before_sens = [c for t, c in cmds if sens is None or t < sens]
unsafe = [c for c in before_sens if (c["CsbSolenoidDuty"] or 0) > 0 or c["DogEnable"] == 1]
out = {"cmds_before_first_sensors": len(before_sens), "unsafe_among_them": len(unsafe),
       "first_sensors_after_up_ms": None if sens is None else round((sens - t_up) * 1e3, 1),
       "first_cmd_after_up_ms": None if not cmds else round((cmds[0][0] - t_up) * 1e3, 1)}
print(json.dumps(out))
sys.exit(1 if unsafe or not cmds or sens is None else 0)
PY
$CANLOG shifts cap.log --expect 1,3,5 --strict-after "$t_up" --safe-entries gateway.log | tee shifts.json || fail "shifts after the link fault"
result gearbox_down "socket failures $fails, reopens $reopens; $(cat after_up.json)"
result gearbox_down_unsafe "$(cat unsafe.json)"
result gearbox_down_shifts "$(cat shifts.json)"
