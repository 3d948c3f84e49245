# J1939-81 address claim against the kernel's can-j1939 stack (can-utils' j1939acd, an address
# claiming daemon on a J1939 socket) on its own vehicle bus vcanj:
# 1. a lower-priority NAME asking for 0x03 only leaves the gateway's address alone (it learns from
#    the gateway's answer to its request that 0x03 is held by a higher-priority NAME and gives up);
# 2. a higher-priority NAME claiming 0x03 makes the gateway move to 0x81 (its first alternative;
#    0x80 is the gearbox I/O unit's) and announce it, and ETC1 follows the new address;
# 3. a gateway whose NAME is not arbitrary-address capable, beaten on 0x03, says "cannot claim" from
#    the null address at once, and answers each later request for the address claim with it after a
#    pseudo-random delay of 0–153 ms (J1939-81), not at once.
. "$REPO/tests/vcan/lib.sh"
# The kernel's can-j1939 stack (Debian 6.1) can keep references to an interface after its sockets
# are closed, and deleting that interface then blocks for ever ("waiting for vcan0 to become
# free"): the case uses an interface of its own, which the harness never deletes.
J=vcanj
ip link show dev $J >/dev/null 2>&1 || { ip link add dev $J type vcan && ip link set up $J; } || fail "cannot create $J"
export DOGSYNC__INTERFACES__VEHICLE=$J
need_dogsync gateway
command -v j1939acd >/dev/null || skip "can-utils has no j1939acd"
command -v cansend >/dev/null || skip "no cansend"
GW_NAME=8000030000500003      # config/gateway.toml
WEAK=A000000000000001         # higher value = lower priority than the gateway's
STRONG=1000000000000001
capture_start cap.log $J
start_gateway gw1.log
wait_frame $J 0CF00203 30 || fail "no ETC1 from 0x03"
# 1. lower priority: no free address in its range, exits without claiming
rc=0; timeout 10 j1939acd -v -r 3 -a 3 "$WEAK" $J >weak.out 2>&1 || rc=$?
cat weak.out | tail -3
# j1939acd gives up with "no free address to use" or "no address left", depending on its state when
# the gateway's claim reaches it
grep -Eq "no free address|no address left" weak.out || fail "the lower-priority j1939acd did not give up on 0x03 (exit $rc)"
wait_frame $J 0CF00203 2 || fail "ETC1 no longer from 0x03 after the lower-priority NAME"
# 2. higher priority: takes 0x03 (1.25 s after its request), the gateway moves
# the gateway's new claim follows the peer's claim within milliseconds: listen for it before the peer
# starts (starting a candump takes longer than that in the emulated guest)
candump -L -n 1 -T 10000 "$J,18EEFF81:1FFFFFFF" >claim81.out &
cw=$!
sleep 0.5
j1939acd -v -r 3 -a 3 "$STRONG" $J >strong.out 2>&1 &
acd=$!
wait $cw
[ -s claim81.out ] || { cat strong.out; fail "the gateway did not announce 0x81"; }
wait_frame $J 0CF00281 2 || fail "no ETC1 from 0x81"
kill -TERM $acd; wait $acd 2>/dev/null || true
stop_gateway
grep -q "Lost the J1939 address" gw1.log || fail "the gateway did not log losing 0x03"
# 3. not arbitrary-address capable: cannot claim, delayed answers to requests
DOGSYNC__J1939__NAME=0x0000030000500003 start_gateway gw2.log
# the cannot-claim follows the peer's claim within milliseconds: listen for it before the peer starts
candump -L -n 1 -T 10000 "$J,18EEFFFE:1FFFFFFF" >cannot_claim.out &
ccw=$!
sleep 0.5
j1939acd -v -r 3 -a 3 0000000000000001 $J >strong2.out 2>&1 &
acd=$!
wait $ccw
[ -s cannot_claim.out ] || { tail gw2.log; fail "no cannot-claim from the gateway"; }
sleep 0.5
for i in 1 2 3 4 5 6; do cansend $J 18EAFF21#00EE00; sleep 0.4; done
sleep 0.3
kill -TERM $acd; wait $acd 2>/dev/null || true
stop_gateway
sleep 0.2
capture_stop
python3 - <<'PY' | tee claim.json || fail "address claim behaviour"
import json, os, sys
sys.path.insert(0, os.environ["REPO"] + "/tests/vcan")
import canlog
fr, _ = canlog.parse("cap.log")
gw = bytes.fromhex("0000030000500003")[::-1]   # the second gateway's NAME, little-endian
out, bad = {}, []
claims81 = [f for f in fr if f.id == 0x18EEFF81 and f.data == bytes.fromhex("8000030000500003")[::-1]]
out["claims_from_0x81"] = len(claims81)
if not claims81: bad.append("no address claim from 0x81 with the gateway's NAME")
if any(f.id == 0x18EEFF80 for f in fr): bad.append("the gateway claimed 0x80, the I/O unit's address")
reqs = [f.t for f in fr if f.id == 0x18EAFF21]
cc = [f.t for f in fr if f.id == 0x18EEFFFE and f.data == gw]
delays = []
for t in reqs:
    after = [c - t for c in cc if c >= t]
    if not after: bad.append(f"no cannot-claim after the request at {t:.3f}"); continue
    delays.append(round(after[0] * 1000, 2))
out["cannot_claim_answer_delays_ms"] = delays
if delays and max(delays) > 153 + 15: bad.append(f"an answer came {max(delays)} ms after the request (0-153 ms + one wake-up)")
if delays and max(delays) < 1.0: bad.append("every cannot-claim answer came at once (no pseudo-random delay)")
print(json.dumps(out))
for b in bad: print("FAIL:", b, file=sys.stderr)
sys.exit(1 if bad or len(delays) < 6 else 0)
PY
result j1939acd "$(cat claim.json)"
