# Kernel receive-queue overflow (SO_RXQ_OVFL): the gateway is stopped (SIGSTOP) while frames arrive
# on both its buses, far more than a socket's receive queue holds, then continued:
# - vcan1 (gearbox socket, no kernel filter): N frames of a PGN outside the contract;
# - vcan0 (vehicle socket, kernel receive filters): N/2 EEC1 frames, which pass the filter, and N/2
#   frames of a foreign PGN, which the filter keeps away (neither received nor dropped).
# The kernel reports a socket's cumulative drop count with the next frame it queues, so once the
# gateway has caught up, T more frames that pass are sent on each bus.
# Pass: the gateway logs the drops once (a sentence, not one line per frame) and its run summary
# accounts for every frame that passes a filter, exactly: frames received + frames the kernel
# dropped = N + N/2 + 2T (nothing else sends to it here: no plant), with drops > 0.
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway
N=5000
T=10
start_gateway gateway.log
kill -STOP "$GW_PID"
python3 - "$N" <<'PY'
import socket, struct, sys
n = int(sys.argv[1])
def sock(iface):
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW); s.bind((iface,)); return s
gbx, veh = sock("vcan1"), sock("vcan0")
EFF = 0x80000000
def frame(cid):
    return struct.pack("=IB3x8s", EFF | cid, 8, bytes([0xFF, 0x7D, 0x7D, 0, 0, 0, 0xFF, 0xFF]))
foreign_gbx = frame(0x18FEEE30)   # PGN 0xFEEE from SA 0x30: not in the contract
eec1 = frame(0x0CF00400)          # EEC1 from the engine: passes the vehicle socket's filter
foreign_veh = frame(0x18FEEE31)   # PGN 0xFEEE: kept away by the vehicle socket's filter
def send(s, f):
    while True:
        try:
            s.send(f); return
        except OSError:
            pass
for k in range(n):
    send(gbx, foreign_gbx)
    send(veh, eec1 if k % 2 == 0 else foreign_veh)
print(f"sent {n} frames on vcan1, {n // 2} EEC1 + {n - n // 2} foreign on vcan0")
PY
sleep 0.5
kill -CONT "$GW_PID"
sleep 2
python3 - "$T" <<'PY'
import socket, struct, sys, time
t = int(sys.argv[1])
EFF = 0x80000000
for iface, cid in (("vcan1", 0x18FEEE30), ("vcan0", 0x0CF00400)):
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW); s.bind((iface,))
    for _ in range(t):
        s.send(struct.pack("=IB3x8s", EFF | cid, 8, bytes([0xFF, 0x7D, 0x7D, 0, 0, 0, 0xFF, 0xFF])))
        time.sleep(0.005)
print(f"sent {t} frames on each bus after the gateway caught up")
PY
sleep 1
stop_gateway
line=$(sed 's/\x1b\[[0-9;]*m//g' gateway.log | grep "run summary")
echo "$line" | cut -c1-700
grep "receive queue" gateway.log | sed 's/\x1b\[[0-9;]*m//g' | cut -c1-400
rin=$(grep -o '[ ]frames_in=[0-9]*' <<<"$line" | cut -d= -f2)
rq=$(grep -o '[ ]rx_queue_overflow=[0-9]*' <<<"$line" | cut -d= -f2)
[ -n "$rin" ] && [ -n "$rq" ] || fail "the run summary has no frames_in / rx_queue_overflow"
want=$((N + N / 2 + 2 * T))
echo "frames_in $rin + kernel drops $rq = $((rin + rq)) of $want that pass the filters"
[ "$rq" -gt 0 ] || fail "no kernel receive-queue drops counted although $N frames arrived while the gateway was stopped"
[ $((rin + rq)) = "$want" ] || fail "frames received ($rin) + dropped ($rq) != frames that pass the filters ($want)"
# fewer received in all than the vehicle socket alone was sent: both sockets lost frames, so the sum
# above balances only with the drops of both counted (the filtered one included)
[ "$rin" -lt $((N / 2)) ] || fail "the gateway received $rin frames: its receive queues did not overflow"
n=$(count_lines gateway.log "receive queue")
[ "$n" = 1 ] || fail "the drops were logged $n times (expected one sentence)"
result queue_overflow "while stopped: sent $N on vcan1 and $N on vcan0 ($((N / 2)) passing its filter), then $T on each: received $rin, kernel dropped $rq, sum $((rin + rq)) of $want"
