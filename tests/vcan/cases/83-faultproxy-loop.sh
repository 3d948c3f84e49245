# Bus-level faults between plant and gateway: the plant's gearbox bus is vcan2,
# the gateway's vcan1, joined by tests/vcan/c/faultproxy instances (vcan2 -> vcan1 frames from
# the I/O unit SA 0x80; vcan1 -> vcan2 frames from the gateway SA 0x03). The plant -> gateway
# direction drops (single and bursts), duplicates (repeated counters), flips bits (bad checksums)
# and shortens frames (wrong DLC); the other direction drops frames. Launch and two upshifts.
# Pass: the gateway's counters (rx_bad_checksum, rx_repeated_counter, rx_wrong_length) equal the
# invalid frames a contract receiver finds in the capture of vcan1, which in turn match the
# proxy's fault log; the gateway never actuates from stale or invalid inputs; every shift ends
# engaged. Dropped frames are counted from the capture's counter gaps (the gateway has no counter
# for lost frames; reported, not asserted).
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant
SC=${VCAN_FAULT_SCENARIO:-$REPO/scenarios/launch_two_upshifts.toml}
P=${VCAN_FAULT_P:-0.04}
capture_start cap.log vcan0 vcan1 vcan2
listen "$VBIN/faultproxy" vcan2 vcan1 80 --drop "$P" --burst 2 --dup "$P" --flip "$P" --dlc 0.01 \
  --seed 11 --log faults_up.log 2>proxy_up.err
up=$LAST_PID
listen "$VBIN/faultproxy" vcan1 vcan2 03 --drop 0.02 --seed 12 --log faults_down.log 2>proxy_down.err
down=$LAST_PID
# TC1 forwarded by the gateway keeps the shift console's SA 0x05: passed on unchanged
listen "$VBIN/faultproxy" vcan1 vcan2 05 2>proxy_tc1.err
tc1=$LAST_PID
start_gateway gateway.log
DOGSYNC__INTERFACES__GEARBOX=vcan2 start_plant plant.log "$SC"
rc=0; wait "$PLANT_PID" || rc=$?
kill -0 "$GW_PID" 2>/dev/null || { tail -20 gateway.log; fail "the gateway died under bus faults"; }
stop_gateway
kill -TERM $up $down $tc1; wait $up $down $tc1 || true
sleep 0.2
capture_stop
cat proxy_up.err proxy_down.err
tail -5 plant.log
[ $rc = 0 ] || fail "the plant exited $rc"
# the gateway's final run summary (logged at exit) carries its drop counters since the start
drops=$(log_field gateway.log "Gateway stopped" drops_total | tail -1)
[ -n "$drops" ] || drops=$(log_field gateway.log "Gateway stopped" drops | tail -1)
echo "gateway drops at exit: $drops"
[ -n "$drops" ] || fail "the gateway logged no run summary with drops at exit"
python3 - "$drops" <<'PY' | tee faults.json || fail "the gateway's counters disagree with the faults on the bus"
import json, os, sys
sys.path.insert(0, os.environ["REPO"] + "/tests/vcan")
import canlog
raw = sys.argv[1]
if raw.startswith('"'):
    raw = json.loads(raw)
gw = json.loads(raw.replace('\\"', '"'))
frames, _ = canlog.parse("cap.log")
# receiver semantics on vcan1 for the I/O unit's checksummed messages (contract: drop wrong
# checksum or repeated counter); length first
bad = {"wrong_length": 0, "bad_checksum": 0, "repeated_counter": 0, "counter_gap_frames": 0}
last = {}
for f in frames:
    if f.iface != "vcan1" or (f.id & 0xFF) != 0x80 or canlog.pgn_of(f.id) not in (0xFF10, 0xFF11):
        continue
    if len(f.data) != 8:
        bad["wrong_length"] += 1; continue
    if (f.data[7] >> 4) != canlog.checksum(f.id, f.data):
        bad["bad_checksum"] += 1; continue
    c = f.data[7] & 15
    if last.get(f.id) == c:
        bad["repeated_counter"] += 1; continue
    if f.id in last:
        bad["counter_gap_frames"] += (c - last[f.id] - 1) % 16
    last[f.id] = c
inj = {}
for line in open("faults_up.log"):
    k = line.split()[1]
    inj[k] = inj.get(k, 0) + 1
inj_down = sum(1 for _ in open("faults_down.log"))
mine = {"rx_wrong_length": bad["wrong_length"], "rx_bad_checksum": bad["bad_checksum"],
        "rx_repeated_counter": bad["repeated_counter"]}
theirs = {k: gw.get(k) for k in mine}
out = {"injected_up": inj, "injected_down": inj_down, "injected_total": sum(inj.values()) + inj_down,
       "capture_receiver_view": bad, "gateway": theirs}
print(json.dumps(out))
errs = [f"{k}: gateway {theirs[k]}, capture {mine[k]}" for k in mine if theirs[k] != mine[k]]
# the capture's invalid frames come from the injected faults: a detectable flip gives one bad
# checksum (two if also duplicated), a 3-bit checksum misses about 1 in 8 random corruptions but
# most single flips, so at least half the flips must show
if bad["wrong_length"] < inj.get("dlc", 0) or 2 * bad["bad_checksum"] < inj.get("flip", 0):
    errs.append("the capture shows far fewer invalid frames than the proxy injected")
for e in errs:
    print("error:", e, file=sys.stderr)
sys.exit(1 if errs else 0)
PY
$CANLOG unsafe cap.log | tee unsafe.json || fail "actuation from stale/invalid inputs"
# every shift ends engaged (a lost command or a burst may cost a retry: not strict), judged on the
# plant's own bus vcan2 (true GBX_STATUS, the commands the plant actually received)
grep ' vcan2 ' cap.log >cap_plant.log || true
$CANLOG shifts cap_plant.log --expect 1,3,5 --strict-after 1e12 | tee shifts.json || fail "shifts under bus faults"
result faultproxy_loop "$(cat faults.json)"
result faultproxy_loop_unsafe "$(cat unsafe.json)"
result faultproxy_loop_shifts "$(cat shifts.json)"
