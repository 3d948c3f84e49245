# CAN controller errors on the gearbox bus, as SocketCAN reports them (error frames): in the
# 1 -> 3 upshift of scenarios/launch_two_upshifts.toml the controller turns error-passive (2.9 s),
# bus-off (3.15 s, just before the brake would load) and restarts 300 ms later. vcan has no
# controller, so the error frames are sent on vcan1 from user space, as a CAN driver would deliver
# them; GBX_SENSORS keep flowing meanwhile (a real bus-off would silence them too).
# Pass: the gateway logs error-passive, bus-off and the restart (one sentence each), commands only
# exhaust + dog enable off from the bus-off until the restart (at most the one command under way
# when the error frame arrived excepted) although valid sensors keep arriving (as many as in the
# window of the same length before the error-passive frame), never
# actuates from stale or invalid inputs, the interrupted shift and the later one end engaged, and
# its run summary counts exactly the 3 error frames, 1 bus-off, 1 restart, 1 error-passive entry.
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant
# does vcan pass an error frame sent from user space to an error-frame subscriber? (exit 3: no;
# anything else but 0 is a broken probe, not a reason to skip)
rc=0
python3 - <<'PY' || rc=$?
import socket, struct, sys
CAN_RAW_ERR_FILTER = 2  # linux/can/raw.h (python's socket module does not name it)
r = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
r.setsockopt(socket.SOL_CAN_RAW, CAN_RAW_ERR_FILTER, struct.pack("=I", 0x1FFFFFFF))
r.bind(("vcan1",)); r.settimeout(2)
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW); s.bind(("vcan1",))
s.send(struct.pack("=IB3x8s", 0x20000004, 8, bytes([0, 0x04]) + bytes(6)))
try:
    cid, = struct.unpack_from("=I", r.recv(16))
except socket.timeout:
    sys.exit(3)
assert cid == 0x20000004, hex(cid)
print("vcan1 delivers an error frame written from user space to error-frame subscribers")
PY
case $rc in
  0) ;;
  3) skip "vcan does not deliver error frames sent from user space" ;;
  *) fail "the error-frame probe failed ($rc)" ;;
esac
capture_start cap.log vcan0 vcan1
start_gateway gateway.log
start_plant plant.log "$REPO/scenarios/launch_two_upshifts.toml"
# the scenario's clock starts when the plant does, and loading the binary in the emulated guest may
# take seconds: count from the plant's first GBX_SENSORS
wait_frame vcan1 0CFF1080 60 || { tail -20 plant.log; fail "the plant sent no GBX_SENSORS within 60 s"; }
# The error frames, each at its time of the scenario (one process, started now: python's start-up
# is slow in the emulated guest); prints the wall-clock time each was sent.
python3 - "$EPOCHREALTIME" >errframes.txt <<'PY' &
import socket, struct, sys, time
t0 = float(sys.argv[1])
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
s.bind(("vcan1",))
ERR = 0x20000000
plan = [  # (scenario time s, name, class bits, data)
    (2.9, "passive", 0x204, bytes([0, 0x20, 0, 0, 0, 0, 128, 0])),  # controller: TX error-passive, TEC 128
    (3.15, "bus_off", 0x040, bytes(8)),
    (3.45, "restarted", 0x100, bytes(8)),
]
for at, name, cls, data in plan:
    time.sleep(max(0.0, t0 + at - time.time()))
    s.send(struct.pack("=IB3x8s", ERR | cls, 8, data))
    print(name, f"{time.time():.6f}", flush=True)
PY
ERR_PID=$!
rc=0; wait "$PLANT_PID" || rc=$?
wait "$ERR_PID" || fail "sending the error frames failed"
t_passive=$(awk '$1=="passive"{print $2}' errframes.txt)
t_off=$(awk '$1=="bus_off"{print $2}' errframes.txt)
t_restart=$(awk '$1=="restarted"{print $2}' errframes.txt)
cat errframes.txt
stop_gateway
sleep 0.2
capture_stop
tail -8 plant.log; grep -E "error-passive|bus-off|restart|safe state|run summary" gateway.log | sed 's/\x1b\[[0-9;]*m//g' | cut -c1-400
[ $rc = 0 ] || fail "the plant exited $rc"
for s in "is error-passive:" "is bus-off; commanding" "restarted after the bus-off"; do
  n=$(count_lines gateway.log "$s")
  [ "$n" = 1 ] || fail "the gateway logged \"$s\" $n times (expected once)"
done
grep -q "Entered the safe state.*bus-off" gateway.log || fail "the gateway did not enter the safe state for the bus-off"
$CANLOG unsafe cap.log | tee unsafe.json || fail "actuation from stale/invalid inputs"
python3 - "$t_passive" "$t_off" "$t_restart" <<'PY' | tee held.json || fail "the gateway actuated while the gearbox controller was bus-off"
import json, os, sys
sys.path.insert(0, os.environ["REPO"] + "/tests/vcan")
import canlog
t_pas, t_off, t_on = (float(a) for a in sys.argv[1:4])
frames, _ = canlog.parse("cap.log")
gbx = [f for f in frames if f.iface == "vcan1"]
def cmds(a, b):
    return [(f.t, canlog.decode("GW_CSB_CMD", f.data)) for f in gbx
            if a <= f.t < b and canlog.pgn_of(f.id) == 0xFF20]
def sensors(a, b):
    return sum(1 for f in gbx if a <= f.t < b and canlog.pgn_of(f.id) == 0xFF10)
unsafe = lambda c: (c["CsbSolenoidDuty"] or 0) > 0 or c["DogEnable"] == 1
# From the bus-off error frame (on the bus before t_off, the sender's time after its send) to the
# restart frame: the first command may have been under way when the error frame arrived; from the
# first safe one on, every command is safe.
win = cmds(t_off, t_on)
first_safe = next((i for i, (_, c) in enumerate(win) if not unsafe(c)), None)
late = [] if first_safe is None else [c for _, c in win[first_safe:] if unsafe(c)]
# The safe state must come from the bus-off, not from missing sensors: as many GBX_SENSORS arrive
# in the window as in the window of the same length before the error-passive frame (the same run's
# reference), give or take a quarter.
span = t_on - t_off
ref = sensors(t_pas - span, t_pas)
sens = sensors(t_off, t_on)
out = {"cmds_while_bus_off": len(win), "first_safe_index": first_safe,
       "first_safe_after_ms": None if first_safe is None else round((win[first_safe][0] - t_off) * 1e3, 1),
       "unsafe_after_first_safe": len(late), "sensors_while_bus_off": sens,
       "sensors_reference_window": ref, "cmds_reference_window": len(cmds(t_pas - span, t_pas))}
print(json.dumps(out))
ok = first_safe is not None and first_safe <= 1 and not late and len(win) >= 2 and ref > 0 and sens >= 0.75 * ref
sys.exit(0 if ok else 1)
PY
$CANLOG shifts cap.log --expect 1,3,5 --strict-after "$t_restart" | tee shifts.json || fail "shifts after the bus-off"
line=$(sed 's/\x1b\[[0-9;]*m//g' gateway.log | grep "run summary")
for kv in error_frames=3 bus_off=1 restarts=1 error_passive=1; do
  grep -q "[ ]$kv\b" <<<"$line" || fail "run summary lacks $kv: $line"
done
result bus_off "$(cat held.json)"
result bus_off_shifts "$(cat shifts.json)"
