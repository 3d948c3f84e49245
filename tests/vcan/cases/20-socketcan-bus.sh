# Frames round-trip through the project's SocketCAN Bus (dogsync::can::bus::SocketCanBus) on real vcan:
# 1. `dogsync cansock-echo roundtrip vcan0`: two Bus endpoints exchange a mix of 11/29-bit, 0-8 byte
#    and remote frames and compare them (the Bus against itself);
# 2. independently of the Bus: a mixed list sent by can-utils' cansend on vcan0 is forwarded by
#    `dogsync cansock-echo forward vcan0 vcan1` (Bus recv -> Bus send), and a candump capture of both
#    interfaces must show exactly the list on each, in order.
. "$REPO/tests/vcan/lib.sh"
need_dogsync cansock-echo
"$DOGSYNC" cansock-echo roundtrip vcan0 --count 200 2>&1 | tee roundtrip.out
grep -q "cansock-echo: 200/200 frames round-tripped" roundtrip.out || fail "Bus roundtrip on vcan0 failed"
cat >frames.txt <<'F'
0CFF1080#A00F0000E01F0005
0CF00400#FF7D7D803E00FFFF
18FEF100#FF0000FFFFFFFFFF
0C010305#FFFF7EFFFFFFFFFF
18EEFF03#0300500003030080
123#
7FF#01
000#0102
456#010203
1FFFFFFF#01020304
00000000#0102030405
18FF2103#010203040506
0CFF2003#01020304050607
0CFF1180#0102030405060708
321#R
12345678#R
F
n=$(wc -l <frames.txt)
capture_start cap.log vcan0 vcan1
listen "$DOGSYNC" cansock-echo forward vcan0 vcan1 2>forward.err
fwd=$LAST_PID
while read -r f; do cansend vcan0 "$f"; done <frames.txt
for _ in $(seq 50); do [ "$(grep -c ' vcan1 ' cap.log)" -ge "$n" ] && break; sleep 0.1; done
kill -0 $fwd || { cat forward.err; fail "the Bus forwarder died"; }
kill -TERM $fwd; wait $fwd || true
capture_stop
on() { awk -v i="$1" '$2==i{print $3}' cap.log; }
diff <(on vcan0) frames.txt || fail "candump on vcan0 differs from what cansend sent"
diff <(on vcan1) frames.txt || fail "candump on vcan1 (after the Bus forwarder) differs from what was sent on vcan0"
echo "ok: $n frames cansend -> Bus recv -> Bus send -> candump, unchanged and in order"
result socketcan_bus "$(grep -o 'rtt median.*' roundtrip.out); forwarded $n/$n"
