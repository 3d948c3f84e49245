# Spoofed gearbox frames: while the plant runs the launch and two upshifts, a node on the vehicle
# bus sends GBX_STATUS and GBX_SENSORS every 2 ms (all signals n/a, counter +1, valid checksum) and a
# node on the gearbox bus sends them from SA 0x42 every 10 ms (the gateway pins the I/O unit's SA
# 0x80, `j1939.io_unit_sa`). Pass: every shift engages with one load phase and one dog enable (the
# spoofed frames change nothing), the vehicle-bus frames never reach the gateway (its vehicle
# socket's kernel filter passes only what it reads there: rx_wrong_bus 0; over an unfiltered bus the
# core counts them as wrong-bus, tests/safety_matrix.rs), the SA 0x42 ones are counted as unknown,
# no genuine gearbox frame is refused for its counter (before the bus check came first hundreds
# were: the vehicle-bus frames moved the gearbox bus's replay window), and the gateway never
# actuates from stale or invalid inputs.
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant replay
python3 - <<'PY' >spoof.log
import os, sys
sys.path.insert(0, os.environ["REPO"] + "/tests/vcan")
import canlog
t0, t, k = 1700000000.0, 0.0, 0
ctr = {}
def frame(iface, cid, t):
    c = ctr.get(cid, 0)
    d = bytearray([0xFF] * 7 + [c])
    d[7] = c | (canlog.checksum(cid, bytes(d)) << 4)
    ctr[cid] = (c + 1) & 15
    print(f"({t0 + t:.6f}) {iface} {cid:08X}#{bytes(d).hex().upper()}")
while t < 7.5:
    frame("vcan0", (0x0CFF1180, 0x0CFF1080)[k % 2], t)
    if k % 5 == 0:
        frame("vcan1", (0x0CFF1142, 0x0CFF1042)[(k // 5) % 2], t + 0.001)
    k += 1
    t = k * 0.002
PY
sent0=$(grep -c ' vcan0 ' spoof.log); sent1=$(grep -c ' vcan1 ' spoof.log)
echo "spoofed frames: $sent0 on vcan0, $sent1 on vcan1 (SA 0x42)"
capture_start cap.log vcan0 vcan1
DOGSYNC__J1939__IO_UNIT_SA=0x80 start_gateway gateway.log
start_plant plant.log "$REPO/scenarios/launch_two_upshifts.toml"
"$DOGSYNC" replay spoof.log --to vcan0 --map vcan1=vcan1 >replay.out 2>&1 &
rp=$!
rc=0; wait "$PLANT_PID" || rc=$?
wait $rp || { cat replay.out; fail "the spoofing replay failed"; }
kill -0 "$GW_PID" 2>/dev/null || { tail -20 gateway.log; fail "the gateway died under spoofed frames"; }
stop_gateway
sleep 0.2
capture_stop
tail -4 plant.log
[ $rc = 0 ] || fail "the plant exited $rc"
# the contract checker judges the genuine traffic: the spoofed SA 0x42 frames and the gearbox
# messages on the vehicle bus left out
grep -v -e ' vcan1 0CFF1042#' -e ' vcan1 0CFF1142#' -e ' vcan0 0CFF1080#' -e ' vcan0 0CFF1180#' cap.log >genuine.log
$CANLOG shifts genuine.log --expect 1,3,5 | tee shifts.json || fail "the shifts under spoofed frames"
$CANLOG unsafe genuine.log | tee unsafe.json || fail "actuation from stale/invalid inputs"
drops=$(log_field gateway.log "Gateway stopped" drops_total | tail -1)
[ -n "$drops" ] || fail "the gateway logged no run summary with drops at exit"
python3 - "$drops" "$sent0" "$sent1" <<'PY' | tee drops.json || fail "the gateway's counts of the spoofed frames"
import json, sys
d = json.loads(sys.argv[1]); s0, s1 = int(sys.argv[2]), int(sys.argv[3])
out = {"rx_wrong_bus": d["rx_wrong_bus"], "sent_vehicle": s0, "rx_unknown": d["rx_unknown"],
       "sent_sa42": s1, "rx_counter_window": d["rx_counter_window"],
       "rx_repeated_counter": d["rx_repeated_counter"]}
print(json.dumps(out))
bad = []
# the vehicle socket's kernel filter keeps the gearbox messages sent there away from the gateway
if d["rx_wrong_bus"] != 0: bad.append("gearbox messages on the vehicle bus reached the gateway through its filter")
if not (0.95 * s1 <= d["rx_unknown"]): bad.append("rx_unknown does not count the SA 0x42 frames")
if d["rx_counter_window"] > 2: bad.append("genuine gearbox frames refused by the replay window")
for b in bad: print("FAIL:", b, file=sys.stderr)
sys.exit(1 if bad else 0)
PY
result spoofed_shifts "$(cat shifts.json)"
result spoofed_unsafe "$(cat unsafe.json)"
result spoofed_drops "$(cat drops.json)"
