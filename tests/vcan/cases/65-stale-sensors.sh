# Stale inputs: the plant's I/O unit stops sending GBX_SENSORS for 200 ms in
# the middle of the 1 -> 3 upshift (a scenario like scenarios/stale_sensors.toml, with a shift
# around the silence) and comes back. Pass: the capture shows exhaust + dog enable off within
# 40 ms of the last GBX_SENSORS and only safe commands until the sensors return (canlog.py safe),
# no actuation from stale inputs anywhere (canlog.py unsafe), the gateway logs the safe state
# entered and left, and after the silence the interrupted shift and the next one end engaged (the
# next one with exactly one load phase and one dog enable).
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant
cat >stale.toml <<'T'
name = "stale gearbox sensors during a shift"
end_s = 8.5
[[step]]
at_s = 0.2
gear = 1
[[step]]
at_s = 3.0
gear = 3
[[step]]
at_s = 3.32
silence_sensors_s = 0.2
[[step]]
at_s = 6.0
gear = 5
T
capture_start cap.log vcan0 vcan1
start_gateway gateway.log
start_plant plant.log stale.toml
rc=0; wait "$PLANT_PID" || rc=$?
stop_gateway
sleep 0.2
capture_stop
tail -6 plant.log
[ $rc = 0 ] || fail "the plant exited $rc"
$CANLOG safe cap.log --after 2.0 --gap 0.15 --limit-ms 40 | tee safe.json || fail "no exhaust + enable off within 40 ms of the last GBX_SENSORS"
$CANLOG unsafe cap.log | tee unsafe.json || fail "actuation from stale/invalid inputs"
grep -q "Entered the safe state.*stale" gateway.log || fail "the gateway did not log the stale-input safe state"
grep -q "Left the safe state" gateway.log || fail "the gateway did not log leaving the safe state"
back=$(python3 - <<'PY'
import os, sys
sys.path.insert(0, os.environ["REPO"] + "/tests/vcan")
import canlog
fr, _ = canlog.parse("cap.log")
s = [f.t for f in fr if canlog.pgn_of(f.id) == 0xFF10]
gap = max(zip(s, s[1:]), key=lambda p: p[1] - p[0])
print(f"{gap[1]:.6f}")
PY
)
$CANLOG shifts cap.log --expect 1,3,5 --strict-after "$back" | tee shifts.json || fail "shifts around the silence"
result stale_sensors "$(cat safe.json)"
result stale_sensors_unsafe "$(cat unsafe.json)"
result stale_sensors_shifts "$(cat shifts.json)"
